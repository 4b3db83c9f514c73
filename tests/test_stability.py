"""Stability judged by the loop itself (issue 25): the linearized discrete closed loop's spectral
radius (fcsitl.stability) beside the flown growth, and the stability verdict's four reasons
(fcsitl.requirements.stability_check)."""

from __future__ import annotations

import dataclasses
from itertools import product
from pathlib import Path

import numpy as np
import pytest

from fcsitl.airframe import load_airframe, parse_airframe
from fcsitl.campaign.crosscheck import bisection_scenario, robstab_margin
from fcsitl.campaign.flights import FlightBuilder
from fcsitl.campaign.params import parse_parameters
from fcsitl.campaign.sim import fly
from fcsitl.design.cache import default_coefficient_files
from fcsitl.design.pipeline import discrete_loop_radius
from fcsitl.models.uncertain import nominal_plant
from fcsitl.requirements import (
    AxisWindows,
    evaluate,
    growth_resolution,
    parse_requirements,
    scenario_windows,
    stability_check,
)
from fcsitl.scenario import load_scenario
from fcsitl.stability import LoopSpec, axis_radii, linear_growth_rate
from firmware_model import coeffs as schema

RATE = 400.0
DATA = Path(__file__).resolve().parents[1] / "fcsitl" / "data"
#: pitch uncertainty of joker3 times 1.342 / 0.72: the joker3 H-inf pitch controller's RS margin
#: (1.342 on joker3, docs/mu.md) becomes 0.72, as on the airframe issue 25 re-flew
FRAGILE_PITCH = {"pm": 0.559, "pc": 0.373, "pk": 0.1864}


@pytest.fixture(scope="module")
def hinf(tmp_path_factory):
    files = default_coefficient_files(tmp_path_factory.mktemp("coeffs"), method="hinf")
    return {a: schema.load(f) for a, f in files.items()}


def fragile_airframe():
    """joker3 with a wider pitch uncertainty and no [plant] section (the re-flown airframe's shape)."""
    import tomllib

    raw = tomllib.loads((DATA / "joker3.toml").read_text())
    raw.pop("plant", None)
    raw["airframe"]["name"] = "fragile"
    raw["axes"]["pitch"]["uncertainty"] = dict(FRAGILE_PITCH)
    return parse_airframe(raw, "fragile")


def _flights(af, scn, params_tbl, U, controllers):
    params = parse_parameters(params_tbl, af)
    lo, hi = np.array([p.lo for p in params]), np.array([p.hi for p in params])
    V = lo + (hi - lo) * U
    res = fly(controllers, FlightBuilder(af, scn, params, RATE).batch(V, np.arange(len(V))), RATE)
    return params, V, res


def test_spectral_radius_is_the_design_pipelines_on_the_nominal_sampled_loop(hinf):
    """Ideal servo, no delay, nominal plant: the loop the design pipeline checks with python-control
    (``discrete_loop_radius``: ZOH-sampled plant, feedback); the same number to 1e-9."""
    af = load_airframe()
    scn = bisection_scenario("pitch")
    inp = FlightBuilder(af, scn, [], RATE).batch(np.zeros((1, 0)), [0])
    rho = axis_radii(inp.plant, LoopSpec(hinf), 1 / RATE)
    for i, a in enumerate(("roll", "pitch")):
        ref = discrete_loop_radius(nominal_plant(af.axis(a)), _discrete(hinf[a]))
        assert rho[i, 0] == pytest.approx(ref, abs=1e-9)
        assert rho[i, 0] < 1.0


def _discrete(c):
    import control as ct

    return ct.ss(c.A, c.B, c.C, c.D, c.dt)


