"""A batch flight (fcsitl/campaign/sim.py) equals the same flight through the scalar code: the
SITL plant's FlightCore and the firmware's own Firmware class fed its datagrams in one process
(fcsitl/campaign/scalar.py), to <= 1e-9 rad/s on the rates and <= 1e-9 on the commands (the
criterion of issue 10) and on every other recorded column.

The plant is bit for bit equal (tests/test_batch_plant.py); the controller adds with BLAS matrix
products where the firmware adds with dot products (last-bit differences), so a command near a
float32 rounding boundary may round the other way on the wire: one float32 ulp of the command
(6e-8 |u|), at a rate of about 1e-17 / ulp per cycle."""

from __future__ import annotations

import numpy as np
import pytest

from fcsitl.airframe import load_airframe
from fcsitl.campaign.flights import FlightBuilder, check_scenario
from fcsitl.campaign.params import parse_parameters
from fcsitl.campaign.scalar import fly_scalar
from fcsitl.campaign.sim import fly
from fcsitl.design.cache import default_coefficient_files
from fcsitl.plant.core import COLUMNS
from fcsitl.scenario import load_scenario
from firmware_model import coeffs as schema

RATE = 400.0
#: the columns a flight's outcome depends on (k, time, setpoints, rates, gyro, attitude, commands,
#: deflections, disturbances)
COMPARED = [c for c in COLUMNS if c not in ("answered", "armed")]


@pytest.fixture(scope="module")
def af():
    return load_airframe()


@pytest.fixture(scope="module")
def coeff_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("coeffs")
    return {m: default_coefficient_files(d, method=m) for m in ("hinf", "di")}


PARAMS = {
    "delta": {"scale": 1.3},
    "servo_bandwidth_rad_s": [30.0, 90.0],
    "delay_s": [0.0, 0.006],
    "gyro_noise_rad_s": [0.0, 0.004],
    "gyro_bias_rad_s": {"pitch": [-0.01, 0.01], "roll": [-0.01, 0.01]},
}


@pytest.mark.parametrize(
    "scenario,method,extra",
    [
        pytest.param("default", "hinf", {}, marks=pytest.mark.slow),
        # turbulence and a 1-cosine gust, scaled
        pytest.param("gusts", "hinf", {"gust_scale": [0.5, 3.0]}, marks=pytest.mark.slow),
        pytest.param(
            "attitude",
            "hinf",
            {"airframe": {"axes.roll.natural_frequency_rad_s": [12.0, 18.0]}},
            marks=pytest.mark.slow,
        ),
        # attitude inputs: the firmware's attitude from the float32 quaternion
        pytest.param("default", "di", {}, marks=pytest.mark.slow),
    ],
)
def test_batch_flight_equals_scalar_flight(af, coeff_dir, scenario, method, extra):
    scn = load_scenario(scenario)
    params = parse_parameters({**PARAMS, **extra}, af)
    fb = FlightBuilder(af, scn, params, RATE)
    rng = np.random.default_rng(len(scenario) + len(method))
    N = 4
    X = rng.uniform(size=(N, len(params)))
    V = np.array([[p.value(x) for p, x in zip(params, row, strict=True)] for row in X])
    seeds = rng.integers(0, 2**31, N)
    files = coeff_dir[method]
    ctrl = {a: schema.load(f) for a, f in files.items()}
    res = fly(ctrl, fb.batch(V, seeds), RATE, record=range(N))
    cols = [COLUMNS.index(c) for c in COMPARED]
    for i in range(N):
        v = fb.values(V[i])
        s = fb.scenario(v)
        assert check_scenario(s) == s  # what a replay writes is what the batch flew
        ref = fly_scalar(files, fb.airframe(v), s, RATE, int(seeds[i]))
        got = res.records[i]
        assert got.shape == ref.shape
        np.testing.assert_allclose(got[:, cols], ref[:, cols], rtol=0, atol=1e-9)
        assert np.max(np.abs(ref[:, COLUMNS.index("u_pitch")])) > 0.01  # the controller really flies


def test_airframe_keys_parsed_per_flight_equal_the_array_path(af):
    """An airframe key the parser does not map one-to-one onto a field is applied by parsing each
    flight's airframe (no code per key); that path gives the same plant as the array path."""
    params = parse_parameters(
        {
            "delta": {"scale": 1.0},
            "airframe": {
                "axes.pitch.natural_frequency_rad_s": [9.0, 13.0],
                "axes.roll.damping": [0.2, 0.4],
                "axes.pitch.actuator.rate_limit_per_s": [10.0, 30.0],
            },
        },
        af,
    )
    scn = load_scenario("default")
    fast = FlightBuilder(af, scn, params, RATE)
    slow = FlightBuilder(af, scn, params, RATE)
    assert not fast._slow
    slow._slow = True  # what a key the probe cannot map takes
    rng = np.random.default_rng(5)
    V = np.array([[p.value(x) for p, x in zip(params, row, strict=True)] for row in rng.uniform(size=(3, len(params)))])
    a, b = fast.batch(V, [1, 2, 3]).plant, slow.batch(V, [1, 2, 3]).plant
    for f in a.__dataclass_fields__:
        va, vb = getattr(a, f), getattr(b, f)
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb, err_msg=f)
    assert len(a.blocks) == len(b.blocks)
    for ba, bb in zip(a.blocks, b.blocks, strict=True):
        assert ba.axes == bb.axes
        for m in ("A", "B", "C"):
            np.testing.assert_array_equal(getattr(ba, m), getattr(bb, m), err_msg=m)
    assert np.ptp(V[:, -3]) > 0  # the flights really differ in the key
