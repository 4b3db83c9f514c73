"""Every interference kind on both clocks, each from a real mid-flight cause, with a MAVSDK ground
station attached (issue 24; docs/sitl.md, the kind x clock table): by MAVSDK itself (disarm,
parameter, setpoints) or by a real cause (the plant paused past the link-loss time-out: failsafe;
the firmware starved of CPU: stale answers). Each run's exit code and names are checked.

The flights and the ground station are tests/test_mavsdk.py's (every process stopped in
``finally``, a paused one continued first).
"""

from __future__ import annotations

import json
import threading
import time
from contextlib import contextmanager

import pytest
from mavsdk.plugins.mavlink_direct import MavlinkMessage
from sitl_helpers import assert_no_orphans
from test_mavsdk import Flight, Gcs

from fcsitl.sitl.exitcodes import EXIT_INTERFERENCE
from firmware_model.rtsched import DEFAULT_PRIORITY, RealtimeScheduling

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def coeffs(tmp_path_factory):
    from fcsitl.design.cache import default_coefficient_files

    files = default_coefficient_files(tmp_path_factory.mktemp("designs"), method="hinf")
    return f"{files['pitch']},{files['roll']}"


# --------------------------------------------------------------------------- every verdict, both clocks
def _disarm(fl, gcs):
    _tel, _param, action, _ = gcs.plugins()
    action.disarm()  # SUCCESS: ACCEPTED
    time.sleep(0.3)
    action.arm()  # and armed again (ACCEPTED): the flight was still flown disarmed for a while


def _param(fl, gcs):
    _tel, param, _action, _ = gcs.plugins()
    param.set_param_float("SP_RATE_MAX", 3.0)


def _setpoints(fl, gcs):
    *_, direct = gcs.plugins()
    fields = {"time_boot_ms": 0, "target_system": 1, "target_component": 1, "type_mask": 196}
    fields.update({"q": [1.0, 0.0, 0.0, 0.0], "body_roll_rate": 0.0, "body_pitch_rate": 0.3, "body_yaw_rate": 0.0})
    fields.update({"thrust": 0.0, "thrust_body": [0.0, 0.0, 0.0]})
    for _ in range(5):
        direct.send_message(MavlinkMessage("SET_ATTITUDE_TARGET", 245, 190, 1, 1, json.dumps(fields)))
        time.sleep(0.02)


@contextmanager
def _on_time():
    """This thread under SCHED_FIFO while it pauses and continues a process: its sleeps then end
    on time on a loaded machine (under normal scheduling a 0.19 s sleep overslept past the
    firmware's 0.5 s link time-out once, and the starved firmware also named a failsafe)."""
    sched = RealtimeScheduling()
    sched.enter(DEFAULT_PRIORITY + 1)
    try:
        yield
    finally:
        sched.leave()


def _pause_plant(fl, gcs):
    """The plant silent for 0.8 s (> HIL_TIMEOUT_S = 0.5 s): the firmware's link-loss failsafe
    (and < the real-time plant's own 1.1 s time-out, after which it would end the flight)."""
    with _on_time():
        fl.pause("plant")
        time.sleep(0.8)
        fl.resume("plant")


def _starve_firmware(fl, gcs):
    """The firmware stopped 150 ms of every 200 ms from the start of the flight until the run
    disarms: late answers (well inside the firmware's 0.5 s and the plant's 1.1 s link time-outs).
    The 50 ms it runs let it work off the plant's re-sent samples on a loaded machine too (with
    10 ms in every 200 ms a loaded machine's firmware fell further behind with every pause, until
    the lockstep plant saw 50 cycles in a row unanswered and ended the flight: exit 1, not 4)."""
    with _on_time():
        while not fl.disarmed.is_set() and fl.p.poll() is None:
            fl.pause("firmware")
            time.sleep(0.15)
            fl.resume("firmware")
            time.sleep(0.05)


