"""firmware_model as a process, driven from test-side pymavlink peers on 127.0.0.1.

Every test starts its own firmware on free ports (port 0, read back from the READY line) through
:class:`firmware_model.testing.FirmwareProcess`, which always stops it (SIGINT, kill on timeout).
No assertion depends on timing beyond generous timeouts.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import scipy.signal as sg

from firmware_model.coeffs import validate
from firmware_model.link import contract
from firmware_model.testing import FirmwareProcess, Peer, pi_doc, random_stable_doc

mavlink = contract.mavlink
pytestmark = pytest.mark.timeout(120)
P = contract.CONTROL_INDEX["pitch"]
R = contract.CONTROL_INDEX["roll"]


def _write(path, doc):
    path.write_text(json.dumps(doc))
    return str(path)


@pytest.fixture
def files(tmp_path):
    f = {
        "pi_pitch": _write(tmp_path / "pi_pitch.json", pi_doc(0.5, 2.0, axis="pitch")),
        "pi_roll": _write(tmp_path / "pi_roll.json", pi_doc(0.4, 1.0, axis="roll")),
        "ss4_pitch": _write(
            tmp_path / "ss4_pitch.json",
            random_stable_doc(
                4, 1, seed=11, axis="pitch", outer_loop={"attitude_gain_1_s": 5.0, "rate_limit_rad_s": 0.7}
            ),
        ),
        "di_roll": _write(
            tmp_path / "di_roll.json",
            random_stable_doc(2, 3, seed=12, axis="roll", inputs=("attitude_cmd", "attitude", "rate")),
        ),
    }
    return f


def _peers(fw):
    sim = Peer(fw.hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID)
    gcs = Peer(fw.gcs)
    gcs.send(gcs.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    return sim, gcs


def _step(sim, t_us, roll=0.0, pitch=0.0, p=0.0, q=0.0, timeout=5.0):
    """One lockstep exchange: HIL_SENSOR + HIL_STATE_QUATERNION, wait for the answer."""
    sim.hil_sensor(t_us, p, q)
    sim.hil_state(t_us, roll, pitch)
    return sim.recv("HIL_ACTUATOR_CONTROLS", timeout, where=lambda m: m.time_usec == t_us)


def _loop_stats(gcs):
    ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    got = {}
    while len(got) < len(contract.LOOP_STAT_NAMES):
        m = gcs.recv("NAMED_VALUE_FLOAT", 5.0)
        assert m is not None, f"missing loop stats, got {sorted(got)}"
        name = m.name.decode() if isinstance(m.name, bytes) else m.name
        got[name] = m.value
    return got


def _set(gcs, name, value, kind=mavlink.MAV_PARAM_TYPE_REAL32):
    gcs.send(gcs.mav.param_set_encode(contract.FIRMWARE_SYSID, contract.FIRMWARE_COMPID, name.encode(), value, kind))
    m = gcs.recv("PARAM_VALUE", 5.0, where=lambda m: _pid(m) == name)
    assert m is not None
    return m.param_value


def _slow_link(gcs):
    """Lockstep link loss is judged on wall time; tests that pause between steps use 10 s."""
    assert _set(gcs, "HIL_TIMEOUT_S", 10.0) == 10.0


def _arm(gcs):
    ack = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None
    return ack.result


# ------------------------------------------------------------------------- lockstep
@pytest.mark.slow
def test_lockstep_answers_one_for_one(files, tmp_path):
    stats = tmp_path / "stats.json"
    with FirmwareProcess(
        ["--coeffs", f"{files['pi_pitch']},{files['pi_roll']}", "--lockstep", "--stats-file", str(stats)]
    ) as fw:
        sim, gcs = _peers(fw)
        n = 200
        for k in range(n):
            m = _step(sim, 1000 + k * 2500)
            assert m is not None, f"no answer to sensor {k}"
            assert m.flags & contract.FLAG_LOCKSTEP
            assert m.mode & contract.MODE_HIL and not m.mode & contract.MODE_ARMED
        # attitude first, then the sensor: answered at once with the matching attitude
        for k in range(n, n + 20):
            t = 1000 + k * 2500
            sim.hil_state(t)
            sim.hil_sensor(t)
            assert sim.recv("HIL_ACTUATOR_CONTROLS", 5.0, where=lambda m, t=t: m.time_usec == t) is not None
        n += 20
        # a burst of sensors without attitude and without waiting: still exactly one answer each
        t0 = 1000 + n * 2500
        burst = [t0 + k * 2500 for k in range(50)]
        for t in burst:
            sim.hil_sensor(t, 0.0, 0.0)
        got = sim.collect(1.5, "HIL_ACTUATOR_CONTROLS")
        assert sorted(m.time_usec for m in got) == burst
        assert len(sim.collect(0.3, "HIL_ACTUATOR_CONTROLS")) == 0  # nothing extra
        sim.close()
        gcs.close()
    assert fw.proc.returncode == 0
    st = json.loads(stats.read_text())
    assert st["hil"]["lockstep_answers"] == st["hil"]["actuator_tx"] == n + 50
    assert st["hil"]["stale_attitude"] == 50  # only the burst lacked attitude
    assert st["cycles"] == n + 50 and st["overruns"] == 0
    assert st["jitter_us"]["max"] == 0.0  # sensor time advanced by exactly one period each time


def test_wire_outputs_equal_dlsim(files, tmp_path):
    """Attitude mode, hold scenario (attitude command 0): pitch order-4 rate_error controller behind
    the outer loop, roll DI controller fed (attitude_cmd, attitude, rate). The answers equal the files'
    discrete systems simulated by dlsim on the same (float32-transported) inputs, to float32 rounding."""
    stats = tmp_path / "stats.json"
    cp, cr = validate(json.loads(open(files["ss4_pitch"]).read())), validate(json.loads(open(files["di_roll"]).read()))
    rng = np.random.default_rng(3)
    n = 240
    q_in = rng.normal(size=n) * 0.3
    p_in = rng.normal(size=n) * 0.3
    th = rng.normal(size=n) * 0.1
    ph = rng.normal(size=n) * 0.1
    with FirmwareProcess(
        ["--coeffs", f"{files['ss4_pitch']},{files['di_roll']}", "--mode", "attitude", "--stats-file", str(stats)]
    ) as fw:
        sim, gcs = _peers(fw)
        assert _step(sim, 0) is not None  # link up, disarmed: zero output
        assert _arm(gcs) == mavlink.MAV_RESULT_ACCEPTED
        out = []
        for k in range(n):
            m = _step(sim, (k + 1) * 2500, roll=ph[k], pitch=th[k], p=p_in[k], q=q_in[k])
            assert m is not None and m.mode & contract.MODE_ARMED
            out.append((m.controls[P], m.controls[R]))
    out = np.array(out)
    # what the firmware received: float32 gyro; attitude from the float32 quaternion
    f32 = lambda x: np.float64(np.float32(x))  # noqa: E731
    rate_q = np.array([f32(v) for v in q_in])
    rate_p = np.array([f32(v) for v in p_in])
    att = np.array(
        [
            contract.euler_from_quaternion([f32(v) for v in contract.quaternion_from_euler(a, b, 0.0)])
            for a, b in zip(ph, th, strict=True)
        ]
    )
    gain, lim = 5.0, 0.7  # the pitch file's outer_loop
    rc = np.clip(gain * (0.0 - att[:, 1]), -lim, lim)
    y_p = sg.dlsim((cp.A, cp.B, cp.C, cp.D, cp.dt), (rc - rate_q)[:, None])[1][:, 0]
    u_r = np.column_stack([np.zeros(n), att[:, 0], rate_p])
    y_r = sg.dlsim((cr.A, cr.B, cr.C, cr.D, cr.dt), u_r)[1][:, 0]
    assert np.max(np.abs(y_p)) < 1 and np.max(np.abs(y_r)) < 1  # unsaturated
    assert np.max(np.abs(y_p)) > 1e-3 and np.max(np.abs(y_r)) > 1e-3
    np.testing.assert_array_equal(out[:, 0], y_p.astype(np.float32))
    np.testing.assert_array_equal(out[:, 1], y_r.astype(np.float32))
    st = json.loads(stats.read_text())
    assert st["cycles"] == n + 1 and st["hil"]["lockstep_answers"] == n + 1
    assert st["hil"]["stale_attitude"] == 0 and st["rejected_sensors"] == 0
    assert st["controllers"]["roll"]["inputs"] == ["attitude_cmd", "attitude", "rate"]
    assert st["exit"] == "signal"


def test_rejected_sensors_are_counted_and_not_fed(files, tmp_path):
    stats = tmp_path / "stats.json"
    with FirmwareProcess(["--coeffs", files["pi_pitch"], "--mode", "rate", "--stats-file", str(stats)]) as fw:
        sim, gcs = _peers(fw)
        assert _step(sim, 0) is not None
        assert _arm(gcs) == mavlink.MAV_RESULT_ACCEPTED
        a = _step(sim, 2500, q=0.1)
        b = _step(sim, 5000, q=float("nan"))  # rejected: held, not fed
        c = _step(sim, 7500, q=100.0)  # beyond the gyro range: rejected
        d = _step(sim, 10000, q=0.1, pitch=0.0)
        sim.hil_sensor(12500, 0.0, 0.1)
        sim.hil_state(12500, quat=[3.0, 0.0, 0.0, 0.0])  # not a unit quaternion: rejected
        e = sim.recv("HIL_ACTUATOR_CONTROLS", 5.0, where=lambda m: m.time_usec == 12500)
        assert None not in (a, b, c, d, e)
        assert b.controls[P] == a.controls[P] and c.controls[P] == a.controls[P]
        # the second accepted sample continues the controller as if the bad ones never came
        cpi = validate(pi_doc(0.5, 2.0))
        y = sg.dlsim((cpi.A, cpi.B, cpi.C, cpi.D, cpi.dt), np.full((2, 1), -np.float32(0.1)))[1][:, 0]
        assert d.controls[P] == np.float32(y[1])
    st = json.loads(stats.read_text())
    assert st["rejected_sensors"] == 3


# ------------------------------------------------------------------------- arming, commands
@pytest.mark.slow
def test_arm_disarm_ack_and_commands(files):
    with FirmwareProcess(["--coeffs", files["pi_pitch"], "--mode", "rate"]) as fw:
        sim, gcs = _peers(fw)
        _slow_link(gcs)
        hb = gcs.recv("HEARTBEAT", 5.0)
        assert hb.type == mavlink.MAV_TYPE_HELICOPTER and hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_HIL_ENABLED and not hb.base_mode & contract.MODE_ARMED
        assert hb.system_status == mavlink.MAV_STATE_STANDBY
        # no plant link yet: arming refused
        assert _arm(gcs) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert _step(sim, 0) is not None
        assert _arm(gcs) == mavlink.MAV_RESULT_ACCEPTED
        hb = gcs.recv("HEARTBEAT", 5.0, where=lambda m: m.base_mode & contract.MODE_ARMED)
        assert hb is not None and hb.system_status == mavlink.MAV_STATE_ACTIVE
        m = _step(sim, 2500, q=0.2)
        assert m.mode & contract.MODE_ARMED and m.controls[P] != 0.0
        ack = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        m = _step(sim, 5000, q=0.2)
        assert not m.mode & contract.MODE_ARMED and m.controls[P] == 0.0 and m.controls[R] == 0.0
        # unsupported command -> UNSUPPORTED; every COMMAND_LONG gets an ACK
        ack = gcs.command(mavlink.MAV_CMD_NAV_LAND)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        assert ack.target_system == contract.GCS_SYSID
        # REQUEST_MESSAGE
        ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.recv("AUTOPILOT_VERSION", 5.0) is not None
        ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HIL_GPS)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        # a command for another system is dropped (no ACK) and counted
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=42, timeout=0.5) is None
        assert _loop_stats(gcs)["foreign"] == 1
        # SET_MESSAGE_INTERVAL: ATTITUDE at 50 Hz, then off
        ack = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 20000)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        n50 = len(gcs.collect(1.0, "ATTITUDE"))
        ack = gcs.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.recv("MESSAGE_INTERVAL", 5.0).interval_us == 20000
        ack = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        gcs.collect(0.2)
        n_off = len(gcs.collect(1.0, "ATTITUDE"))
        assert n50 >= 20 and n_off == 0  # 50 Hz nominal; generous lower bound
        ack = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIL_GPS, 1000)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        # streamed telemetry content
        ss = gcs.recv("SYS_STATUS", 5.0)
        assert ss is not None and ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
        so = gcs.recv("SERVO_OUTPUT_RAW", 5.0)
        assert so.servo2_raw == contract.PWM_CENTER_US  # disarmed: pitch output 0


def test_set_attitude_target_drives_the_setpoint(files):
    with FirmwareProcess(["--coeffs", f"{files['ss4_pitch']},{files['pi_roll']}", "--mode", "attitude"]) as fw:
        sim, gcs = _peers(fw)
        _slow_link(gcs)
        assert _step(sim, 0) is not None
        assert _arm(gcs) == mavlink.MAV_RESULT_ACCEPTED
        q = contract.quaternion_from_euler(0.0, 0.1, 0.0)
        gcs.send(
            gcs.mav.set_attitude_target_encode(
                0,
                contract.FIRMWARE_SYSID,
                contract.FIRMWARE_COMPID,
                contract.IGNORE_ROLL_RATE
                | contract.IGNORE_PITCH_RATE
                | contract.IGNORE_YAW_RATE
                | contract.IGNORE_THRUST,
                q,
                0,
                0,
                0,
                0,
            )
        )
        time.sleep(0.2)  # let the datagram arrive before the next cycle (no assertion on time)
        _step(sim, 2500)
        at = gcs.recv("ATTITUDE_TARGET", 5.0, where=lambda m: abs(m.body_pitch_rate) > 0)
        assert at is not None
        assert contract.euler_from_quaternion(at.q)[1] == pytest.approx(0.1, abs=1e-6)
        assert at.body_pitch_rate == pytest.approx(min(5.0 * 0.1, 0.7), abs=1e-6)  # file's outer loop
        # rate setpoint: 128 ignores attitude
        gcs.send(
            gcs.mav.set_attitude_target_encode(
                0,
                contract.FIRMWARE_SYSID,
                contract.FIRMWARE_COMPID,
                contract.IGNORE_ATTITUDE | contract.IGNORE_THRUST,
                [1, 0, 0, 0],
                0.0,
                0.3,
                0.0,
                0.0,
            )
        )
        time.sleep(0.2)
        _step(sim, 5000)
        at = gcs.recv("ATTITUDE_TARGET", 5.0, where=lambda m: abs(m.body_pitch_rate - 0.3) < 1e-6)
        assert at is not None and at.type_mask & contract.IGNORE_ATTITUDE


# ------------------------------------------------------------------------- parameters
def _all_params(gcs):
    gcs.send(gcs.mav.param_request_list_encode(contract.FIRMWARE_SYSID, contract.FIRMWARE_COMPID))
    first = gcs.recv("PARAM_VALUE", 5.0)
    assert first is not None
    got = {first.param_index: first}
    while len(got) < first.param_count:
        m = gcs.recv("PARAM_VALUE", 5.0)
        assert m is not None, f"only {len(got)} of {first.param_count} params"
        assert m.param_count == first.param_count
        got[m.param_index] = m
    return got


def _pid(m):
    return m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id


@pytest.mark.slow
def test_parameter_protocol_round_trip(files, tmp_path):
    params_file = tmp_path / "params.json"
    two_pitch = f"{files['pi_pitch']},{files['ss4_pitch']},{files['pi_roll']}"
    with FirmwareProcess(["--coeffs", two_pitch, "--params", str(params_file)]) as fw:
        sim, gcs = _peers(fw)
        allp = _all_params(gcs)
        count = len(allp)
        names = {_pid(m): m for m in allp.values()}
        assert sorted(allp) == list(range(count)) and len(names) == count
        for must in (
            "ATT_GAIN_P",
            "ATT_GAIN_R",
            "RATE_LIM_P",
            "SP_ATT_MAX",
            "SP_RATE_MAX",
            "HIL_TIMEOUT_S",
            "CTRL_PITCH",
            "CTRL_ROLL",
            "SR_ATTITUDE",
            "FLT_MODE",
        ):
            assert must in names
        assert names["CTRL_PITCH"].param_type == mavlink.MAV_PARAM_TYPE_INT32
        # read by name and by index
        gcs.send(gcs.mav.param_request_read_encode(1, 1, b"ATT_GAIN_P", -1))
        byname = gcs.recv("PARAM_VALUE", 5.0)
        assert _pid(byname) == "ATT_GAIN_P"
        gcs.send(gcs.mav.param_request_read_encode(1, 1, b"", byname.param_index))
        byidx = gcs.recv("PARAM_VALUE", 5.0)
        assert _pid(byidx) == "ATT_GAIN_P" and byidx.param_value == byname.param_value
        # a second ground station joins
        other = Peer(fw.gcs)
        other.send(other.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        assert other.recv("HEARTBEAT", 5.0) is not None
        # set in range -> PARAM_VALUE with the new value, to every ground station
        gcs.send(gcs.mav.param_set_encode(1, 1, b"ATT_GAIN_P", 6.5, mavlink.MAV_PARAM_TYPE_REAL32))
        m = gcs.recv("PARAM_VALUE", 5.0, where=lambda m: _pid(m) == "ATT_GAIN_P")
        assert m.param_value == pytest.approx(6.5) and m.param_count == count
        m2 = other.recv("PARAM_VALUE", 5.0, where=lambda m: _pid(m) == "ATT_GAIN_P")
        assert m2 is not None and m2.param_value == pytest.approx(6.5)
        other.close()
        # out of range -> PARAM_VALUE with the unchanged value, and a STATUSTEXT
        gcs.send(gcs.mav.param_set_encode(1, 1, b"ATT_GAIN_P", 1e6, mavlink.MAV_PARAM_TYPE_REAL32))
        m = gcs.recv("PARAM_VALUE", 5.0, where=lambda m: _pid(m) == "ATT_GAIN_P")
        assert m.param_value == pytest.approx(6.5)
        assert gcs.recv("STATUSTEXT", 5.0, where=lambda m: "out of range" in str(m.text)) is not None
        # unknown name -> PARAM_ERROR
        gcs.send(gcs.mav.param_set_encode(1, 1, b"NO_SUCH", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
        e = gcs.recv("PARAM_ERROR", 5.0)
        assert e is not None and e.error == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST
        # switch the pitch controller while disarmed: reloads the file
        gcs.send(gcs.mav.param_set_encode(1, 1, b"CTRL_PITCH", 1, mavlink.MAV_PARAM_TYPE_INT32))
        m = gcs.recv("PARAM_VALUE", 5.0, where=lambda m: _pid(m) == "CTRL_PITCH")
        assert m.param_value == 1
        # a bad file is refused and the old controller stays
        with open(files["pi_pitch"], "a") as f:
            f.write("garbage")
        gcs.send(gcs.mav.param_set_encode(1, 1, b"CTRL_PITCH", 0, mavlink.MAV_PARAM_TYPE_INT32))
        m = gcs.recv("PARAM_VALUE", 5.0, where=lambda m: _pid(m) == "CTRL_PITCH")
        assert m.param_value == 1
        # armed: switching refused
        _slow_link(gcs)
        assert _step(sim, 0) is not None
        assert _arm(gcs) == mavlink.MAV_RESULT_ACCEPTED
        gcs.send(gcs.mav.param_set_encode(1, 1, b"CTRL_PITCH", 1, mavlink.MAV_PARAM_TYPE_INT32))
        m = gcs.recv("PARAM_VALUE", 5.0, where=lambda m: _pid(m) == "CTRL_PITCH")
        assert m.param_value == 1
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink.MAV_RESULT_ACCEPTED
        # persist
        ack = gcs.command(mavlink.MAV_CMD_PREFLIGHT_STORAGE, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert len(_all_params(gcs)) == count  # count stable
    assert any("reload axis=pitch" in ln for ln in fw.lines)
    assert any("reload_refused axis=pitch" in ln for ln in fw.lines)
    saved = json.loads(params_file.read_text())["params"]
    assert saved["ATT_GAIN_P"] == pytest.approx(6.5) and saved["CTRL_PITCH"] == 1
    # a new process loads the stored parameters (CTRL_PITCH=1 selects the order-4 file)
    with FirmwareProcess(
        ["--coeffs", two_pitch.replace(files["pi_pitch"] + ",", files["ss4_pitch"] + ","), "--params", str(params_file)]
    ) as fw2:
        _, gcs2 = _peers(fw2)
        gcs2.send(gcs2.mav.param_request_read_encode(1, 1, b"ATT_GAIN_P", -1))
        assert gcs2.recv("PARAM_VALUE", 5.0).param_value == pytest.approx(6.5)


# ------------------------------------------------------------------------- failsafe
@pytest.mark.slow
def test_link_loss_failsafe_and_recovery(files, tmp_path):
    stats = tmp_path / "stats.json"
    with FirmwareProcess(
        ["--coeffs", files["pi_pitch"], "--realtime", "--mode", "rate", "--stats-file", str(stats)]
    ) as fw:
        sim, gcs = _peers(fw)
        # default HIL_TIMEOUT_S = 0.5 s; the silence below lasts 2 s (a wide margin both ways)

        def feed(seconds, q=0.3):
            """Send a sensor every ~10 ms; return what the plant and the GCS peers received meanwhile."""
            to_sim, to_gcs = [], []
            end = time.monotonic() + seconds
            t = 0
            while time.monotonic() < end:
                sim.hil_sensor(t, 0.0, q)
                t += 10000
                to_sim += sim.collect(0.005, "HIL_ACTUATOR_CONTROLS")
                to_gcs += gcs.collect(0.005)
            return to_sim, to_gcs

        feed(0.3)
        assert _arm(gcs) == mavlink.MAV_RESULT_ACCEPTED
        live, _ = feed(0.5)
        assert any(m.controls[P] != 0.0 for m in live)
        # silence: failsafe -> outputs safe, STATUSTEXT, system_status CRITICAL
        gcs.collect(0.05)
        quiet = sim.collect(2.0, "HIL_ACTUATOR_CONTROLS")
        assert quiet and all(m.controls[P] == contract.SAFE_OUTPUT for m in quiet[-50:])
        assert all(m.mode & contract.MODE_ARMED for m in quiet)  # still armed, outputs safe
        txt = gcs.recv("STATUSTEXT", 5.0, where=lambda m: "lost" in str(m.text))
        assert txt is not None and txt.severity == mavlink.MAV_SEVERITY_CRITICAL
        hb = gcs.recv("HEARTBEAT", 5.0)
        assert hb.system_status == mavlink.MAV_STATE_CRITICAL
        # data returns: recovery (fed long enough to see a heartbeat)
        back, seen = feed(1.5)
        assert any(m.controls[P] != 0.0 for m in back[-20:])
        assert any(m.get_type() == "STATUSTEXT" and "restored" in str(m.text) for m in seen)
        hbs = [m for m in seen if m.get_type() == "HEARTBEAT"]
        assert hbs and hbs[-1].system_status == mavlink.MAV_STATE_ACTIVE
    st = json.loads(stats.read_text())
    assert st["failsafes"] == 1 and not st["failsafe_active"]
    assert len(fw.events("failsafe")) == 1 and len(fw.events("recovered")) == 1


# ------------------------------------------------------------------------- robustness
@pytest.mark.slow
def test_fuzzed_input_is_survived_and_counted(files, tmp_path):
    stats = tmp_path / "stats.json"
    rng = np.random.default_rng(7)
    with FirmwareProcess(["--coeffs", files["pi_pitch"], "--stats-file", str(stats)]) as fw:
        sim, gcs = _peers(fw)
        good_sensor = sim.enc.pack(sim.mav.hil_sensor_encode(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        good_cmd = gcs.enc.pack(gcs.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        sent_bad = 0
        for k in range(100):
            for peer, good in ((sim, good_sensor), (gcs, good_cmd)):
                kind = k % 4
                if kind == 0:  # garbage
                    blob = rng.integers(0, 256, size=int(rng.integers(1, 280)), dtype=np.uint8).tobytes()
                elif kind == 1:  # bad CRC
                    b = bytearray(good)
                    b[-2] ^= 0x5A
                    blob = bytes(b)
                elif kind == 2:  # truncated
                    blob = good[: int(rng.integers(1, len(good) - 1))]
                else:  # unknown message id
                    b = bytearray(good)
                    b[7], b[8], b[9] = 0x11, 0x22, 0x0E
                    blob = bytes(b)
                peer.send_raw(blob)
                sent_bad += 1
            # the loop keeps answering
            m = _step(sim, 2500 * (k + 1))
            assert m is not None, f"no lockstep answer after fuzz round {k}"
        stats_live = _loop_stats(gcs)
        assert stats_live["comm_err"] >= sent_bad * 0.75
        assert stats_live["unknown_id"] >= 50
        ss = gcs.recv("SYS_STATUS", 5.0)
        assert ss.errors_comm == min(int(stats_live["comm_err"]), 0xFFFF) or ss.errors_comm > 0
    st = json.loads(stats.read_text())
    assert fw.proc.returncode == 0
    assert st["comm_errors"] >= sent_bad * 0.75 and st["cycles"] == 100


# ------------------------------------------------------------------------- entry point
def _run(args, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "firmware_model", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow
def test_bad_coefficient_file_is_refused_at_start(tmp_path, files):
    bad = tmp_path / "bad.json"
    doc = pi_doc()
    doc["discrete"]["A"] = [[1.5]]  # tampered: hash mismatch
    bad.write_text(json.dumps(doc))
    r = _run(["--coeffs", str(bad), "--hil", "127.0.0.1:0", "--gcs", "127.0.0.1:0"])
    assert r.returncode == 2 and "sha256 mismatch" in r.stderr and "Traceback" not in r.stderr
    r = _run(["--coeffs", str(tmp_path / "missing.json"), "--hil", "127.0.0.1:0", "--gcs", "127.0.0.1:0"])
    assert r.returncode == 2 and "cannot read" in r.stderr and "Traceback" not in r.stderr
    other_rate = _write(tmp_path / "r200.json", pi_doc(rate_hz=200.0, axis="roll"))
    r = _run(["--coeffs", f"{files['pi_pitch']},{other_rate}", "--hil", "127.0.0.1:0", "--gcs", "127.0.0.1:0"])
    assert r.returncode == 2 and "does not match the loop rate" in r.stderr
    wide = _write(tmp_path / "wide.json", pi_doc(u_max=2.0))
    r = _run(["--coeffs", wide, "--hil", "127.0.0.1:0", "--gcs", "127.0.0.1:0"])
    assert r.returncode == 2 and "normalized output range" in r.stderr


def test_port_in_use_is_a_clear_error(files):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        port = s.getsockname()[1]
        r = _run(["--coeffs", files["pi_pitch"], "--hil", f"127.0.0.1:{port}", "--gcs", "127.0.0.1:0"])
        assert r.returncode == 2
        assert f"127.0.0.1:{port} is already in use" in r.stderr and "--hil" in r.stderr
        assert "Traceback" not in r.stderr
    finally:
        s.close()


def test_sigterm_clean_shutdown_with_stats(files, tmp_path):
    stats = tmp_path / "s.json"
    log = tmp_path / "fw.log"
    fw = FirmwareProcess(["--coeffs", files["pi_pitch"], "--stats-file", str(stats), "--log", str(log)])
    with fw:
        sim, gcs = _peers(fw)
        for k in range(10):
            assert _step(sim, k * 2500) is not None
        fw.stop(signal.SIGTERM)
        assert fw.proc.returncode == 0
    st = json.loads(stats.read_text())
    assert st["exit"] == "signal" and st["cycles"] == 10
    assert log.read_text().splitlines()[-1].split()[2] == "stop"
    # the ports are closed: they can be bound again
    for addr in (fw.hil, fw.gcs):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(addr)
        s.close()


@pytest.mark.slow
def test_realtime_jitter_is_measured(files, tmp_path):
    stats = tmp_path / "rt.json"
    r = _run(
        [
            "--coeffs",
            files["pi_pitch"],
            "--realtime",
            "--duration",
            "1.5",
            "--stats-file",
            str(stats),
            "--hil",
            "127.0.0.1:0",
            "--gcs",
            "127.0.0.1:0",
        ]
    )
    assert r.returncode == 0, r.stderr
    st = json.loads(stats.read_text())
    assert st["mode"] == "realtime" and st["exit"] == "duration"
    # counts and consistency only (no timing luck): about 600 cycles in 1.5 s at 400 Hz
    assert st["cycles"] > 100
    assert st["jitter_us"]["samples"] == st["cycles"] - 1
    assert st["latency_us"]["samples"] == st["cycles"]
    j = st["jitter_us"]
    assert 0.0 <= j["p50"] <= j["p99"] <= j["max"] < 1e7
    assert st["cycles"] + st["overruns"] <= 1.5 * 400 * 1.5


def test_gcs_peer_gets_telemetry_without_speaking_first(files):
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    try:
        with FirmwareProcess(["--coeffs", files["pi_pitch"], "--gcs-peer", f"127.0.0.1:{port}"]):
            from firmware_model.link.mavio import Decoder

            dec = Decoder(own_sysid=contract.GCS_SYSID)
            listener.settimeout(5.0)
            got = []
            while not any(m.get_type() == "HEARTBEAT" for m in got):
                data, _ = listener.recvfrom(65536)
                got += dec.decode(data)
            hb = next(m for m in got if m.get_type() == "HEARTBEAT")
            assert hb.get_srcSystem() == contract.FIRMWARE_SYSID and hb.type == mavlink.MAV_TYPE_HELICOPTER
    finally:
        listener.close()
