"""The campaign's batch simulator flies the rotor model from the same equations: its plant equals
the scalar coupled plant bit for bit, its flights equal real two-process SITL flights to 1e-9,
and the rotor's airframe keys are campaign parameters with no code."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from sitl_helpers import assert_batch_flights_equal_sitl

from fcsitl.airframe import load_airframe, parse_airframe
from fcsitl.campaign.flights import FlightBuilder
from fcsitl.campaign.params import parse_parameters
from fcsitl.plant.batch import BatchPlant, coupled_plant_params
from fcsitl.plant.model import build_plant, coupled_params
from fcsitl.scenario import loads_scenario

RATE = 400.0
TOL = 1e-9  # rad/s on the rates, normalized on the commands (issue 10)

SCN = """
[scenario]
name = "rotor_campaign"
duration_s = {dur}
mode = "rate"
[noise]
gyro_std_rad_s = 0.002
[plant]
model = "rotor"
servo = "{servo}"
delay_s = {delay}
[plant.pitch]
delta = [0.4, -0.5, 0.3]
[[events]]
time_s = 0.3
axis = "both"
kind = "step"
amplitude = 0.3
[[events]]
time_s = 1.5
axis = "pitch"
kind = "doublet"
amplitude = 0.9
width_s = 0.2
[[events]]
time_s = 2.5
axis = "both"
kind = "disturbance_step"
amplitude = 0.1
# no verdict: the sustained 0.3 rad/s step turns the airframe past the SITL's default divergence
# bound (0.8 rad of attitude) on purpose; this file compares the batch with the SITL bit for bit
[requirements]
defaults = false
"""


@pytest.fixture(scope="module")
def coupled_af():
    af = load_airframe()
    raw = copy.deepcopy(af.raw)
    raw["plant"]["rotor"]["coupling"].update(A_b=-1.3, B_a=1.2, M_b=4.0, L_a=-3.0)
    return parse_airframe(raw, "coupled")


def _with_servo_and_gyro_errors(af):
    """``af`` with PWM quantization and backlash on both servos, and a gyro with scale-factor
    errors and cross-axis sensitivity (values of the shipped file's comments' size)."""
    raw = copy.deepcopy(af.raw)
    raw["plant"]["servo"]["pitch"].update(dead_band=0.006, quantization_step=0.002)
    raw["plant"]["servo"]["roll"].update(dead_band=0.004, quantization_step=0.0)
    raw["plant"]["sensor"]["pitch"].update(scale_factor_error=0.03, cross_axis=-0.02)
    raw["plant"]["sensor"]["roll"].update(scale_factor_error=-0.015, cross_axis=0.01)
    return parse_airframe(raw, "coupled, servo and gyro errors")


@pytest.mark.parametrize("errors", [False, True], ids=["ideal_gyro", "servo_and_gyro_errors"])
@pytest.mark.parametrize("servo", [pytest.param("first_order", marks=pytest.mark.slow), "ideal"])
@pytest.mark.parametrize("delay", [0.0, 0.0037, 0.0051])
def test_batch_plant_is_the_scalar_coupled_plant(coupled_af, servo, delay, errors):
    """Three identical flights of the batch plant and the scalar coupled plant (rotor with every
    coupling term on, a perturbed pitch axis, transport delay, slew limit active; with and without
    PWM quantization, backlash, gyro scale-factor and cross-axis errors): rates, gyro readings,
    deflections and quaternion equal bit for bit."""
    af = _with_servo_and_gyro_errors(coupled_af) if errors else coupled_af
    scn = loads_scenario(SCN.format(dur=3.0, servo=servo, delay=delay))
    m = build_plant(af, scn, RATE)
    bp = BatchPlant(coupled_plant_params([coupled_params(af, scn, RATE)] * 3, delay), 1 / RATE, substeps=8)
    rng = np.random.default_rng(3)
    ones = np.ones((1, 3))
    for k in range(800):
        d = np.array([0.01 * np.sin(k / 30), -0.02 * np.cos(k / 45)])
        m.set_disturbance(*d)
        bp.set_disturbance(d[:, None] * ones)
        assert np.array_equal(bp.rates(), np.array(m.rates())[:, None] * ones)
        _, _, gp, gq = m.sense(k)
        assert np.array_equal(bp.gyro(bp.rates()), np.array([gp, gq])[:, None] * ones)
        if errors and k > 10:
            assert not np.array_equal(bp.gyro(bp.rates()), bp.rates())
        assert np.array_equal(bp.deflections(), np.array(m.deflections())[:, None] * ones)
        assert np.array_equal(bp.q, np.array(m.q)[:, None] * ones)
        u = rng.uniform(-0.9, 0.9, 2)
        m.step(*u)
        bp.step(u[:, None] * ones)
    if servo == "first_order":
        assert m.limited_segments > 0 and bp.limited_segments > 0


@pytest.mark.slow
def test_batch_rotor_flights_equal_sitl(tmp_path, coupled_af):
    """A campaign over the rotor's coupling keys, the gyro's scale factor and cross-axis
    sensitivity, the servo's backlash and PWM step (airframe parameters, no code), transport delay
    and gyro bias: three batch flights equal real two-process SITL replays of the same
    parameters and seeds to <= 1e-9 on the rates and the commands."""
    from fcsitl.campaign.sim import fly
    from fcsitl.design.cache import default_coefficient_files
    from firmware_model import coeffs as schema

    hinf = default_coefficient_files(tmp_path / "coeffs", method="hinf")
    scn = loads_scenario(SCN.format(dur=3.5, servo="first_order", delay=0.0))
    params = parse_parameters(
        {
            "airframe": {
                "plant.rotor.coupling.A_b": [-2.0, 0.0],
                "plant.rotor.coupling.B_a": [0.0, 2.0],
                "plant.sensor.pitch.scale_factor_error": [-0.05, 0.05],
                "plant.sensor.roll.cross_axis": [-0.03, 0.03],
                "plant.servo.pitch.dead_band": [0.0, 0.01],
                "plant.servo.roll.quantization_step": [0.001, 0.004],
            },
            "delay_s": [0.0, 0.006],
            "gyro_bias_rad_s": [-0.01, 0.01],
        },
        coupled_af,
    )
    fb = FlightBuilder(coupled_af, scn, params, RATE)
    rng = np.random.default_rng(11)
    V = np.array([[p.value(x) for p, x in zip(params, row, strict=True)] for row in rng.uniform(size=(3, len(params)))])
    seeds = rng.integers(0, 2**31, 3)
    ctrl = {a: schema.load(f) for a, f in hinf.items()}
    res = fly(ctrl, fb.batch(V, seeds), RATE, record=range(3))
    for _dev, cols, data in assert_batch_flights_equal_sitl(fb, V, seeds, hinf, res.records, tmp_path, TOL):
        assert np.max(np.abs(data[:, cols.index("u_pitch")])) > 0.05


@pytest.mark.slow
def test_scalar_flights_second_order_servo_and_gyro_path_equal_sitl(tmp_path, coupled_af):
    """What the vectorized batch plant does not fly (second-order servo, anti-alias filter, a
    fractional gyro latency) flies in a campaign flight by flight with the scalar coupled model:
    a campaign over the servo's natural frequency and damping and the filter's cut-off gives
    batch flights equal to their real two-process SITL replays to <= 1e-9."""
    from fcsitl.campaign.sim import fly
    from fcsitl.design.cache import default_coefficient_files
    from fcsitl.plant.batch import ScalarFlights, batch_plant
    from firmware_model import coeffs as schema

    raw = copy.deepcopy(coupled_af.raw)
    raw["plant"]["sensor"]["latency_samples"] = 3  # 1.5 ms at 2000 Hz: 0.6 loop periods
    af = parse_airframe(raw, "coupled, gyro latency")
    hinf = default_coefficient_files(tmp_path / "coeffs", method="hinf")
    scn = loads_scenario(SCN.format(dur=3.0, servo="second_order", delay=0.0021))
    params = parse_parameters(
        {
            "airframe": {
                "plant.servo.pitch.natural_frequency_rad_s": [30.0, 50.0],
                "plant.servo.roll.damping": [0.4, 0.8],
                "plant.sensor.antialias_cutoff_hz": [40.0, 120.0],
            },
            "gyro_bias_rad_s": [-0.01, 0.01],
        },
        af,
    )
    fb = FlightBuilder(af, scn, params, RATE)
    rng = np.random.default_rng(5)
    V = np.array([[p.value(x) for p, x in zip(params, row, strict=True)] for row in rng.uniform(size=(2, len(params)))])
    seeds = rng.integers(0, 2**31, 2)
    inputs = fb.batch(V, seeds)
    assert inputs.plant.scalar is not None and isinstance(batch_plant(inputs.plant, 1 / RATE), ScalarFlights)
    ctrl = {a: schema.load(f) for a, f in hinf.items()}
    res = fly(ctrl, inputs, RATE, record=range(2))
    for _dev, cols, data in assert_batch_flights_equal_sitl(fb, V, seeds, hinf, res.records, tmp_path, TOL):
        # the gyro path acts: the reading differs from the true rate by more than the bias
        gyro, rate = data[:, cols.index("gyro_pitch")], data[:, cols.index("rate_pitch")]
        assert np.max(np.abs(gyro - rate)) > 0.05
