"""The PX4 and ArduPilot heli rate laws (firmware_model/control/pid.py), step for step against an
independent reference written from the autopilots' sources (tests/pid_reference.py): <= 1e-9 in
double precision (they agree to the last bit here), saturated, limited and leaking; the batch
law equals the scalar one; the linearization stored in ``discrete`` equals the law in small
signal; the file's ``law`` section is validated like every other key."""

from __future__ import annotations

import numpy as np
import pytest
from pid_reference import ardupilot_flight, px4_flight

from firmware_model import coeffs as schema
from firmware_model.control.batch import BatchAxisController, BatchControlChain
from firmware_model.control.chain import MODE_ATTITUDE, MODE_RATE, AxisController, ControlChain
from firmware_model.control.pid import ArduHeliRateLaw, Px4RateLaw, linearization, rate_law
from firmware_model.control.pid_batch import batch_rate_law
from firmware_model.control.statespace import StateSpaceController
from firmware_model.lawspec import ARDUPILOT, DEFAULTS, PX4, law_section, parse_law
from firmware_model.testing import law_doc

RATE = 400.0
#: the tuned-like gains beside the defaults: PX4 with FF, a K != 1 and a tight integrator limit;
#: ArduPilot with all three filters on, a derivative filter and IMAX above ILMI
CASES = {
    "px4-default": (PX4, {}),
    "px4-tuned": (PX4, {"P": 0.4, "I": 3.0, "D": 0.004, "FF": 0.3, "K": 1.3, "INT_LIM": 0.05, "DGYRO_CUTOFF": 30.0}),
    "px4-nofilter": (PX4, {"P": 0.3, "I": 1.0, "D": 0.002, "DGYRO_CUTOFF": 0.0}),
    "ardu-default": (ARDUPILOT, {}),
    "ardu-tuned": (ARDUPILOT, {"P": 0.1, "I": 2.0, "D": 0.003, "FF": 0.5, "IMAX": 0.3, "ILMI": 0.05, "FLTD": 40.0}),
    "ardu-noleak": (ARDUPILOT, {"P": 0.1, "I": 2.0, "FF": 0.6, "IMAX": 0.2, "H_OPTIONS": 0.0, "FLTT": 0.0}),
}
REFERENCE = {PX4: px4_flight, ARDUPILOT: ardupilot_flight}


