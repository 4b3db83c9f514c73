"""The proof that a batch flight is the same flight: the batch simulator's trajectory equals real
two-process ``fcsitl sitl`` flights (firmware and plant processes, MAVLink over UDP, tlog) of the
same parameters and seed, to <= 1e-9 rad/s on the body rates and <= 1e-9 on the actuator
commands (issue 10), for the default scenario and 5 random flights (perturbed plant, servo
bandwidth, transport delay, gyro noise and bias). Every process is started and stopped by the
SITL runner (run_sitl's finally), checked here by the orphan check."""

from __future__ import annotations

import numpy as np
import pytest
from sitl_helpers import assert_batch_flights_equal_sitl

from fcsitl.airframe import load_airframe
from fcsitl.campaign.flights import FlightBuilder
from fcsitl.campaign.params import parse_parameters
from fcsitl.campaign.sim import fly
from fcsitl.design.cache import default_coefficient_files
from fcsitl.scenario import load_scenario
from firmware_model import coeffs as schema

RATE = 400.0
TOL = 1e-9  # rad/s on the rates, normalized on the commands (issue 10)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def hinf(tmp_path_factory):
    return default_coefficient_files(tmp_path_factory.mktemp("coeffs"), method="hinf")


def test_batch_equals_sitl_default_and_five_random_flights(tmp_path, hinf):
    af = load_airframe()
    scn = load_scenario("default")
    params = parse_parameters(
        {
            "delta": {"scale": 1.0},
            "servo_bandwidth_rad_s": [40.0, 80.0],
            "delay_s": [0.0, 0.005],
            "gyro_noise_rad_s": [0.0, 0.003],
            "gyro_bias_rad_s": [-0.01, 0.01],
        },
        af,
    )
    fb = FlightBuilder(af, scn, params, RATE)
    rng = np.random.default_rng(2026)
    X = rng.uniform(size=(6, len(params)))
    V = np.array([[p.value(x) for p, x in zip(params, row, strict=True)] for row in X])
    nominal = {p.name: 0.0 for p in params} | {"servo_bandwidth_rad_s": af.axis("pitch").servo_bandwidth}
    V[0] = [nominal[p.name] for p in params]  # the default scenario as shipped: nominal plant, no noise
    seeds = rng.integers(0, 2**31, 6)
    seeds[0] = 0
    ctrl = {a: schema.load(f) for a, f in hinf.items()}
    res = fly(ctrl, fb.batch(V, seeds), RATE, record=range(6))
    worst = {"rate_rad_s": 0.0, "command": 0.0}
    for dev, cols, data in assert_batch_flights_equal_sitl(fb, V, seeds, hinf, res.records, tmp_path, TOL):
        for k in worst:
            worst[k] = max(worst[k], dev[k])
        assert np.max(np.abs(data[:, cols.index("u_pitch")])) > 0.05  # a real flight, not a hold
    print(f"largest batch-vs-SITL deviation over 6 flights: {worst}")
