"""Cheap unit tests of the campaign's flight, replay, cross-check and figure modules.

The campaign tests proper (tests/test_campaign*.py, tests/test_batch*.py) fly whole campaigns and
real SITL replays; these call the same functions directly on small inputs (a one-second flight
of two hand-made PI controllers, a hand-made result table) so that the quick subset
(``pytest -m "not slow"``) exercises every module in a few tenths of a second.
"""

from __future__ import annotations

import dataclasses
import json
from types import SimpleNamespace

import numpy as np
import pytest

from fcsitl.airframe import load_airframe
from fcsitl.campaign import figures
from fcsitl.campaign.crosscheck import DOUBLET_RAD_S, DURATION_S, bisection_scenario
from fcsitl.campaign.flights import FlightBuilder, check_scenario
from fcsitl.campaign.params import parse_parameters
from fcsitl.campaign.replay import COMMAND_COLUMNS, RATE_COLUMNS, deviation, write_flight
from fcsitl.campaign.scalar import fly_scalar
from fcsitl.campaign.sim import fly
from fcsitl.plant.core import COLUMNS
from fcsitl.requirements import parse_requirements, scenario_windows
from fcsitl.scenario import load_scenario, loads_scenario
from firmware_model import coeffs as schema
from firmware_model.testing import pi_doc

RATE = 400.0

#: one second: a rate step on both axes, a disturbance step on pitch (first-order servo: the
#: airframe's lag and slew limit act)
SHORT = """
[scenario]
name = "quick"
duration_s = 1.0
mode = "rate"
[plant]
servo = "first_order"
[[events]]
time_s = 0.1
axis = "both"
kind = "step"
amplitude = 0.3
[[events]]
time_s = 0.6
axis = "pitch"
kind = "disturbance_step"
amplitude = 0.1
"""


@pytest.fixture(scope="module")
def pi_files(tmp_path_factory):
    """Hand-made PI rate controllers of both axes (no design), as coefficient files."""
    d = tmp_path_factory.mktemp("pi")
    files = {}
    for axis, (kp, ki) in {"pitch": (0.5, 2.0), "roll": (0.3, 1.5)}.items():
        files[axis] = d / f"pi_{axis}.json"
        files[axis].write_text(json.dumps(pi_doc(kp, ki, axis=axis)))
    return files


@pytest.fixture(scope="module")
def builder():
    af = load_airframe()
    params = parse_parameters(
        {
            "delay_s": [0.0, 0.006],
            "gyro_noise_rad_s": [0.0, 0.004],
            "airframe": {"axes.pitch.natural_frequency_rad_s": [9.0, 13.0]},
        },
        af,
    )
    return FlightBuilder(af, loads_scenario(SHORT), params, RATE)


def _flights(fb, n=2, seed=7):
    rng = np.random.default_rng(seed)
    V = np.array([[p.value(x) for p, x in zip(fb.params, row, strict=True)] for row in rng.uniform(size=(n, 3))])
    return V, rng.integers(0, 2**31, n)


def test_short_batch_flights_equal_the_scalar_flights(builder, pi_files):
    """The batch simulator (campaign/sim.py) and the scalar code (the SITL's FlightCore and the
    firmware's Firmware class, campaign/scalar.py) fly the same perturbed, delayed, noisy flights
    to <= 1e-9 on every recorded column but the status flags (issue 10's criterion, as
    tests/test_batch_flight.py on full scenarios)."""
    V, seeds = _flights(builder)
    ctrl = {a: schema.load(f) for a, f in pi_files.items()}
    res = fly(ctrl, builder.batch(V, seeds), RATE, record=range(len(V)))
    cols = [i for i, c in enumerate(COLUMNS) if c not in ("answered", "armed")]
    for i in range(len(V)):
        v = builder.values(V[i])
        s = builder.scenario(v)
        assert check_scenario(s) == s
        ref = fly_scalar(pi_files, builder.airframe(v), s, RATE, int(seeds[i]))
        got = res.records[i]
        assert got.shape == ref.shape == (int(RATE * 1.0), len(COLUMNS))
        np.testing.assert_allclose(got[:, cols], ref[:, cols], rtol=0, atol=1e-9)
        assert np.max(np.abs(ref[:, COLUMNS.index("u_pitch")])) > 0.05  # the controllers really fly
    # one metric per axis and flight; the step of 0.3 rad/s overshoots by a finite, positive amount
    for axis in ("pitch", "roll"):
        ov = res.metrics[axis]["overshoot_pct"]
        assert ov.shape == (len(V),) and np.all(np.isfinite(ov)) and np.all(ov >= 0)


def test_a_written_flight_reads_back_as_the_flight_flown(builder, tmp_path):
    """replay.write_flight: the airframe and scenario files a SITL replay flies are the batch
    flight's own (floats round-trip exactly through TOML)."""
    V, _ = _flights(builder, n=1, seed=3)
    v = builder.values(V[0])
    af_path, scn_path = write_flight(builder, v, tmp_path / "flight")
    back_scn, flown = load_scenario(str(scn_path)), builder.scenario(v)
    assert back_scn.source == str(scn_path)
    assert dataclasses.replace(back_scn, source=flown.source) == flown
    back = load_airframe(str(af_path))
    wn = back.raw["axes"]["pitch"]["natural_frequency_rad_s"]
    assert wn == v["airframe.axes.pitch.natural_frequency_rad_s"] and 9.0 <= wn <= 13.0
    assert back.raw == builder.airframe_raw(v)