def _signals(n=4000, seed=0, scale=1.0):
    """Setpoint steps and a noisy measured rate that saturates the actuator for stretches."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    r = scale * (0.8 * np.sign(np.sin(2 * np.pi * 0.7 * t)) + 0.3 * np.sin(2 * np.pi * 3.1 * t))
    y = scale * (0.6 * np.sin(2 * np.pi * 0.5 * t + 0.3) + 0.05 * rng.normal(size=n))
    r[:5] = 0.0
    y[:5] = 0.0
    return r, y


def _params(kind, gains):
    return {**DEFAULTS[kind], **gains}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("u_lim", [1.0, 0.12])
def test_law_equals_the_reference_step_for_step(case, u_lim):
    kind, gains = CASES[case]
    spec = parse_law(law_section(kind, "pitch", gains), "pitch")
    law = rate_law(spec, 1 / RATE, -u_lim, u_lim)
    r, y = _signals(seed=len(case))
    v_ref, u_ref = REFERENCE[kind](_params(kind, gains), RATE, r.tolist(), y.tolist(), -u_lim, u_lim)
    v = np.empty(len(r))
    u = np.empty(len(r))
    for k in range(len(r)):
        e = np.array([r[k], y[k]])
        v[k] = law.output(e)
        u[k] = law.step(e)
    np.testing.assert_allclose(v, v_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-9)
    saturated = int(np.sum(np.abs(np.asarray(v_ref)) > u_lim))
    if u_lim < 1.0:
        assert saturated > len(r) // 20  # the saturation-aware integration and limit flag were exercised
    law.reset()
    u2 = [law.step(np.array([r[k], y[k]])) for k in range(200)]
    np.testing.assert_array_equal(u2, u[:200])  # reset restores the initial behaviour


@pytest.mark.parametrize("kind", [PX4, ARDUPILOT])
def test_law_feeds_back_what_was_applied(kind):
    """output / update with a value other than the saturated one (a slew limiter after the law)."""
    gains = CASES["px4-tuned" if kind == PX4 else "ardu-tuned"][1]
    spec = parse_law(law_section(kind, "roll", gains), "roll")
    law = rate_law(spec, 1 / RATE, -1.0, 1.0)
    r, y = _signals(seed=7)
    applied = np.empty(len(r))
    last = 0.0
    for k in range(len(r)):
        e = np.array([r[k], y[k]])
        v = law.output(e)
        a = min(max(v, last - 0.02), last + 0.02)  # 8 /s slew at 400 Hz
        law.update(e, v, a)
        applied[k] = last = a
    v_ref, _ = REFERENCE[kind](_params(kind, gains), RATE, r.tolist(), y.tolist(), -1.0, 1.0, applied=applied.tolist())
    law.reset()
    v2 = []
    for k in range(len(r)):
        e = np.array([r[k], y[k]])
        v2.append(law.output(e))
        law.update(e, v2[-1], applied[k])
    np.testing.assert_allclose(v2, v_ref, rtol=0, atol=1e-9)


def test_the_leak_and_the_integrator_limits_act():
    """Not vacuous: ILMI leak, IMAX and PX4's INT_LIM and i_factor change the output."""
    r, y = np.full(2000, 0.5), np.zeros(2000)
    # leak equilibrium: (I - ILMI) 0.02 = I_gain e dt -> I = 0.1 + 1.0 * 0.5 * 0.0025 / 0.02 = 0.1625
    a = ArduHeliRateLaw(parse_law(law_section(ARDUPILOT, "pitch", {"I": 1.0, "IMAX": 0.3}), "pitch"), 1 / RATE)
    b = ArduHeliRateLaw(
        parse_law(law_section(ARDUPILOT, "pitch", {"I": 5.0, "IMAX": 0.3, "H_OPTIONS": 0}), "pitch"), 1 / RATE
    )
    for k in range(2000):
        a.step(np.array([r[k], y[k]]))
        b.step(np.array([r[k], y[k]]))
    assert b.integ == pytest.approx(0.3)  # clamped at IMAX
    assert a.integ == pytest.approx(0.1625, rel=1e-3)  # the leak toward ILMI holds it below IMAX
    p = Px4RateLaw(parse_law(law_section(PX4, "pitch", {"I": 5.0, "INT_LIM": 0.2}), "pitch"), 1 / RATE)
    for _ in range(2000):
        p.step(np.array([0.5, 0.0]))
    assert p.integ == pytest.approx(0.2)
    q = Px4RateLaw(parse_law(law_section(PX4, "pitch", {"I": 1.0, "INT_LIM": 9.0}), "pitch"), 1 / RATE)
    q.step(np.array([0.0, 0.0]))  # first cycle: no derivative history
    q.step(np.array([7.0, 0.0]))  # 7 rad/s > 400 deg/s: i_factor 0, the integrator does not move
    assert q.integ == 0.0


@pytest.mark.parametrize("case", ["px4-tuned", "ardu-tuned", "ardu-default"])
def test_batch_law_equals_the_scalar_law(case):
    kind, gains = CASES[case]
    spec = parse_law(law_section(kind, "pitch", gains), "pitch")
    N = 4
    rng = np.random.default_rng(11)
    sig = [_signals(n=1500, seed=i) for i in range(N)]
    R = np.array([s[0] for s in sig])
    Y = np.array([s[1] for s in sig])
    valid = rng.uniform(size=R.shape) > 0.1  # some flights hold their state some cycles
    batch = batch_rate_law(spec, 1 / RATE, -0.2, 0.2, N)
    scalars = [rate_law(spec, 1 / RATE, -0.2, 0.2) for _ in range(N)]
    for k in range(R.shape[1]):
        e = np.stack([R[:, k], Y[:, k]])
        v = batch.output(e)
        u = batch.saturate(v)
        batch.update(e, v, u, valid[:, k])
        for i, s in enumerate(scalars):
            if valid[i, k]:
                vi = s.output(e[:, i])
                assert vi == v[i]
                s.update(e[:, i], vi, u[i])
    batch.reset_flights(np.array([True, False, False, True]))
    assert batch.integ[0] == 0.0 and batch.integ[1] == scalars[1].integ


@pytest.mark.parametrize("case", ["px4-tuned", "px4-default", "ardu-tuned", "ardu-default"])
def test_linearization_is_the_law_in_small_signal(case):
    kind, gains = CASES[case]
    spec = parse_law(law_section(kind, "pitch", gains), "pitch")
    A, B, C, D = linearization(spec, 1 / RATE)
    lin = StateSpaceController(A, B, C, D)
    law = rate_law(spec, 1 / RATE)
    r, y = _signals(n=3000, seed=3, scale=1e-4)  # small: i_factor 1 - 2e-10, no limit reached
    for k in range(len(r)):
        e = np.array([r[k], y[k]])
        assert law.step(e) == pytest.approx(lin.step(e), rel=1e-7, abs=1e-13)


