"""``fcsitl sitl --actuator-bus can``: the actuator commands travel as DroneCAN ArrayCommand.

Every test runs the CLI (firmware + plant processes, stopped by the orchestrator in ``finally``)
on a udp_multicast bus of its own (a free port per run), in lockstep. Generous answer time-outs
keep wall-clock stalls out of the results; the plant's wait for the ArrayCommand returns as soon
as it is complete, so a long wait costs nothing when nothing is lost.
"""

from __future__ import annotations

import can
import numpy as np
import pytest
from dronecan.transport import Frame as DFrame
from dronecan.transport import Transfer as DTransfer
from sitl_helpers import assert_no_orphans, multicast_unavailable, sitl

from fcsitl.airframe import load_airframe
from fcsitl.plant.core import read_csv
from fcsitl.sitl.crosscheck import closed_loop_impulses
from firmware_model import coeffs as schema
from firmware_model.link import dronecan_codec as dc

SCN = """
[scenario]
name = "can"
duration_s = {dur}
mode = "rate"
[noise]
gyro_bias_rad_s = {{ pitch = 0.001, roll = -0.001 }}
[plant]
servo = "ideal"
[[events]]
time_s = 0.1
axis = "both"
kind = "step"
amplitude = 0.05
[[events]]
time_s = 0.8
axis = "pitch"
kind = "step"
amplitude = -0.08
"""


pytestmark = pytest.mark.skipif(bool(multicast_unavailable()), reason="udp_multicast unavailable")


@pytest.fixture(scope="module")
def coeffs(tmp_path_factory):
    from fcsitl.design.cache import default_coefficient_files

    files = default_coefficient_files(tmp_path_factory.mktemp("coeffs"))
    return f"{files['pitch']},{files['roll']}"


@pytest.fixture(scope="module")
def runs(tmp_path_factory, coeffs):
    """The same flight over MAVLink and over CAN (blf logs)."""
    d = tmp_path_factory.mktemp("can_vs_mavlink")
    scn = d / "s.toml"
    scn.write_text(SCN.format(dur=1.5))
    common = ("--coeffs", coeffs, "--scenario", scn, "--seed", 4, "--timeout-ms", 2000)
    code_m, sm, err_m = sitl(*common, "--out", d / "mav")
    code_c, sc, err_c = sitl(
        *common, "--out", d / "can", "--actuator-bus", "can", "--can-log-format", "blf", "--can-wait-ms", 2000
    )
    assert code_m == 0, err_m
    assert code_c == 0, err_c
    assert_no_orphans(sm)
    assert_no_orphans(sc)
    return d / "mav", sm, d / "can", sc


def _col(cols, data, name):
    return data[:, cols.index(name)]


@pytest.mark.slow
def test_can_flight_matches_mavlink_within_float16_quantization(runs):
    """Rate difference bounded by the loop's l1 gain times the float16 rounding of the commands.

    Both flights are the same deterministic lockstep run except for the actuator path: the
    plant applies fl32(u) (MAVLink float) in one and fl16(fl32(u)) (DroneCAN float16, rounded to
    nearest) in the other. Relative to the exact command u, the float32 error is at most
    2^-24 |u| and the float16 one at most 2^-11 |fl16| + 2^-24 |u| (+ 2^-25 absolute below
    float16's normal range). The gyro is float32 in both (<= 2^-24 |gyro| each). The body-rate
    difference at sample n is the convolution of those command (sensor) errors with the closed
    loop's impulse response from the plant input (the gyro) to the body rate (ideal servo, exact
    ZOH plant: the linear loop is what the SITL flies, see test_sitl_e2e), so
    |dy_n| <= sum_j |h_in[j]| b_u[n-j] + sum_j |h_s[j]| b_g[n-j]  (no saturation: checked).
    """
    mav, sm, canrun, sc = runs
    cols, dm = read_csv(mav / "plant.csv")
    _, dcn = read_csv(canrun / "plant.csv")
    assert dm.shape == dcn.shape and dm.shape[0] == 600
    af = load_airframe()
    p = sc["can"]["plant"]
    assert p["cycles_applied"] == 600 and p["cycles_held"] == p["lost"] == p["late"] == p["malformed"] == 0
    for ax in ("roll", "pitch"):
        um, uc = _col(cols, dm, f"u_{ax}"), _col(cols, dcn, f"u_{ax}")
        # the CAN run applied float16 commands (every one exactly representable), MAVLink did not
        assert all(dc.quantize(v) == v for v in uc)
        assert sum(dc.quantize(v) != v for v in um) > 0.9 * len(um)
        c = schema.load(sm["controllers"][ax]["file"])
        assert max(np.abs(um).max(), np.abs(uc).max()) < min(-c.u_min, c.u_max)  # linear: no saturation
        h = closed_loop_impulses(c, af.axis(ax), len(um))
        b_u = 2.0**-11 * np.abs(uc) + 2.0**-23 * (np.abs(uc) + np.abs(um)) + 2.0**-25
        g = np.abs(_col(cols, dm, f"gyro_{ax}")) + np.abs(_col(cols, dcn, f"gyro_{ax}"))
        b_g = 2.0**-24 * g
        n = len(um)
        bound = np.convolve(np.abs(h["h_input"]), b_u)[:n] + np.convolve(np.abs(h["h_sensor"]), b_g)[:n]
        dy = _col(cols, dcn, f"rate_{ax}") - _col(cols, dm, f"rate_{ax}")
        l1 = np.abs(h["h_input"]).sum()
        print(
            f"{ax}: max |dy| = {np.abs(dy).max():.3g} rad/s, pointwise bound max {bound.max():.3g}, "
            f"l1 gain {l1:.3g} x 2^-11 x max|u| {np.abs(uc).max():.3g} = {l1 * 2**-11 * np.abs(uc).max():.3g}"
        )
        assert np.abs(dy).max() > 0  # the float16 commands were the ones applied
        assert np.all(np.abs(dy) <= bound), f"{ax}: worst ratio {np.max(np.abs(dy) / np.maximum(bound, 1e-300)):.3g}"
        assert np.abs(_col(cols, dm, f"rate_{ax}")).max() > 0.04  # a real response