@pytest.mark.slow
def test_linear_growth_is_the_flown_growth_of_small_signals(hinf):
    """Along robstab's destabilizing direction (1, -1, -1) of the H-inf pitch loop, with the
    first-order servo and a fractional delay (3.3 ms = 1.32 periods): the flown growth of a
    0.02 rad/s doublet over 20 s (noise off, nothing saturates) is the linear loop's to 10 %
    (measured: 1-6 %); a stable and an unstable loop."""
    af = load_airframe()
    scn = dataclasses.replace(bisection_scenario("pitch", servo="first_order"), delay_s=0.0033)
    tbl = {"delta": {"scale": 2.0, "axes": ["pitch"]}}
    S = np.array([0.5, 0.8, 0.95]) * 1.342
    U = (np.outer(S, [1.0, -1.0, -1.0]) + 2.0) / 4.0
    _, _, res = _flights(af, scn, tbl, U, {"pitch": hinf["pitch"]})
    m = res.metrics["pitch"]
    lin, flown = m["linear_growth_rate_1_s"], m["growth_rate_1_s"]
    assert lin[0] < -0.5 and lin[2] > 0.05, lin  # one clearly stable, one unstable
    np.testing.assert_allclose(flown, lin, rtol=0.10)
    assert np.all(m["peak_rate_rad_s"] < 0.2)  # small signals: the linearization holds


@pytest.mark.slow
def test_linear_loop_of_the_coupled_path_second_order_servo_filter_and_latency(hinf):
    """The scalar coupled plant's extras: second-order servo, anti-alias filter (60 Hz) and a
    fractional gyro latency (1 sample of 2000 Hz = 0.2 periods), with an integer delay: the flown
    growth along (1, -1, -1) at 0.9 and 1.0 of the joker3 robstab margin is the linear loop's to 10 %."""
    import tomllib

    raw = tomllib.loads((DATA / "joker3.toml").read_text())
    raw["plant"]["sensor"]["antialias_cutoff_hz"] = 60.0
    raw["plant"]["sensor"]["latency_samples"] = 1
    af = parse_airframe(raw, "coupled-extras")
    scn = dataclasses.replace(bisection_scenario("pitch", servo="second_order"), delay_s=0.0025, duration_s=12.0)
    tbl = {"delta": {"scale": 2.0, "axes": ["pitch"]}}
    S = np.array([0.6, 0.8]) * 1.342
    U = (np.outer(S, [1.0, -1.0, -1.0]) + 2.0) / 4.0
    _, _, res = _flights(af, scn, tbl, U, {"pitch": hinf["pitch"]})
    m = res.metrics["pitch"]
    assert np.all(m["peak_rate_rad_s"] < 0.2)
    np.testing.assert_allclose(m["growth_rate_1_s"], m["linear_growth_rate_1_s"], rtol=0.10)


@pytest.mark.slow
def test_campaign_over_a_partly_unstable_box_finds_every_unstable_flight(hinf):
    """The re-flown case of issue 25 on our own airframe (RS margin 0.72 < 1: part of the pitch
    box is unstable), default 8 s scenario: every flight whose linearized loop is unstable fails
    stability, also those that stay inside the 2 rad/s bound for the 8 s (the old verdict passed
    them), every vertex dm = +1, dc = -1, dk = -1 is unstable, and no linearly stable flight fails."""
    af = fragile_airframe()
    assert robstab_margin(hinf["pitch"], af)["margin"] == pytest.approx(0.72, abs=0.005)
    scn = load_scenario("default")
    tbl = {"delta": {"scale": 1.0, "axes": ["pitch"]}, "servo_bandwidth_rad_s": [40.0, 80.0], "delay_s": [0.0, 0.005]}
    U = np.concatenate([np.array(list(product((0.0, 1.0), repeat=5))), np.random.default_rng(3).random((40, 5))])
    params, V, res = _flights(af, scn, tbl, U, hinf)
    (stab,) = [r for r in parse_requirements(None) if r.name == "stability"]
    ev = evaluate([stab], res.metrics, scenario_windows(scn))["stability"]
    m = res.metrics["pitch"]
    unstable = m["spectral_radius"] > 1.0
    assert 5 <= unstable.sum() < len(V)
    assert not ev["passed"][unstable].any()
    assert all("linear_unstable" in r for r in ev["reason"][unstable])
    inside = unstable & (np.maximum(m["peak_rate_rad_s"] / 2.0, m["peak_attitude_rad"] / 0.8) <= 1.0)
    assert inside.any()  # unstable flights the peak bound alone passed
    corner = (V[:, 0] == 1.0) & (V[:, 1] == -1.0) & (V[:, 2] == -1.0)
    assert corner.sum() == 4 and unstable[corner].all()
    stable = np.all(np.stack([res.metrics[a]["spectral_radius"] for a in ("pitch", "roll")]) < 1.0, axis=0)
    assert stable.sum() > 30 and ev["passed"][stable].all()
    assert set(ev["seen_by"][unstable]) <= {"linear", "linear+flight"}


