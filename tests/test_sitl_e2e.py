"""``fcsitl sitl`` end to end with the real firmware runtime and the plant simulator.

Each test starts the two processes through the CLI (as a user would) on free ports; the
orchestrator stops them in ``finally`` and the tests check that no process is left.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from sitl_helpers import assert_no_orphans, sitl  # noqa: E402

from fcsitl.airframe import load_airframe  # noqa: E402
from fcsitl.plant.core import read_csv  # noqa: E402
from fcsitl.scenario import loads_scenario, setpoint_table  # noqa: E402
from fcsitl.sitl.crosscheck import linear_rate_response  # noqa: E402
from firmware_model import coeffs as schema  # noqa: E402

SHORT = """
[scenario]
name = "short"
duration_s = {dur}
mode = "rate"
[noise]
gyro_std_rad_s = {noise}
gyro_bias_rad_s = {{ pitch = 0.001, roll = -0.001 }}
[plant]
servo = "{servo}"
[[events]]
time_s = 0.2
axis = "both"
kind = "step"
amplitude = {amp}
[[events]]
time_s = 1.8
axis = "both"
kind = "step"
amplitude = -{amp}
[[events]]
time_s = 3.2
axis = "both"
kind = "disturbance_step"
amplitude = {dist}
"""
TURB = """
[[events]]
time_s = 0.5
axis = "roll"
kind = "turbulence"
amplitude = 0.02
duration_s = 0.5
bandwidth_rad_s = 8.0
"""


def scenario(tmp_path, name="s.toml", dur=4.5, noise=0.0, servo="first_order", amp=0.2, dist=0.1, extra=""):
    p = tmp_path / name
    p.write_text(SHORT.format(dur=dur, noise=noise, servo=servo, amp=amp, dist=dist) + extra)
    return p


@pytest.fixture(scope="module")
def coeffs(tmp_path_factory):
    from fcsitl.design.cache import default_coefficient_files

    files = default_coefficient_files(tmp_path_factory.mktemp("coeffs"))
    return f"{files['pitch']},{files['roll']}"


def tlog_counts(path):
    m = mavutil.mavlink_connection(str(path), dialect="common")
    counts = {}
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    return counts


@pytest.mark.slow
def test_default_controllers_end_to_end(tmp_path):
    """No --coeffs: the shipped default H-infinity pair is designed/loaded and flown."""
    out = tmp_path / "run"
    qgc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a ground station watching live
    qgc.bind(("127.0.0.1", 0))
    qgc.setblocking(False)
    try:
        # generous answer time-out: the exact packet counts below must not depend on machine stalls
        code, s, err = sitl(
            "--scenario",
            scenario(tmp_path),
            "--out",
            out,
            "--timeout-ms",
            2000,
            "--gcs",
            f"udp:127.0.0.1:{qgc.getsockname()[1]}",
            "--figures",
            "wait",
        )
        seen = set()
        parser = mavutil.mavlink.MAVLink(None)
        while True:
            try:
                data = qgc.recv(65536)
            except BlockingIOError:
                break
            seen |= {m.get_type() for m in parser.parse_buffer(data) or ()}
    finally:
        qgc.close()
    assert code == 0, err
    assert {"HEARTBEAT", "ATTITUDE"} <= seen  # telemetry was forwarded to the ground station
    assert s["ok"] and s["error"] is None
    assert {c["method"] for c in s["controllers"].values()} == {"hinf"}
    n = 1800
    r = s["run"]
    assert r["cycles"] == n and r["firmware_cycles"] == n
    assert r["lost_packets"] == 0 and r["resent_packets"] == 0 and r["stepped_on"] == 0
    assert r["failsafes"] == 0 and r["sim_s"] == pytest.approx(4.5)
    # lockstep: simulated time is the plant's, whatever the wall clock did; the speed factor is
    # reported (sim_s / wall_s) but how fast the machine was is no test (a loaded 2-core machine
    # flew this at 0.84x real time; the speed itself is measured by tools/bench_sitl.py)
    assert r["speed_factor"] == pytest.approx(r["sim_s"] / r["wall_s"], rel=1e-6) and r["speed_factor"] > 0
    for ax in ("pitch", "roll"):
        f = s["axes"][ax]
        assert f["step"]["overshoot_pct"] is not None and f["iae"] > 0 and f["peak_actuator"] > 0
        assert abs(f["step"]["final_error"]) < 0.02 * 0.2  # settled on the 0.2 rad/s step (2 % band)
        assert f["disturbance"]["peak_deviation"] == pytest.approx(0.1, abs=0.02)
        # H-infinity's step hits the 20 /s servo slew limit (whole periods at the limit), never a deflection limit
        assert f["saturation_s"] == 0.0 and f["slew_limited_s"] > 0
    for png in ("response.png", "actuators.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cols, data = read_csv(out / "plant.csv")
    assert data.shape[0] == n and "rate_pitch" in cols
    # the .tlog files parse with pymavlink
    hil = tlog_counts(out / "hil.tlog")
    assert hil["HIL_SENSOR"] == n and hil["HIL_STATE_QUATERNION"] == n and hil["HIL_ACTUATOR_CONTROLS"] == n
    assert hil["SET_ATTITUDE_TARGET"] == r["setpoints_sent"]
    # and with pymavlink's own mavlogdump tool
    dump = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "HIL_SENSOR", str(out / "hil.tlog")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dump.returncode == 0 and dump.stdout.count("HIL_SENSOR {") == n
    gcs = tlog_counts(out / "gcs.tlog")
    assert gcs["HEARTBEAT"] >= 2 and gcs["COMMAND_ACK"] >= 2  # arm and disarm acknowledged
    assert json.loads((out / "summary.json").read_text()) == s
    assert_no_orphans(s)


@pytest.mark.slow
def test_lockstep_is_deterministic(tmp_path, coeffs):
    scn = scenario(tmp_path, noise=0.003, extra=TURB)
    outs = []
    for i in range(2):
        out = tmp_path / f"run{i}"
        # a generous answer time-out: a re-send caused by a stalled machine (not by the link)
        # would add a duplicate exchange to one log; this test is about the simulation
        code, s, err = sitl("--coeffs", coeffs, "--scenario", scn, "--seed", 11, "--out", out, "--timeout-ms", 2000)
        assert code == 0, err
        assert s["run"]["hold_keepalives"] == 0 and s["run"]["resent_packets"] == 0
        outs.append(out)
        assert_no_orphans(s)
    a, b = outs
    assert (a / "hil.tlog").read_bytes() == (b / "hil.tlog").read_bytes()
    assert (a / "plant.csv").read_bytes() == (b / "plant.csv").read_bytes()
    _, d = read_csv(a / "plant.csv")
    assert np.std(d[:, 6] - d[:, 4]) > 0.002  # gyro noise is there (the runs are not trivially equal)


@pytest.mark.slow
def test_packet_loss_completes_and_is_counted(tmp_path, coeffs):
    code, s, err = sitl(
        "--coeffs",
        coeffs,
        "--scenario",
        scenario(tmp_path),
        "--loss",
        5,
        "--timeout-ms",
        5,
        "--seed",
        2,
        "--out",
        tmp_path / "run",
    )
    assert code == 0, err
    r = s["run"]
    assert r["cycles"] == 1800
    assert r["lost_packets"] > 10 and r["resent_packets"] > 10
    assert s["axes"]["pitch"]["step"]["final_error"] is not None
    assert_no_orphans(s)


def kill_mid_flight(tmp_path, coeffs, started: str):
    """Fly a long scenario, SIGKILL the process whose start line contains ``started`` once the
    flight is under way, and return (sitl exit code, its stderr after the kill, output dir, pid)."""
    out = tmp_path / "run"
    argv = [
        sys.executable,
        "-m",
        "fcsitl",
        "sitl",
        "--coeffs",
        coeffs,
        "--out",
        str(out),
        "--scenario",
        str(scenario(tmp_path, dur=120.0)),
        "--figures",
        "none",  # (not read here; the default would draw them in a detached process after the test)
    ]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pid = None
    try:
        deadline = time.monotonic() + 60
        for line in p.stderr:
            if started in line:
                pid = int(line.split("pid")[1].strip(" )\n"))
            if pid and line.startswith("plant: t ="):  # the flight is under way
                os.kill(pid, signal.SIGKILL)
                break
            assert time.monotonic() < deadline
        _, rest = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert pid is not None
    return p.returncode, rest, out, pid


@pytest.mark.slow
def test_plant_killed_mid_flight_fails_safe_and_is_reported(tmp_path, coeffs):
    code, rest, out, _ = kill_mid_flight(tmp_path, coeffs, "started plant simulator (pid")
    assert code == 1
    assert "plant simulator died with exit code -9" in rest
    assert "firmware entered its link-loss failsafe" in rest
    s = json.loads((out / "summary.json").read_text())
    assert not s["ok"] and s["run"]["failsafes"] >= 1
    assert s["processes"]["plant"]["exit_code"] == -9 and s["processes"]["firmware"]["exit_code"] == 0
    assert_no_orphans(s)


@pytest.mark.slow
def test_firmware_killed_mid_flight_is_reported(tmp_path, coeffs):
    code, rest, out, _ = kill_mid_flight(tmp_path, coeffs, "started firmware (pid")
    assert code == 1
    assert "firmware died with exit code -9 during the flight" in rest
    s = json.loads((out / "summary.json").read_text())
    assert not s["ok"] and s["processes"]["firmware"]["exit_code"] == -9
    assert s["processes"]["plant"]["exit_code"] in (4, 130)  # noticed the silence, or stopped by sitl
    assert (out / "plant.csv").exists()  # the plant still wrote what it flew
    assert_no_orphans(s)


def test_malformed_scenario_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        "[scenario]\nname = 'x'\nduration_s = 1.0\n[[events]]\ntime_s = 0.1\naxis = 'pitch'\n"
        "kind = 'step'\namplitude = 0.1\nwidth = 3\n"
    )
    p = subprocess.run(
        [sys.executable, "-m", "fcsitl", "sitl", "--scenario", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2
    assert "events[0].width" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_nominal_response_matches_linear_closed_loop(tmp_path, coeffs):
    """Same discrete controller, same plant (ZOH, ideal servo), no noise: within 1 % of the step."""
    amp = 0.05
    scn_path = scenario(tmp_path, servo="ideal", amp=amp, dist=0.0)
    scn_path.write_text(
        scn_path.read_text().replace("gyro_bias_rad_s = { pitch = 0.001, roll = -0.001 }", "gyro_bias_rad_s = 0.0")
    )
    out = tmp_path / "run"
    code, s, err = sitl("--coeffs", coeffs, "--scenario", scn_path, "--out", out)
    assert code == 0, err
    cols, data = read_csv(out / "plant.csv")
    scn = loads_scenario(scn_path.read_text())
    af = load_airframe()
    r = setpoint_table(scn, af.loop_rate_hz)
    for j, ax in enumerate(("roll", "pitch")):
        c = schema.load(s["controllers"][ax]["file"])
        lin = linear_rate_response(c, af.axis(ax), r[:, j])
        y = data[:, cols.index(f"rate_{ax}")]
        assert len(y) == len(lin["y"])
        assert np.max(y) > 0.9 * amp  # a real response, not two zeros
        err_max = np.max(np.abs(y - lin["y"]))
        assert err_max <= 0.01 * amp, f"{ax}: max deviation {err_max:.3g} > 1 % of {amp}"


@pytest.mark.slow
def test_realtime_mode_flies(tmp_path, coeffs):
    scn = tmp_path / "rt.toml"
    scn.write_text(
        "[scenario]\nname = 'rt'\nduration_s = 1.0\n[[events]]\ntime_s = 0.2\naxis = 'both'\n"
        "kind = 'step'\namplitude = 0.1\n"
    )
    code, s, err = sitl("--coeffs", coeffs, "--scenario", scn, "--realtime", "--out", tmp_path / "run")
    assert code == 0, err
    assert s["mode"] == "realtime" and s["run"]["cycles"] == 400 and s["run"]["failsafes"] == 0
    fw = json.loads((tmp_path / "run" / "firmware_stats.json").read_text())
    assert fw["mode"] == "realtime" and fw["cycles"] > 0
    assert_no_orphans(s)


@pytest.mark.slow
def test_attitude_mode_steps(tmp_path, coeffs):
    """Attitude setpoints (SET_ATTITUDE_TARGET with a quaternion) through the firmware's outer loop."""
    scn = tmp_path / "att.toml"
    scn.write_text(
        "[scenario]\nname = 'att'\nduration_s = 3.0\nmode = 'attitude'\n"
        "[[events]]\ntime_s = 0.2\naxis = 'pitch'\nkind = 'step'\namplitude = 5\nunit = 'deg'\n"
        "[[events]]\ntime_s = 0.2\naxis = 'roll'\nkind = 'step'\namplitude = -3\nunit = 'deg'\n"
    )
    out = tmp_path / "run"
    # the attitude-mode figures drawn too (no other flight draws them; test_sitl_plots draws rate mode)
    code, s, err = sitl("--coeffs", coeffs, "--scenario", scn, "--out", out, "--figures", "wait")
    assert code == 0, err
    for ax in ("pitch", "roll"):
        st = s["axes"][ax]["step"]
        assert abs(st["final_error"]) < 0.05 * abs(st["amplitude"])  # the angle reached the command
    m = mavutil.mavlink_connection(str(out / "hil.tlog"), dialect="common")
    sp = m.recv_match(type="SET_ATTITUDE_TARGET")
    assert not sp.type_mask & 128  # attitude used
    while sp is not None and sp.q[0] == 1.0:
        sp = m.recv_match(type="SET_ATTITUDE_TARGET")
    roll, pitch, _ = contract_euler(sp.q)
    assert pitch == pytest.approx(np.radians(5), abs=1e-6) and roll == pytest.approx(np.radians(-3), abs=1e-6)
    assert_no_orphans(s)


def contract_euler(q):
    from firmware_model.link.contract import euler_from_quaternion

    return euler_from_quaternion(q)