# kind, clock -> (what does it, flight duration [s], extra options, the names the verdict gives)
CASES = {
    ("disarmed", "lockstep"): (_disarm, 24.0, (), ["disarmed"]),
    ("disarmed", "realtime"): (_disarm, 5.0, (), ["disarmed"]),
    ("params_changed", "lockstep"): (_param, 24.0, (), ["params_changed"]),
    ("params_changed", "realtime"): (_param, 5.0, (), ["params_changed"]),
    ("foreign_setpoints", "lockstep"): (_setpoints, 24.0, (), ["foreign_setpoints"]),
    ("foreign_setpoints", "realtime"): (_setpoints, 5.0, (), ["foreign_setpoints"]),
    ("failsafe", "lockstep"): (_pause_plant, 24.0, (), ["failsafe"]),
    # real time: the paused plant also misses 0.8 s of its own deadlines (320 cycles)
    ("failsafe", "realtime"): (_pause_plant, 5.0, (), ["failsafe", "deadline_misses"]),
    ("stale_answers", "lockstep"): (_starve_firmware, 3.0, ("--timeout-ms", "10", "--no-dataflash"), ["stale_answers"]),
    # real time: the starved firmware also overruns its own deadlines
    ("stale_answers", "realtime"): (_starve_firmware, 5.0, (), ["stale_answers", "deadline_misses"]),
}


@pytest.mark.parametrize(("kind", "clock"), list(CASES), ids=[f"{k}-{c}" for k, c in CASES])
def test_every_interference_is_named_on_both_clocks(tmp_path, coeffs, kind, clock):
    """One interference mid-flight (MAVSDK attached on the firmware's GCS port in every case): exit
    code 4 and the kind named in summary.json and on stderr, in lockstep and in real time."""
    act, dur, extra, expect = CASES[(kind, clock)]
    fl = Flight(tmp_path, coeffs, realtime=clock == "realtime", dur=dur, extra=extra)
    gcs = None
    try:
        fl.wait(fl.ready, "firmware ready")
        gcs = Gcs(fl.gcs)
        # discovery waits for the firmware's next 1 Hz HEARTBEAT: beside the flight, so that the
        # starving (from the start of the flight) never waits for it
        found = []
        t = threading.Thread(target=lambda: found.append(gcs.discover()[0]), daemon=True)
        t.start()
        if act is not _starve_firmware:
            t.join(15)  # the others act through MAVSDK
        fl.wait(fl.armed, "armed; flying")
        if act is not _starve_firmware:
            time.sleep(1.0 if clock == "realtime" else 0.3)  # inside the flight (lockstep: 24 s sim at <= 10x)
        act(fl, gcs)
        t.join(15)
        assert found and found[0] is not None, "MAVSDK did not discover the firmware"
        code, s, err = fl.finish()
    finally:
        if gcs is not None:
            gcs.close()
        fl.close()
    names = [f["name"] for f in s["interference"]]
    assert code == EXIT_INTERFERENCE and not s["ok"], (names, err[-1500:])
    if clock == "realtime":
        # deadline_misses is also what a loaded machine does to any real-time flight (a stalled
        # plant or firmware): expected where the cause stops a process, tolerated beside the others
        # (it is named apart, never instead of the kind)
        assert [n for n in names if n != "deadline_misses"] == [n for n in expect if n != "deadline_misses"], names
        assert "deadline_misses" in names or "deadline_misses" not in expect, names
    else:
        assert names == expect, s["interference"]
    assert f"interference: {s['interference'][0]['detail']}" in err
    by = {f["name"]: f for f in s["interference"]}
    if kind == "params_changed":
        assert by[kind]["params"] == {"SP_RATE_MAX": 1}
    if kind == "foreign_setpoints":
        (src,) = by[kind]["sources"]
        assert src.startswith("gcs 127.0.0.1:") and by[kind]["count"] == 5
    if kind == "stale_answers" and clock == "lockstep":
        assert "dataflash" not in s["files"] and not (fl.out / "flight.bin").exists()  # --no-dataflash
    assert s["run"]["firmware_scheduling" if clock == "realtime" else "cycles"]
    assert_no_orphans(s)