@pytest.mark.slow
def test_a_slew_limited_limit_cycle_of_a_linearly_stable_loop_fails(tmp_path):
    """The LSDP pair at the vertex pitch (-1, -1, +1), roll (-1, +1, -1), servo 80 rad/s, delay
    5 ms, gyro noise 0.002 and bias 0.005 rad/s: both loops are linearly stable (slowest mode
    decaying at 0.1 1/s), the peaks stay far inside the bounds, and the servo bangs at its slew
    limit for most of the tail: a limit cycle the flight shows and the linear loop does not."""
    files = default_coefficient_files(tmp_path, method="lsdp")
    lsdp = {a: schema.load(f) for a, f in files.items()}
    af = load_airframe()
    tbl = {
        "delta": {"scale": 1.0},
        "servo_bandwidth_rad_s": [40.0, 80.0],
        "delay_s": [0.0, 0.005],
        "gyro_noise_rad_s": [0.0, 0.002],
        "gyro_bias_rad_s": [-0.005, 0.005],
    }
    U = np.array([[0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0]])
    _, _, res = _flights(af, load_scenario("default"), tbl, U, lsdp)
    (stab,) = [r for r in parse_requirements(None) if r.name == "stability"]
    ev = evaluate([stab], res.metrics, scenario_windows(load_scenario("default")))["stability"]
    for a in ("pitch", "roll"):
        m, ch = res.metrics[a], ev["checks"][a]
        assert m["spectral_radius"][0] < 1.0
        assert m["peak_rate_rad_s"][0] < 1.0
        assert m["tail_limited_fraction"][0] > 0.5
        assert ch["reasons"]["limit_cycle"][0] and not ch["reasons"]["linear_unstable"][0]
    assert not ev["passed"][0] and ev["reason"][0] == "limit_cycle" and ev["seen_by"][0] == "flight"


# --------------------------------------------------------------------------- the verdict (pure)
WIN = AxisWindows(("step", 0.5, 0.2, 3.0), (5.0, 0.1, 8.0), 5.0, 0.2, 8.0)


def _m(**kw):
    base = {
        "peak_rate_rad_s": 0.3,
        "peak_attitude_rad": 0.1,
        "spectral_radius": 0.995,
        "linear_growth_rate_1_s": np.log(0.995) * RATE,
        "growth_rate_1_s": -0.5,
        "tail_amplitude": 0.05,
        "tail_limited_fraction": 0.0,
    }
    base.update(kw)
    return {k: np.atleast_1d(np.asarray(v, float)) for k, v in base.items()}


@pytest.mark.parametrize(
    "kw,reasons",
    [
        ({}, set()),  # stable, decaying
        ({"growth_rate_1_s": 0.3, "tail_amplitude": 0.001}, set()),  # noise below the floor
        ({"peak_rate_rad_s": 2.5}, {"bound"}),
        ({"spectral_radius": 1.001, "linear_growth_rate_1_s": 0.4}, {"linear_unstable"}),
        ({"growth_rate_1_s": 0.3}, {"growth"}),
        ({"growth_rate_1_s": 0.01}, {"limit_cycle"}),  # not decaying, above the floor
        ({"tail_limited_fraction": 0.8, "growth_rate_1_s": -0.2}, {"limit_cycle"}),
        ({"spectral_radius": 1.0 + 1e-12, "linear_growth_rate_1_s": 0.0}, set()),  # a pole on the circle
        ({"spectral_radius": np.nan, "linear_growth_rate_1_s": np.nan}, set()),  # loop not known
        ({"peak_rate_rad_s": np.nan, "growth_rate_1_s": np.inf, "tail_amplitude": np.inf}, {"bound", "growth"}),
    ],
)
def test_stability_check_names_its_reasons(kw, reasons):
    c = stability_check(_m(**kw), (2.0, 0.8), WIN)
    got = {r for r, hit in c["reasons"].items() if hit[0]}
    assert got == reasons
    assert bool(c["passed"][0]) == (not reasons)
    if reasons:
        assert c["value"][0] >= 1.0  # the ranking the histograms and the search see
    else:
        assert c["value"][0] <= 1.0


