"""The firmware's system-identification mode: the chirp law, the mode, the chain, the process.

The chirp is checked bit for bit against an independent transcription of the formula as
docs/../shared reference anchors state it (ArduPilot's ``chirp.cpp``); the process test flies a short sweep in lockstep
from a test-side plant and reads the injected signal back from HIL_ACTUATOR_CONTROLS.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from firmware_model.coeffs import validate
from firmware_model.control import chirp as chirp_mod
from firmware_model.control.chain import MODE_RATE, AxisController, ControlChain
from firmware_model.control.sysid import START_DELAY_S, SysIdMode
from firmware_model.link import contract
from firmware_model.params import ParamTable, sysid_specs
from firmware_model.testing import FirmwareProcess, Peer, pi_doc

mavlink = contract.mavlink


def _reference(t, A, f0, f1, t_in, t_rec, t_out):
    """The formula as the reference anchors write it ("System identification"), transcribed anew."""
    wmin, wmax = 2 * math.pi * f0, 2 * math.pi * f1
    tc = 2.0 / f0
    if t <= 0:
        return 0.0, wmin
    if t <= t_in:
        w = 0.5 - 0.5 * math.cos(math.pi * t / t_in)
    elif t <= t_rec - t_out:
        w = 1.0
    elif t <= t_rec:
        w = 0.5 - 0.5 * math.cos(math.pi * (t - (t_rec - t_out)) / t_out + math.pi)
    else:
        w = 0.0
    if t <= tc:
        return w * A * math.sin(wmin * t - wmin * tc), wmin
    if t > t_rec:
        return 0.0, wmax
    B = math.log(wmax / wmin)
    k = B * (t - tc) / (t_rec - tc)
    return w * A * math.sin((wmin * (t_rec - tc) / B) * (math.exp(k) - 1)), wmin * math.exp(k)


@pytest.mark.parametrize(
    "settings",
    [(0.2617, 0.5, 40.0, 15.0, 70.0, 2.0), (0.3, 0.3, 12.0, 2.0, 20.0, 1.0), (0.05, 1.0, 25.0, 0.0, 9.0, 0.0)],
)
def test_chirp_bit_for_bit_against_the_formula(settings):
    c = chirp_mod.Chirp.ardupilot(*settings)
    assert c.problem() == ""
    ts = np.concatenate([np.arange(-0.01, settings[4] + 0.5, 1 / 400.0), [c.dwell_s, settings[3], settings[4]]])
    for t in ts:
        got = chirp_mod.sample(float(t), c)
        want = _reference(float(t), *settings)
        assert got == want, (t, got, want)  # exact: same operations in double precision


def test_chirp_shape():
    c = chirp_mod.Chirp.ardupilot(1.0, 0.5, 20.0, 3.0, 30.0, 2.0)
    assert c.dwell_s == 4.0  # two periods at 0.5 Hz
    t = np.arange(0, 31, 1 / 400.0)
    out = np.array([chirp_mod.sample(x, c)[0] for x in t])
    w = np.array([chirp_mod.sample(x, c)[1] for x in t])
    assert np.max(np.abs(out)) <= 1.0 + 1e-12
    assert w[np.searchsorted(t, 2.0)] == pytest.approx(2 * math.pi * 0.5)
    assert w[np.searchsorted(t, 29.999)] == pytest.approx(2 * math.pi * 20.0, rel=1e-3)
    assert np.all(np.diff(w[(t > 4) & (t < 30)]) > 0)  # exponential sweep: strictly rising
    assert abs(out[np.searchsorted(t, 30.5)]) == 0.0


@pytest.mark.parametrize(
    ("settings", "msg"),
    [
        ((1, 0.5, 40, 1, 3.9, 1), "exceed the start dwell"),
        ((1, 0.5, 40, 1, 0, 1), "record time"),
        ((1, 0, 4, 1, 9, 1), ""),
    ],
)
def test_chirp_refuses_what_ardupilot_refuses(settings, msg):
    if settings[1] == 0:
        c = chirp_mod.Chirp(*settings, dwell_s=0.0)
        assert "frequency" in c.problem()
    else:
        assert msg in chirp_mod.Chirp.ardupilot(*settings).problem()


def _params(**kw):
    t = ParamTable(sysid_specs())
    for k, v in kw.items():
        t.set(k, v)
    return t


def test_sid_parameters_have_ardupilots_ranges():
    t = ParamTable(sysid_specs())
    assert t.get("SID_MAGNITUDE") == 15 and t.get("SID_F_START_HZ") == 0.5 and t.get("SID_F_STOP_HZ") == 40
    assert (t.get("SID_T_FADE_IN"), t.get("SID_T_REC"), t.get("SID_T_FADE_OUT")) == (15, 70, 2)
    for name, lo, hi in [
        ("SID_F_START_HZ", 0.01, 100),
        ("SID_F_STOP_HZ", 0.01, 100),
        ("SID_T_FADE_IN", 0, 20),
        ("SID_T_REC", 0, 255),
        ("SID_T_FADE_OUT", 0, 5),
        ("SID_AXIS", 0, 13),
    ]:
        s = t.spec(name)
        assert (s.lo, s.hi) == (lo, hi), name


def test_mode_timing_refusals_and_aborts():
    m = SysIdMode()
    assert "SID_AXIS = 0" in m.start(_params().get, 0.0)
    assert "not supported" in m.start(_params(SID_AXIS=9).get, 0.0)
    assert "more than the actuator" in m.start(_params(SID_AXIS=11, SID_MAGNITUDE=2.0).get, 0.0)
    assert "parameter error" in m.start(_params(SID_AXIS=8, SID_T_REC=3.0).get, 0.0)
    p = _params(SID_AXIS=8, SID_MAGNITUDE=10.0, SID_F_START_HZ=1.0, SID_T_REC=10.0, SID_T_FADE_IN=1, SID_T_FADE_OUT=1)
    assert m.start(p.get, 5.0) == ""
    assert (m.index, m.injection) == (1, "rate")
    zero = (0.0, 0.0)
    c = m.chirp
    assert c is not None and c.magnitude == pytest.approx(math.radians(10.0))
    assert m.step(5.0 + START_DELAY_S - 0.01, zero, zero) == "" and m.output == 0.0 and m.freq_hz == 0.0
    t = 5.0 + START_DELAY_S + 1.3
    assert m.step(t, zero, zero) == ""
    assert m.output == chirp_mod.sample((t - 5.0) - START_DELAY_S, c)[0] and m.freq_hz == pytest.approx(1.0)
    assert m.step(5.0 + m.end_s + 0.01, zero, zero) == "finished" and not m.active
    assert m.start(p.get, 0.0) == ""
    assert "SID_ABORT_ATT" in m.step(2.0, (0.0, 0.8), zero) and not m.active
    assert m.start(p.get, 0.0) == ""
    assert "SID_ABORT_RATE" in m.step(2.0, zero, (11.0, 0.0)) and m.output == 0.0


def test_chain_injection_rate_and_actuator():
    doc = pi_doc(0.5, 0.0, axis="pitch", aw=False)
    ch = ControlChain({"pitch": AxisController(validate(doc, "pi")), "roll": None}, 1 / 400.0)
    u0 = ch.step(MODE_RATE, (0, 0), (0, 0), (0, 0), (0, 0)).copy()
    ch.inject_rate[1] = 0.2
    u1 = ch.step(MODE_RATE, (0, 0), (0, 0), (0, 0), (0, 0)).copy()
    assert ch.rate_cmd[1] == 0.2 and u1[1] == pytest.approx(u0[1] + 0.5 * 0.2)
    ch.inject_rate[1] = 0.0
    ch.inject_u[1] = 5.0  # clipped to the file's limit
    u2 = ch.step(MODE_RATE, (0, 0), (0, 0), (0, 0), (0, 0))
    assert u2[1] == 1.0 and ch.rate_cmd[1] == 0.0


# ------------------------------------------------------------------ the firmware as a process
def _pid(m):
    return m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_sweep_flown_by_the_firmware_is_logged_in_hil_actuator_controls(tmp_path):
    f = tmp_path / "p.json"
    f.write_text(json.dumps(pi_doc(0.5, 0.0, axis="pitch", aw=False)))
    log = tmp_path / "fw.log"
    binlog = tmp_path / "flight.bin"
    args = ["--coeffs", str(f), "--lockstep", "--mode", "rate", "--log", str(log), "--dataflash", str(binlog)]
    with FirmwareProcess(args) as fw:
        sim = Peer(fw.hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID)
        gcs = Peer(fw.gcs)
        gcs.send(gcs.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        for name, v in [("HIL_TIMEOUT_S", 10.0), ("SID_AXIS", 8), ("SID_MAGNITUDE", 10.0), ("SID_F_START_HZ", 2.0)]:
            kind = mavlink.MAV_PARAM_TYPE_INT32 if name == "SID_AXIS" else mavlink.MAV_PARAM_TYPE_REAL32
            gcs.send(gcs.mav.param_set_encode(1, 1, name.encode(), v, kind))
            assert gcs.recv("PARAM_VALUE", 5.0, where=lambda m, n=name: _pid(m) == n).param_value == v
        for name, v in [("SID_T_FADE_IN", 0.2), ("SID_T_REC", 1.5), ("SID_T_FADE_OUT", 0.2)]:
            gcs.send(gcs.mav.param_set_encode(1, 1, name.encode(), v, mavlink.MAV_PARAM_TYPE_REAL32))
            assert gcs.recv("PARAM_VALUE", 5.0, where=lambda m, n=name: _pid(m) == n) is not None

        def step(k):
            t = k * 2500
            sim.hil_sensor(t, 0.0, 0.0)
            sim.hil_state(t, 0.0, 0.0)
            return sim.recv("HIL_ACTUATOR_CONTROLS", 5.0, where=lambda m: m.time_usec == t)

        step(0)
        refused = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 25)  # not armed yet
        assert refused is not None and refused.result == mavlink.MAV_RESULT_DENIED
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        step(1)
        assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 25).result == mavlink.MAV_RESULT_ACCEPTED
        t_enter = 1 * 2500e-6
        rows = []
        for k in range(2, 2 + 400 * 4):
            m = step(k)
            assert m is not None
            rows.append((k * 2500e-6, m.controls[1], m.controls[8], m.controls[9], m.controls[10]))
        rows = np.array(rows)
        c = chirp_mod.Chirp.ardupilot(math.radians(10.0), 2.0, 40.0, 0.2, 1.5, 0.2)
        want = np.array([chirp_mod.sample(t - t_enter - START_DELAY_S, c)[0] for t in rows[:, 0]])
        on = rows[:, 4] == 8
        assert on.sum() > 400 and rows[~on, 4].max() == 0  # the axis channel marks the sweep
        np.testing.assert_allclose(rows[on, 2], want[on], atol=1e-7)  # float32 on the wire
        # the P controller (kp 0.5) turns the injected rate target into the command
        np.testing.assert_allclose(rows[on, 1], 0.5 * rows[on, 2], atol=1e-6)
        assert rows[on, 3].max() > 30.0  # the instantaneous frequency reached the sweep's end
        gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    text = log.read_text()
    assert "sysid_start axis=8" in text and "sysid_stop reason=finished" in text
    # the DataFlash log has ArduCopter's SIDS once and one SIDD per cycle of the sweep
    from pymavlink import DFReader

    df = DFReader.DFReader_binary(str(binlog))
    sids, sidd = [], []
    while (m := df.recv_match(type=["SIDS", "SIDD"])) is not None:
        (sids if m.get_type() == "SIDS" else sidd).append(m)
    assert len(sids) == 1 and (sids[0].Ax, sids[0].Mag, sids[0].FSt, sids[0].TR) == (8, 10.0, 2.0, 1.5)
    assert sids[0].TC == pytest.approx(1.0)
    assert len(sidd) == on.sum()
    targ = np.array([m.Targ for m in sidd])
    np.testing.assert_allclose(np.radians(targ), rows[on, 2], atol=1e-6)
