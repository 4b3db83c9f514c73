"""Controller-independent floors (fcsitl.campaign.feasibility): what no controller can meet."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lsim
from test_campaign import campaign_file, hinf, table_dict  # noqa: F401 - fixture

from fcsitl.campaign.engine import Campaign, make_plan
from fcsitl.campaign.feasibility import assess, crossover_limit, infeasible_flights, reach_time_floor
from fcsitl.campaign.spec import load_campaign, parse_campaign


def _default():
    spec = parse_campaign({})
    return spec.load()


def _by(floors, req, axis, kind):
    (f,) = [f for f in floors if f.requirement == req and f.axis == axis and f.kind == kind]
    return f


def test_default_box_settling_is_infeasible_where_the_bias_exceeds_the_band():
    """The shipped default: gyro bias up to 0.005 rad/s against the 2 % band of the 0.2 rad/s step
    (0.004 rad/s): settling is infeasible for |b| >= 0.004 on both axes, 20 % of the box (the bias is
    uniform over [-0.005, 0.005]); nothing else is."""
    af, scn, params, reqs = _default()
    floors = assess(params, reqs, scn, af)
    bad = [f for f in floors if f.infeasible]
    assert {(f.requirement, f.axis, f.kind) for f in bad} == {
        ("settling_time_s", "pitch", "gyro_bias_band"),
        ("settling_time_s", "roll", "gyro_bias_band"),
    }
    for f in bad:
        assert f.rigorous and f.floor == math.inf and f.bound == 2.0
        (ivs,) = f.region.values()
        np.testing.assert_allclose(ivs, [[-0.005, -0.004], [0.004, 0.005]], rtol=0, atol=1e-15)
        assert f.fraction == pytest.approx(0.2, abs=1e-12)
        assert "infeasible for any controller: settling_time_s" in f.line() and "0.004" in f.line()
    # the recovery band (10 % of 0.1 rad/s = 0.01) is above the bias: feasible, stated
    assert not _by(floors, "recovery_s", "pitch", "gyro_bias_band").infeasible
    # the steady commands are far below the 0.9 bound: 0.2 * 1.1 (step, b = 0) and 0.1 * 1.1 (disturbance)
    cmds = sorted(f.floor for f in floors if f.kind == "command_limit" and f.axis == "pitch")
    assert cmds == pytest.approx([0.1 * 1.1, 0.2 * 1.1], rel=1e-12)  # |b| = 0 is in the box


def test_a_bias_inside_the_band_leaves_everything_feasible():
    spec = parse_campaign({"parameters": {"gyro_bias_rad_s": [-0.003, 0.003]}})
    af, scn, params, reqs = spec.load()
    floors = assess(params, reqs, scn, af)
    assert floors and not [f for f in floors if f.infeasible]
    V = make_plan(params, 64, "sobol", 1).values()
    assert infeasible_flights(floors, params, V, scn, af) == {}


def test_a_peak_actuator_bound_below_the_held_command_is_infeasible_per_flight():
    """peak_actuator <= 0.2: holding the 0.2 rad/s step needs (0.2 - |b|) k / K, k = 1 + 0.1 dk."""
    spec = parse_campaign(
        {
            "parameters": {"delta": {"scale": 1.0, "components": ["dk"]}, "gyro_bias_rad_s": [-0.002, 0.002]},
            "requirements": {"peak_actuator": 0.2},
        }
    )
    af, scn, params, reqs = spec.load()
    floors = assess(params, reqs, scn, af)
    f = _by([f for f in floors if f.test == "step"], "peak_actuator", "pitch", "command_limit")
    assert f.infeasible and f.floor == pytest.approx(0.2 * 1.1, rel=1e-12)  # b = 0 at dk = +1 is in the box
    assert not _by([f for f in floors if f.test == "dist"], "peak_actuator", "pitch", "command_limit").infeasible
    V = make_plan(params, 200, "sobol", 3).values()
    mask = infeasible_flights(floors, params, V, scn, af)["peak_actuator"]
    names = [p.name for p in params]
    need = {
        ax: (0.2 - np.abs(V[:, names.index("gyro_bias_rad_s")])) * (1 + 0.1 * V[:, names.index(f"delta.{ax}.dk")])
        for ax in ("pitch", "roll")
    }
    np.testing.assert_array_equal(mask, (need["pitch"] > 0.2) | (need["roll"] > 0.2))
    assert 0 < mask.sum() < V.shape[0]


@pytest.mark.parametrize("zeta", [1.3, 0.2])
def test_the_slew_floor_is_never_beaten_by_an_admissible_command(zeta):
    """The floor bounds every command within the slew and deflection limits: a few admissible
    commands flown through the rate model reach the target no sooner; for an overdamped model
    (h >= 0) the fastest ramp to the limit reaches it exactly at the floor (to the grid step)."""
    wn, K, S, umax, tau, target = 11.0, 1.0, 20.0, 1.0, 0.004, 0.196
    dt = 2.5e-4
    floor = reach_time_floor(wn, zeta, K, 1.0, 1.0, 1.0, target, S, umax, tau, horizon_s=1.0, dt=dt)
    t = np.arange(0.0, 1.0 + dt, dt)
    sys = ([K * wn**2], [1.0, 2 * zeta * wn, wn**2])
    ramp = np.minimum(S * np.maximum(t - tau, 0.0), umax)
    slower = np.minimum(0.5 * S * np.maximum(t - tau, 0.0), umax)
    capped = np.minimum(S * np.maximum(t - tau, 0.0), 0.3)
    for u in (ramp, slower, capped):
        _, y, _ = lsim(sys, u, t)
        hit = np.nonzero(y >= target)[0]
        if hit.size:
            assert t[hit[0]] >= floor - dt
    if zeta > 1:
        _, y, _ = lsim(sys, ramp, t)
        assert t[np.nonzero(y >= target)[0][0]] == pytest.approx(floor, abs=2 * dt)


def test_crossover_limit_solves_the_phase_equation():
    tau, ws = 0.00875, 40.0
    w = crossover_limit(tau, ws)
    assert w * tau + math.atan(w / ws) == pytest.approx(math.pi / 4, abs=1e-12)
    assert crossover_limit(0.0, ws) == pytest.approx(ws)  # the servo alone: 45 deg at its bandwidth


#: a 3 s scenario whose step window (2.8 s) lets the H-infinity loop reach its steady state
LONG_STEP = """
[scenario]
name = "long-step"
duration_s = 3.0
mode = "rate"
[[events]]
time_s = 0.2
axis = "both"
kind = "step"
amplitude = 0.2
"""


@pytest.mark.slow
@pytest.mark.parametrize("b", [0.0042, 0.006])
def test_no_controller_settles_both_signs_of_a_bias_beyond_the_band(tmp_path, hinf, b):  # noqa: F811
    """Flown: the H-infinity pair (no exact integrator, T0 != 1) on the vertex pair +b / -b of a
    bias beyond the 0.004 rad/s band: it settles at most one of the two on each axis, as the floor
    says no controller can do better; and the floor puts both in its infeasible region."""
    path = campaign_file(tmp_path, hinf, flights=2)
    text = path.read_text()
    i, j = text.index("[scenario]"), text.index("[controllers]")
    text = text[:i] + LONG_STEP + text[j:]
    text = text.replace("[parameters]", f"[parameters]\ngyro_bias_rad_s = [{-b}, {b}]")
    path.write_text(text)
    spec = load_campaign(path)
    af, scn, params, reqs = spec.load()
    out = tmp_path / "run"
    summary = Campaign(spec, out, progress=False).run()
    tab = table_dict(out)
    names = [p.name for p in params]
    V = np.column_stack([np.array(tab[n], float) for n in names])
    bias = V[:, names.index("gyro_bias_rad_s")]
    # summary.json: the floors, and the pass counts over the feasible part beside the whole box's
    bad = [f for f in summary["feasibility"] if f["infeasible"]]
    assert {(f["requirement"], f["axis"], f["kind"]) for f in bad} == {
        ("settling_time_s", ax, "gyro_bias_band") for ax in ("pitch", "roll")
    }
    st = summary["controllers"]["hinf"]["requirements"]["settling_time_s"]
    feas = np.abs(bias) < 0.004
    ok = np.array(tab["req.settling_time_s.passed"])
    assert st["feasible"]["flights"] == int(feas.sum()) and st["feasible"]["passed"] == int((ok & feas).sum())
    assert (
        st["flights"] == len(bias) and "feasible" not in summary["controllers"]["hinf"]["requirements"]["overshoot_pct"]
    )
    whole = summary["controllers"]["hinf"]["feasible"]
    assert whole["passed"] == int((np.array(tab["passed"]) & feas).sum())
    plus = [i for i in range(len(bias)) if bias[i] == b]
    minus = [i for i in range(len(bias)) if bias[i] == -b]
    assert plus and minus
    floors = assess(params, reqs, scn, af, V=V)
    mask = infeasible_flights(floors, params, V, scn, af)["settling_time_s"]
    assert mask[plus + minus].all()
    pairs = 0
    for ax in ("pitch", "roll"):
        ts = np.array(tab[f"{ax}.settling_time_s"], float)
        for ip in plus:
            for im in minus:
                same = all(V[ip, k] == V[im, k] for k in range(len(names)) if names[k] != "gyro_bias_rad_s")
                if same:  # the mirror flight: at most one of the two settles within the bound
                    pairs += 1
                    assert not (ts[ip] <= 2.0 and ts[im] <= 2.0), (ax, ts[ip], ts[im])
    assert pairs >= 2 * 16  # every vertex has its mirror (2^4 vertices of the other parameters, two axes)