def _chain(doc, mode):
    c = schema.validate(doc, "pid.json")
    ch = ControlChain({"pitch": AxisController(c), "roll": AxisController(c)}, 1 / RATE)
    ch.gain[:] = 4.0
    ch.rate_limit[:] = 1.0
    return ch


@pytest.mark.parametrize("kind", [PX4, ARDUPILOT])
@pytest.mark.parametrize("mode", [MODE_RATE, MODE_ATTITUDE])
def test_firmware_chain_and_batch_chain_fly_the_law(kind, mode):
    gains = CASES["px4-tuned" if kind == PX4 else "ardu-tuned"][1]
    doc = law_doc(kind, gains, u_min=-0.25, u_max=0.25)
    c = schema.validate(doc, "pid.json")
    assert c.law is not None and c.law.type == kind and c.form == "two_dof"
    ch = _chain(doc, mode)
    N = 2
    bc = BatchControlChain({"pitch": BatchAxisController(c, N), "roll": BatchAxisController(c, N)}, 1 / RATE, N)
    bc.gain[:] = 4.0
    bc.rate_limit[:] = 1.0
    r, y = _signals(n=800, seed=5)
    att = np.cumsum(y) / RATE
    ref_r = []
    us = []
    for k in range(len(r)):
        sp = np.array([r[k], 0.5 * r[k]])
        u = ch.step(mode, sp, sp, [y[k], -y[k]], [att[k], -att[k]]).copy()
        ub = bc.step(mode, np.tile(sp[:, None], (1, N)), np.tile(sp[:, None], (1, N)),
                     np.tile(np.array([y[k], -y[k]])[:, None], (1, N)),
                     np.tile(np.array([att[k], -att[k]])[:, None], (1, N)))  # fmt: skip
        np.testing.assert_allclose(ub, np.tile(u[:, None], (1, N)), rtol=0, atol=1e-12)
        ref_r.append(ch.rate_cmd[1])
        us.append(u[1])
    # the pitch axis flew the reference law on the chain's rate command
    v_ref, u_ref = REFERENCE[kind](_params(kind, gains), RATE, ref_r, (-y).tolist(), -0.25, 0.25)
    np.testing.assert_allclose(us, u_ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda d: d["law"].update(type="pid-betaflight"), "'law.type'"),
        (lambda d: d["law"]["parameters"].update(MC_PITCHRATE_X=1.0), "'law.parameters.MC_PITCHRATE_X'"),
        (lambda d: d["law"]["parameters"].pop("MC_PR_INT_LIM"), "missing 'law.parameters.MC_PR_INT_LIM'"),
        (lambda d: d["law"]["parameters"].update(MC_PITCHRATE_P="0.1"), "'law.parameters.MC_PITCHRATE_P'"),
        (lambda d: d["law"]["parameters"].update(MC_PITCHRATE_K=0.0), "'law.parameters.MC_PITCHRATE_K'"),
        (
            lambda d: (
                d.update(inputs=[{"name": "rate_error", "unit": "rad/s"}])
                or d["discrete"].update(B=[[0.0]] * 3, D=[[0.0]])
            ),
            "'law' needs the two_dof inputs",
        ),  # fmt: skip
        (lambda d: d.update(anti_windup={"L": [[0.0]] * 3}), "'anti_windup' with a 'law'"),
    ],
)
def test_bad_law_sections_are_refused_naming_the_key(edit, needle):
    doc = {k: v for k, v in law_doc(PX4).items() if k != "sha256"}
    edit(doc)
    doc = schema.finalize(doc)
    with pytest.raises(schema.CoefficientFileError) as e:
        schema.validate(doc, "pid.json")
    assert needle in str(e.value) and "\n" not in str(e.value) and str(e.value).startswith("pid.json: ")


def test_ardupilot_features_not_modelled_are_refused():
    doc = {k: v for k, v in law_doc(ARDUPILOT, axis="roll").items() if k != "sha256"}
    doc["law"]["parameters"]["ATC_RAT_RLL_SMAX"] = 25.0
    with pytest.raises(schema.CoefficientFileError, match="'law.parameters.ATC_RAT_RLL_SMAX' is 25"):
        schema.validate(schema.finalize(doc), "pid.json")