def _transfers(msgs, rx):
    out, cur = [], {}
    for msg in msgs:
        if msg.is_rx != rx:
            continue
        f = DFrame(msg.arbitration_id, bytes(msg.data))
        if f.start_of_transfer:
            cur[msg.arbitration_id] = []
        cur.setdefault(msg.arbitration_id, []).append(f)
        if f.end_of_transfer:
            t = DTransfer()
            t.from_frames(cur.pop(msg.arbitration_id))
            out.append(t)
    return out


@pytest.mark.slow
def test_can_logs_decode_as_array_command_and_status(runs):
    _, _, canrun, sc = runs
    cols, d = read_csv(canrun / "plant.csv")
    assert sc["files"]["plant_can_log"].endswith("plant_can.blf")
    plant_log = list(can.LogReader(sc["files"]["plant_can_log"]))
    fw_log = list(can.LogReader(sc["files"]["firmware_can_log"]))
    p, f = sc["can"]["plant"], sc["can"]["firmware"]
    assert len(plant_log) == p["frames_sent"] + p["frames_received"]
    assert len(fw_log) == f["frames_sent"] + f["frames_received"]
    # the plant received exactly the ArrayCommands it applied, one per cycle, tid = cycle mod 32
    cmds = _transfers(plant_log, rx=True)
    assert len(cmds) == len(d) == len(_transfers(fw_log, rx=False))
    for k, t in enumerate(cmds):
        assert t.payload._type.full_name == "uavcan.equipment.actuator.ArrayCommand"
        assert t.transfer_id == k % 32 and t.source_node_id == dc.FIRMWARE_NODE_ID
        got = {c.actuator_id: c.command_value for c in t.payload.commands}
        assert got == {
            dc.ACTUATOR_ID["roll"]: d[k, cols.index("u_roll")],
            dc.ACTUATOR_ID["pitch"]: d[k, cols.index("u_pitch")],
        }
    # Status after stepping cycle k reports the deflection at sample k + 1 (ideal servo)
    sts = _transfers(plant_log, rx=False)
    assert len(sts) == 2 * len(d)
    for i, t in enumerate(sts[:-2]):
        k, a = divmod(i, 2)
        assert t.payload._type.full_name == "uavcan.equipment.actuator.Status"
        assert t.transfer_id == k % 32 and t.source_node_id == dc.SERVO_NODE_ID_BASE + t.payload.actuator_id
        axis = {v: n for n, v in dc.ACTUATOR_ID.items()}[t.payload.actuator_id]
        assert t.payload.position == dc.quantize(d[k + 1, cols.index(f"defl_{axis}")])
    fw_status = _transfers(fw_log, rx=True)
    assert len(fw_status) == f["status_received"] >= 2 * len(d) - 4  # all but the last cycle's
    assert f["status_timeouts"] == 0 and not f["failsafe"] and sc["run"]["servo_failsafes"] == 0