def test_deviation_is_the_largest_rate_and_command_difference():
    """replay.deviation between a batch record and a plant.csv with its columns in another order."""
    rng = np.random.default_rng(1)
    rows = rng.normal(size=(50, len(COLUMNS)))
    cols = list(reversed(COLUMNS))
    data = rows[:, ::-1].copy()
    assert deviation(rows, cols, data) == {"rate_rad_s": 0.0, "command": 0.0, "cycles": 50}
    data[10, cols.index(RATE_COLUMNS[1])] += 2.5e-3
    data[20, cols.index(COMMAND_COLUMNS[0])] -= 4e-6
    data[30, cols.index("t_s")] += 1.0  # not a compared column
    d = deviation(rows, cols, data)
    assert d["rate_rad_s"] == pytest.approx(2.5e-3, rel=1e-9) and d["command"] == pytest.approx(4e-6, rel=1e-6)
    short = deviation(rows, cols, data[:-1])
    assert short == {"rate_rad_s": float("inf"), "command": float("inf"), "cycles": 49}


def test_bisection_scenario_is_the_small_doublet_on_the_design_model():
    """crosscheck.bisection_scenario: rate mode, 20 s, one small doublet on the axis, ideal servo,
    no delay, no noise (the design model, sampled), and a step window the growth rate is read in."""
    for axis in ("pitch", "roll"):
        scn = bisection_scenario(axis)
        assert scn.mode == "rate" and scn.duration_s == DURATION_S == 20.0
        assert scn.servo == "ideal" and scn.delay_s == 0.0 and scn.gyro_std_rad_s == 0.0
        (ev,) = scn.events
        assert (ev.axis, ev.kind, ev.time_s, ev.amplitude) == (axis, "doublet", 0.5, DOUBLET_RAD_S)
        assert scenario_windows(scn)[axis].step is not None


def test_subset_keeps_every_failure_and_caps_the_passes():
    """figures.scatter_subset: few flights are all drawn; many are capped, failures first (up to half)."""
    rng = np.random.default_rng(0)
    ok = np.ones(100, bool)
    ok[[3, 50, 97]] = False
    assert np.array_equal(figures.scatter_subset(ok, rng, cap=200), np.arange(100))
    sel = figures.scatter_subset(ok, rng, cap=10)
    assert sel.size == 10 and {3, 50, 97} <= set(sel.tolist()) and np.all(np.diff(sel) > 0)
    many_fail = np.zeros(100, bool)
    assert figures.scatter_subset(many_fail, rng, cap=10).size == 5  # at most half are failures


def test_influence_ranks_the_driving_parameter_first():
    """figures.ranked_influence: |Spearman rho| of each parameter with a requirement's value, largest
    first: 1 for a parameter the value is monotone in, small for an unrelated one."""
    af = load_airframe()
    params = parse_parameters({"delay_s": [0.0, 0.006], "gyro_noise_rad_s": [0.0, 0.004]}, af)
    rng = np.random.default_rng(2)
    delay = rng.uniform(0.0, 0.006, 40)
    tab = {"delay_s": delay, "gyro_noise_rad_s": rng.uniform(0.0, 0.004, 40), "v": 10.0 + 2000.0 * delay**2}
    inf = figures.ranked_influence(tab, params, "v")
    assert inf[0] == (pytest.approx(1.0), "delay_s") and inf[1][1] == "gyro_noise_rad_s" and inf[1][0] < 0.5
    tab["v"] = np.full(40, 3.0)  # a constant value: no influence, no NaN
    assert [r for r, _ in figures.ranked_influence(tab, params, "v")] == [0.0, 0.0]


def test_campaign_histogram_from_a_hand_made_table(tmp_path):
    """figures.campaign_figures on a hand-made table of 40 flights (one requirement, no campaign
    parameter, no replay): the requirement's histogram, one PNG per requirement."""
    reqs = parse_requirements({"overshoot_pct": 20.0, "settling_time_s": 1.5}, defaults=False)
    rng = np.random.default_rng(2)
    tables, summary = {}, {"controllers": {}}
    for name in ("pi", "hinf"):
        hist, st = {}, {}
        for r in reqs:
            values = rng.uniform(0.5 * r.bound("pitch"), 1.2 * r.bound("pitch"), 40)
            edges = np.linspace(0.5, 1.2, 8) * r.bound("pitch")
            hist[r.name] = (edges, np.histogram(values, edges)[0], 0)
            st[r.name] = {"passed": int((values <= r.bound("pitch")).sum()), "flights": 40, "pass_ci95": [0.5, 0.9]}
        tables[name] = ({}, hist)
        summary["controllers"][name] = {"requirements": st}
    camp = SimpleNamespace(
        out=tmp_path,
        reqs=reqs,
        params=[],
        spec=SimpleNamespace(name="quick", seed=1),
        scn=SimpleNamespace(name="quick", mode="rate"),
        plan=SimpleNamespace(n=40),
    )
    paths = figures.campaign_figures(camp, tables, summary)
    assert [p.rsplit("/", 1)[-1] for p in paths] == ["hist_overshoot_pct.png", "hist_settling_time_s.png"]
    for p in paths:
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