def test_the_file_records_the_autopilot_names_and_defaults():
    sec = law_doc(PX4, {"P": 0.3})["law"]
    assert sec["parameters"]["MC_PITCHRATE_P"] == 0.3 and sec["defaults"]["MC_PITCHRATE_P"] == 0.15
    assert sec["defaults"]["MC_PR_INT_LIM"] == 0.3 and sec["defaults"]["MC_PITCHRATE_K"] == 1.0
    assert "rate_control.cpp" in sec["source"]
    sec = law_doc(ARDUPILOT, axis="roll")["law"]
    assert sec["defaults"]["ATC_RAT_RLL_FF"] == 0.15 and sec["defaults"]["ATC_RAT_RLL_ILMI"] == 0.1
    assert "AC_HELI_PID.cpp" in sec["source"]


@pytest.mark.slow
@pytest.mark.parametrize("kind", [PX4, ARDUPILOT])
def test_campaign_batch_flight_of_a_law_equals_the_firmware_flight(kind, tmp_path):
    """The campaign's batch law flies a PID pair as the firmware's own code does (fcsitl/campaign/scalar.py:
    the plant's FlightCore and firmware_model.runtime.Firmware in one process), to 1e-9."""
    from fcsitl.airframe import load_airframe
    from fcsitl.campaign.flights import FlightBuilder
    from fcsitl.campaign.params import parse_parameters
    from fcsitl.campaign.scalar import fly_scalar
    from fcsitl.campaign.sim import fly
    from fcsitl.plant.core import COLUMNS
    from fcsitl.scenario import load_scenario

    af = load_airframe()
    gains = {PX4: {"K": 4.0}, ARDUPILOT: {"FF": 1.0, "P": 1.5, "I": 1.0, "D": 0.15}}[kind]
    files = {a: schema.dump(law_doc(kind, gains, axis=a), tmp_path / f"{a}.json") for a in ("pitch", "roll")}
    params = parse_parameters({"delta": {"scale": 1.3}, "gyro_noise_rad_s": [0.0, 0.004]}, af)
    scn = load_scenario("default")
    fb = FlightBuilder(af, scn, params, RATE)
    V = np.array([[p.value(x) for p, x in zip(params, row, strict=True)] for row in [[0.3] * len(params)]])
    res = fly({a: schema.load(f) for a, f in files.items()}, fb.batch(V, [4]), RATE, record=[0])
    v = fb.values(V[0])
    ref = fly_scalar(files, fb.airframe(v), fb.scenario(v), RATE, 4)
    cols = [COLUMNS.index(c) for c in COLUMNS if c not in ("answered", "armed")]
    np.testing.assert_allclose(res.records[0][:, cols], ref[:, cols], rtol=0, atol=1e-9)
    assert np.max(np.abs(ref[:, COLUMNS.index("u_pitch")])) > 0.01


@pytest.mark.slow
@pytest.mark.parametrize("kind", [PX4, ARDUPILOT])
def test_batch_law_equals_a_two_process_sitl_flight(kind, tmp_path):
    """One real ``fcsitl sitl`` flight (firmware and plant processes, MAVLink over UDP) of a PID pair
    equals the batch flight of the same parameters and seed, to 1e-9 (issue 10's criterion)."""
    from sitl_helpers import assert_batch_flights_equal_sitl

    from fcsitl.airframe import load_airframe
    from fcsitl.campaign.flights import FlightBuilder
    from fcsitl.campaign.params import parse_parameters
    from fcsitl.campaign.sim import fly
    from fcsitl.scenario import load_scenario

    af = load_airframe()
    gains = {PX4: {"K": 4.0}, ARDUPILOT: {"FF": 1.0, "P": 1.5, "I": 1.0, "D": 0.15}}[kind]
    files = {a: schema.dump(law_doc(kind, gains, axis=a), tmp_path / f"{a}.json") for a in ("pitch", "roll")}
    params = parse_parameters({"delta": {"scale": 1.0}, "delay_s": [0.0, 0.005], "gyro_noise_rad_s": [0.0, 0.003]}, af)
    fb = FlightBuilder(af, load_scenario("default"), params, RATE)
    V = np.array([[p.value(x) for p, x in zip(params, row, strict=True)] for row in [[0.7] * len(params)]])
    seeds = np.array([11])
    res = fly({a: schema.load(f) for a, f in files.items()}, fb.batch(V, seeds), RATE, record=[0])
    for _dev, cols, data in assert_batch_flights_equal_sitl(fb, V, seeds, files, res.records, tmp_path, 1e-9):
        assert np.max(np.abs(data[:, cols.index("u_pitch")])) > 0.01