def test_seen_by_says_which_of_loop_and_flight_finds_it():
    m = _m(spectral_radius=[1.002, 1.002, 0.99], linear_growth_rate_1_s=[0.8, 0.8, -4.0])
    m["tail_limited_fraction"] = np.array([0.9, 0.0, 0.9])
    c = stability_check(m, (2.0, 0.8), WIN)
    assert list(c["seen_by"]) == ["linear+flight", "linear", "flight"]


def test_the_growth_a_scenario_resolves_follows_its_tail():
    assert growth_resolution(WIN) == pytest.approx(np.log(1.1) / 1.0)  # 8 s, last event at 5 s: T = 1 s
    short = AxisWindows(None, None, 1.2, 0.2, 2.0)  # T = 0.4 s
    assert growth_resolution(short) == pytest.approx(np.log(1.1) / 0.4)
    assert growth_resolution(AxisWindows(None, None, 2.0, 0.2, 2.0)) == np.inf
    assert linear_growth_rate(np.array([1.0]), 1 / RATE)[0] == 0.0


@pytest.mark.slow
def test_sitl_fails_a_linearly_unstable_flight_that_stays_inside_the_bounds(tmp_path, hinf):
    """``fcsitl sitl`` on the RS-margin-0.72 airframe at pitch delta (1, -0.6, -0.6): the loop grows
    at about 0.3 1/s but the 8 s default flight peaks near 1 rad/s, inside the 2 rad/s bound; the
    verdict fails stability naming the linearized loop (exit 3), and says what it can detect."""
    import tomllib

    import tomli_w
    from sitl_helpers import sitl

    from fcsitl.sitl.exitcodes import EXIT_REQUIREMENT

    raw = tomllib.loads((DATA / "joker3.toml").read_text())
    raw.pop("plant", None)
    raw["axes"]["pitch"]["uncertainty"] = dict(FRAGILE_PITCH)
    af = tmp_path / "fragile.toml"
    af.write_text(tomli_w.dumps(raw))
    scn = tmp_path / "s.toml"
    scn.write_text(
        (DATA / "scenario_default.toml")
        .read_text()
        .replace("[plant]\n", "[plant]\npitch = { delta = [1.0, -0.6, -0.6] }\n")
    )
    files = {a: Path(c.source) for a, c in hinf.items()}
    code, s, err = sitl(
        "--airframe",
        af,
        "--scenario",
        scn,
        "--coeffs",
        f"{files['pitch']},{files['roll']}",
        "--out",
        tmp_path / "run",
        timeout=300,
    )
    assert code == EXIT_REQUIREMENT, err
    (chk,) = [c for c in s["requirements"]["checks"] if c["name"] == "stability"]
    p = chk["axes"]["pitch"]
    assert p["peak_rate_rad_s"] < 2.0 and p["peak_attitude_rad"] < 0.8  # the peak bounds alone pass it
    assert p["spectral_radius"] > 1.0 and 0.1 < p["linear_growth_rate_1_s"] < 0.6
    assert "linear_unstable" in p["reasons"] and not p["passed"]
    assert "spectral radius judges any growth" in p["detects"]
    assert chk["axes"]["roll"]["passed"]
    assert any("linearized loop unstable" in line for line in s["requirements"]["failed"])


@pytest.mark.slow
def test_as_flown_reports_the_flown_loops_stability(hinf):
    """The as-flown analysis (the default scenario's first-order servo, nominal plant): the
    H-inf pitch loop's spectral radius 0.994514 (slowest mode -2.2 1/s), stable, no reason."""
    from fcsitl.asflown import as_flown

    out = as_flown(
        "pitch", hinf, load_airframe(), load_scenario("default"), ideal_servo_variant=False, linear_range_variant=False
    )
    st = out["stability"]
    assert st["passed"] and st["reasons"] == [] and st["seen_by"] == ""
    assert st["spectral_radius"] == pytest.approx(0.994514, abs=2e-6)
    assert st["linear_growth_rate_1_s"] == pytest.approx(-2.20, abs=0.01)