@pytest.mark.slow
def test_injected_frame_loss_is_counted_not_fatal(tmp_path, coeffs):
    scn = tmp_path / "s.toml"
    scn.write_text(SCN.format(dur=1.0))
    code, s, err = sitl(
        "--coeffs",
        coeffs,
        "--scenario",
        scn,
        "--out",
        tmp_path / "run",
        "--timeout-ms",
        2000,
        "--actuator-bus",
        "can",
        "--can-drop-every",
        101,
        "--can-drop-status-every",
        53,
    )
    assert code == 0 and s["ok"], err
    assert s["run"]["cycles"] == 400 and s["run"]["servo_failsafes"] == 0
    p, f = s["can"]["plant"], s["can"]["firmware"]
    # commands: each dropped frame (never two of one 2-frame transfer) kills one transfer; all
    # of those are lost cycles except kills of extra copies (cycle-0 re-sends while holding)
    dropped, extra = f["fault_dropped"], f["transfers_sent"] - 400
    assert dropped == f["frames_sent"] // 101 and dropped >= 7
    assert dropped - extra <= p["lost"] <= dropped
    assert p["cycles_held"] >= p["lost"] and p["cycles_applied"] == 400 - p["cycles_held"]
    assert p["orphan_frames"] + p["incomplete_transfers"] >= p["lost"] - 1  # (the very last may be neither)
    # Status: every dropped frame is a gap in a servo's transfer ids, except in the tail the
    # firmware never read (sent after the last HIL_SENSOR)
    sdrop = p["fault_dropped"]
    assert sdrop == p["frames_sent"] // 53 and sdrop >= 20
    tail = p["status_sent"] - f["status_received"] - sdrop
    assert tail >= 0 and sdrop - tail <= f["status_lost"] <= sdrop
    assert f["status_timeouts"] == 0
    for side, st in (("firmware", f), ("plant", p)):  # default .asc logs, dropped frames never logged as Rx
        logged = list(can.LogReader(s["files"][f"{side}_can_log"]))
        assert s["files"][f"{side}_can_log"].endswith(".asc")
        assert len(logged) == st["frames_sent"] + st["frames_received"]
        assert sum(m.is_rx for m in logged) == st["frames_received"]
    assert_no_orphans(s)


@pytest.mark.slow
def test_firmware_fails_safe_when_servo_status_stops(tmp_path, coeffs):
    scn = tmp_path / "s.toml"
    scn.write_text(SCN.format(dur=1.0))
    off = 200  # 0.5 s: mid-flight, step active
    code, s, err = sitl(
        "--coeffs",
        coeffs,
        "--scenario",
        scn,
        "--out",
        tmp_path / "run",
        "--timeout-ms",
        2000,
        "--actuator-bus",
        "can",
        "--can-status-off-after",
        off,
        "--can-wait-ms",
        2000,
    )
    # the planned failsafe opens the loop at 0.5 s (outputs safe): the rate falls back from the step
    # and the stability verdict's tail check names the rising error 'growth' (exit 3) although the
    # linearized loop is stable. Known and left open (issue 25): the tail should be judged only while
    # the loop is closed. The failsafe itself is this test's subject: no interference, run worked.
    assert code in (0, 3), err
    if code == 3:
        (failed,) = s["requirements"]["failed"]
        assert failed.startswith("stability on") and "grows" in failed and "linearized loop is stable" in failed, err
    assert s["interference"] == [], s["interference"]
    f = s["can"]["firmware"]
    assert f["status_timeouts"] == 1 and f["failsafe"] and s["run"]["servo_failsafes"] == 1
    assert s["gcs_link"]["failsafe_seen"]
    assert "Servo status lost: failsafe, outputs safe" in s["gcs_link"]["statustexts"]
    log = (tmp_path / "run" / "firmware.log").read_text()
    assert "failsafe reason=servo_status_lost actuators=0,1" in log
    cols, d = read_csv(tmp_path / "run" / "plant.csv")
    u = d[:, [cols.index("u_roll"), cols.index("u_pitch")]]
    zero = np.all(u == 0.0, axis=1)
    onset = int(np.argmax(zero[off:])) + off
    # the last Status (cycle off-1) is read at sample off or later; silence > 0.1 s = 40 cycles
    assert off + 40 <= onset <= off + 81
    assert np.all(zero[onset:]) and not np.any(zero[off:onset])  # safe outputs from then on
    assert np.all(d[onset:, cols.index("armed")] == 1)  # failsafe, not disarmed
    assert_no_orphans(s)
