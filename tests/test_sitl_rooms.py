"""The SITL orchestrator's rooms, each alone and in one process (no firmware, no plant).

``fcsitl/sitl/run.py`` only sequences these modules; the two-process flights that use them all
are in test_sitl_e2e.py, test_sitl_files.py and test_can_sitl.py (slow). Here: the option checks
(:mod:`fcsitl.sitl.options`, :mod:`fcsitl.sitl.can_options`), the command lines and the status
lines of the processes (:mod:`fcsitl.sitl.processes`, a tiny Python child instead of the plant),
the GCS link's end of the run (:mod:`fcsitl.sitl.handshake`), the run folder
(:mod:`fcsitl.sitl.outputs`) and what goes into summary.json (:mod:`fcsitl.sitl.summary`).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from fcsitl.plant import protocol
from fcsitl.sitl import handshake, outputs, processes, summary, verdict
from fcsitl.sitl.can_options import can_arguments, check_can_options
from fcsitl.sitl.options import (
    ADAPTIVE_TIMEOUT_MAX_MS,
    SitlError,
    SitlOptions,
    check_axes,
    check_figures_mode,
    check_open_loop_names,
    check_options,
)
from fcsitl.sitl.run import SitlOptions as SitlOptionsFromRun
from fcsitl.sitl.run import run_sitl


# ------------------------------------------------------------------------------------- options
def test_the_public_entry_points_stay_importable_from_run():
    assert SitlOptionsFromRun is SitlOptions and callable(run_sitl)


@pytest.mark.parametrize(
    "opts, words",
    [
        (SitlOptions(loss_pct=100.0), "--loss must be a percentage in [0, 100)"),
        (SitlOptions(timeout_ms=0.0), "--timeout-ms must be > 0"),
        (SitlOptions(can_drop_every=3), "--can-drop-every"),  # a CAN option without --actuator-bus can
    ],
)
def test_bad_options_are_one_line_sitl_errors(opts, words):
    with pytest.raises(SitlError) as e:
        check_options(opts)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_figures_mode_open_loop_names_and_axes_are_checked():
    with pytest.raises(SitlError, match="figures must be one of"):
        check_figures_mode("later")
    with pytest.raises(SitlError, match="unknown axis 'yaw'"):
        check_open_loop_names(["yaw"])
    with pytest.raises(SitlError, match="no controller for roll"):
        check_axes({"pitch": Path("p.json")}, [])
    with pytest.raises(SitlError, match="pitch has a controller"):
        check_axes({"pitch": Path("p.json")}, ["pitch"])
    with pytest.raises(SitlError, match="at least one axis needs a controller"):
        check_axes({}, ["pitch", "roll"])
    check_axes({"pitch": Path("p.json")}, ["roll"])  # open-loop on purpose: accepted


def test_can_arguments_give_each_process_its_own_log_and_faults(tmp_path):
    opts = SitlOptions(actuator_bus="can", can_drop_every=5, can_drop_status_every=7, can_status_off_after=100)
    check_can_options(opts)  # valid together
    fw, pl = can_arguments(opts, "udp_multicast::4000", tmp_path)
    assert fw[:4] == ["--actuator-bus", "can", "--can-bus", "udp_multicast::4000"]
    assert fw[fw.index("--can-log") + 1] == str(tmp_path / protocol.firmware_can_log("asc"))
    assert pl[pl.index("--can-log") + 1] == str(tmp_path / protocol.plant_can_log("asc"))
    assert fw[fw.index("--can-drop-every") + 1] == "5" and pl[pl.index("--can-drop-every") + 1] == "7"
    assert pl[pl.index("--can-status-off-after") + 1] == "100" and "--can-status-off-after" not in fw


# ----------------------------------------------------------------------------------- processes
def test_command_lines_of_both_processes(tmp_path):
    opts = SitlOptions(signing_key="k.key", seed=3)
    fw = processes.firmware_argv(opts, {"pitch": Path("p.json")}, "rate", tmp_path, ("127.0.0.1", 14550), ["X"])
    assert fw[1:3] == ["-m", "firmware_model"] and fw[fw.index("--coeffs") + 1] == "p.json"
    assert "--lockstep" in fw and fw[fw.index("--gcs-peer") + 1] == "127.0.0.1:14550"
    assert fw[fw.index("--signing-key") + 1] == "k.key" and fw[-1] == "X"
    pl = processes.plant_argv(opts, 400.0, tmp_path, ["Y"])
    assert pl[1:3] == ["-m", "fcsitl.plant"] and pl[pl.index("--seed") + 1] == "3"
    i = pl.index("--timeout-ms")  # adaptive by default, capped at the ceiling
    assert pl[i + 1 : i + 3] == [repr(ADAPTIVE_TIMEOUT_MAX_MS), "--adaptive-timeout"]
    assert pl[pl.index("--rate") + 1] == "400.0" and pl[-1] == "Y"
    fixed = processes.plant_argv(SitlOptions(timeout_ms=20.0), 400.0, tmp_path, [])
    assert fixed[fixed.index("--timeout-ms") + 1] == "20.0" and "--adaptive-timeout" not in fixed
    assert processes.flight_limit_s(SitlOptions(), 8.0) == 60.0  # at least a minute
    assert processes.flight_limit_s(SitlOptions(realtime=True), 100.0) == 330.0


def _child(script: str) -> processes.Proc:
    return processes.Proc("child", [sys.executable, "-c", script], None)


def test_a_child_s_status_lines_are_read_and_it_is_stopped():
    files = json.dumps({"written": [protocol.PLANT_CSV], "failed": {protocol.HIL_TLOG: "disk full"}})
    plant = _child(f"print('READY sim=1'); print('DONE cycles=3200 sim_s=8.0'); print({'FILES ' + files!r})")
    fw = _child("import time; time.sleep(30)")
    try:
        assert protocol.parse_status_line(plant.wait_line(protocol.READY, 20.0)) == {"sim": "1"}
        done, event = processes.wait_done(fw, plant, limit=20.0)
        assert done == {"cycles": "3200", "sim_s": "8.0"} and event is None
        events: list[str] = []
        assert processes.wait_plant(plant, events) == 0 and events == []
        assert processes.read_plant_files(plant) == {
            "written": [protocol.PLANT_CSV],
            "failed": {protocol.HIL_TLOG: "disk full"},
        }
    finally:
        processes.stop_all(plant, fw)
    assert fw.poll() is not None  # SIGTERM
    s = processes.processes_summary(plant, fw)
    assert s["plant"]["exit_code"] == 0 and s["firmware"]["exit_code"] != 0 and s["plant"]["pid"] == plant.pid


def test_a_firmware_death_during_the_flight_is_an_event():
    plant = _child("import time; time.sleep(30)")
    fw = _child("raise SystemExit(4)")
    try:
        done, event = processes.wait_done(fw, plant, limit=20.0)
    finally:
        processes.stop_all(plant, fw)
    assert done is None and event == "firmware died with exit code 4 during the flight"


# ----------------------------------------------------------------------------------- handshake
def test_the_gcs_link_s_end_of_the_run(tmp_path):
    tmp = Path(protocol.tmp_path(tmp_path / protocol.GCS_TLOG))
    tmp.write_bytes(b"x")
    gcs = SimpleNamespace(
        packets=9, heartbeats=2, failsafe_seen=True, signed=False, refused=0, statustexts=[f"t{i}" for i in range(30)]
    )
    s = handshake.gcs_summary(gcs)
    assert s["packets_rx"] == 9 and s["statustexts"] == [f"t{i}" for i in range(10, 30)]  # the last 20
    assert handshake.finish_gcs_tlog(tmp_path, gcs) is None
    assert (tmp_path / protocol.GCS_TLOG).read_bytes() == b"x" and not tmp.exists()
    tmp.write_bytes(b"y")
    assert handshake.finish_gcs_tlog(tmp_path, SimpleNamespace(tlog_error="No space left")) == "No space left"
    assert not tmp.exists()  # a partial .tlog is never left under either name
    fw = SimpleNamespace(poll=lambda: None)
    assert handshake.await_failsafe(fw, gcs) == "firmware entered its link-loss failsafe"


# ------------------------------------------------------------------------------------- outputs
def test_the_run_folder_is_held_by_one_run(tmp_path):
    import os

    out = tmp_path / "run"
    fd = outputs.lock_folder(out)
    try:
        with pytest.raises(SitlError, match=rf"another fcsitl sitl run \(pid {os.getpid()}\)"):
            outputs.lock_folder(out)
    finally:
        os.close(fd)
    os.close(outputs.lock_folder(out))  # free again once released


def test_outputs_are_cleared_leftovers_listed_and_the_summary_written_whole(tmp_path):
    (tmp_path / protocol.PLANT_CSV).write_text("old")
    Path(protocol.tmp_path(tmp_path / protocol.HIL_TLOG)).write_text("partial")
    incomplete: dict[str, str] = {}
    outputs.remove_leftovers(tmp_path, incomplete, "asc")
    assert incomplete == {protocol.HIL_TLOG: "its writer stopped before the file was complete"}
    assert outputs.run_files(tmp_path, "asc") == {"csv": str(tmp_path / protocol.PLANT_CSV)}
    outputs.clear_outputs(tmp_path, "asc")
    assert outputs.run_files(tmp_path, "asc") == {}
    s, ok = outputs.write_summary(tmp_path, {"a": math.nan, "b": [1.0, math.inf]})
    assert ok and s == {"a": None, "b": [1.0, None]}
    assert outputs.read_json(tmp_path / protocol.SUMMARY) == s
    assert outputs.read_json(tmp_path / "missing.json") == {}


# ------------------------------------------------------------------------------------- summary
def _judge(**kw):
    s: dict = {}
    args = dict(
        req_plan=None,
        metrics=None,
        scn=None,
        run_plan=verdict.RunPlan(),
        pstats={},
        fstats={},
        events=[],
        interrupted=None,
    )
    args.update(kw)
    return summary.judge(s, **args), s


def test_the_verdict_fields_and_their_order():
    code, s = _judge(events=["plant simulator died with exit code -9"])
    assert code == verdict.EXIT_RUN_FAILED and list(s) == ["requirements", "interference", "exit_code", "ok", "error"]
    assert s["requirements"] == {"passed": None, "skipped": "no complete flight to judge"}
    assert s["error"] == "plant simulator died with exit code -9" and s["ok"] is False
    code, s = _judge(events=["x"], interrupted="SIGTERM")
    assert code == verdict.EXIT_INTERRUPTED and s["error"] == "interrupted by SIGTERM; x"


def test_figures_state_times_and_progress_lines(tmp_path):
    assert summary.figures_state("none", None, {"csv": "c"}) == {"state": "skipped", "reason": "not asked for"}
    assert summary.figures_state("wait", "SIGINT", {"csv": "c"})["reason"] == "interrupted"
    assert summary.figures_state("wait", None, {})["reason"] == "no complete flight to draw"
    assert summary.figures_state("wait", None, {"csv": "c"})["state"] == "pending"
    s: dict = {"run": {}}
    summary.stamp_times(s, {"fly": 2.0, "start": 1.0, "other": 5.0}, t_run=0.0)
    assert list(s["run"]["phases"]) == ["start", "fly"]  # in PHASES order, only known phases
    r = summary.run_figures({"cycles": 4000, "cpu_s": 2.0, "sim_s": 10.0}, {"failsafes": 0}, 0.4)
    assert r["plant_cpu_us_per_cycle"] == pytest.approx(500.0)
    assert r["firmware_cpu_us_per_cycle"] == pytest.approx(100.0)
    s = {
        "run": {**r, "wall_s": 2.5, "speed_factor": 4.0, "lost_packets": 0, "resent_packets": 1},
        "requirements": {"advisory_failed": ["pitch overshoot 30 % > 20 %"]},
    }
    lines = summary.verdict_lines(s, verdict.EXIT_OK, tmp_path)
    assert lines[0].startswith("flown: 10.00 s simulated in 2.50 s (4.0x), 4000 cycles")
    assert lines[1].endswith("pitch overshoot 30 % > 20 %") and lines[2].startswith("verdict: PASS")
