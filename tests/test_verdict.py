"""The SITL verdict (fcsitl/sitl/verdict.py): requirements of a flight and interference, pure.

The flights here are synthetic time series with known metrics (the metric definitions
themselves are tested in test_requirements.py); what is tested is which requirements judge a
flight, how a failure is named, and what counts as interference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcsitl.plant.core import COLUMNS
from fcsitl.requirements import DEFAULT_BOUNDS
from fcsitl.scenario import ScenarioError, loads_scenario
from fcsitl.sitl import verdict
from fcsitl.sitl.metrics import axis_metrics

RATE = 400.0
SCN = """
[scenario]
name = "t"
duration_s = 4.0
[[events]]
time_s = 0.5
axis = "both"
kind = "step"
amplitude = 0.2
[[events]]
time_s = 2.5
axis = "both"
kind = "disturbance_step"
amplitude = 0.1
"""


def flight(scn, overshoot=0.1, diverge_axis=None, tau=0.05):
    """A plant.csv-like array: second-order-looking step responses with a chosen overshoot and an
    exponentially decaying disturbance; ``diverge_axis`` gets a rate growing without bound."""
    n = int(scn.duration_s * RATE)
    t = np.arange(n) / RATE
    data = np.zeros((n, len(COLUMNS)))
    c = {name: i for i, name in enumerate(COLUMNS)}
    data[:, c["k"]] = np.arange(n)
    data[:, c["t_s"]] = t
    for ax in ("roll", "pitch"):
        sp = np.where(t >= 0.5, 0.2, 0.0)
        s = np.clip(t - 0.5, 0, None)
        # 1 - exp(-s/tau)(1 - ...) with a bump of the requested overshoot that decays fast
        y = np.where(t >= 0.5, 0.2 * (1 - np.exp(-s / tau)) + 0.2 * overshoot * np.exp(-((s - 0.15) ** 2) / 0.002), 0.0)
        y = y + np.where(t >= 2.5, 0.1 * np.exp(-np.clip(t - 2.5, 0, None) / tau), 0.0)
        if ax == diverge_axis:
            y = y + np.where(t >= 2.5, 0.01 * np.exp(4.0 * np.clip(t - 2.5, 0, None)), 0.0)
        data[:, c[f"sp_{ax}"]] = sp
        data[:, c[f"rate_{ax}"]] = y
        data[:, c[ax]] = np.cumsum(y) / RATE
        data[:, c[f"u_{ax}"]] = 0.3 * np.tanh(y)
    return list(COLUMNS), data


def overshoot_of(cols, data, ax):
    """Overshoot of the synthetic step [%], computed directly from the samples of its window."""
    t, y = data[:, cols.index("t_s")], data[:, cols.index(f"rate_{ax}")]
    w = (t >= 0.5) & (t < 2.5)
    return 100.0 * (y[w].max() / 0.2 - 1.0)


def metrics_of(scn, cols, data):
    return {ax: axis_metrics(cols, data, scn, ax, -1.0, 1.0, 1 / RATE).result() for ax in ("pitch", "roll")}


def judge(text, open_loop=(), **kw):
    scn = loads_scenario(text)
    cols, data = flight(scn, **kw)
    plan = verdict.requirement_plan(scn.requirements_table, open_loop)
    judge.overshoot = overshoot_of(cols, data, "pitch")
    return plan, verdict.check_requirements(plan, metrics_of(scn, cols, data), scn)


def test_without_a_table_only_divergence_is_enforced_and_the_thesis_specs_are_advisory():
    plan, r = judge(SCN, overshoot=0.3)  # 25 % overshoot: beyond the thesis's 20 %
    assert plan.source == "default" and [q.name for q in plan.enforced] == ["stability"]
    assert {q.name for q in plan.advisory} == set(DEFAULT_BOUNDS) - {"stability"}
    assert r["passed"] and r["failed"] == []
    assert any(line.startswith("overshoot_pct on pitch: ") for line in r["advisory_failed"])
    ov = next(c for c in r["checks"] if c["name"] == "overshoot_pct")
    assert not ov["enforced"] and not ov["passed"]
    assert judge.overshoot > 24.0
    assert ov["axes"]["pitch"]["value"] == pytest.approx(judge.overshoot, abs=1e-9)
    assert ov["axes"]["pitch"]["bound"] == 20.0


def test_an_empty_table_enforces_the_shipped_defaults():
    plan, r = judge(SCN + "\n[requirements]\n", overshoot=0.3)
    assert plan.source == "scenario" and {q.name for q in plan.enforced} == set(DEFAULT_BOUNDS)
    assert not r["passed"]
    ov = f"{judge.overshoot:.1f} %"
    assert r["failed"] == [f"overshoot_pct on pitch: {ov} > 20.0 %", f"overshoot_pct on roll: {ov} > 20.0 %"]


def test_per_axis_bounds_and_dropped_defaults():
    text = SCN + "\n[requirements]\novershoot_pct = false\n[requirements.pitch]\novershoot_pct = 40.0\n"
    _, r = judge(text, overshoot=0.3)
    ov = next(c for c in r["checks"] if c["name"] == "overshoot_pct")
    assert set(ov["axes"]) == {"pitch"} and ov["axes"]["pitch"]["bound"] == 40.0 and ov["passed"]
    assert r["passed"]


def test_divergence_is_named_with_the_axis_and_the_peak():
    _, r = judge(SCN, diverge_axis="pitch")
    assert not r["passed"]
    (line,) = r["failed"]
    assert line.startswith("stability (divergence) on pitch: peak rate ")
    st = next(c for c in r["checks"] if c["name"] == "stability")
    p = st["axes"]["pitch"]
    assert p["peak_rate_rad_s"] > p["rate_bound_rad_s"] == DEFAULT_BOUNDS["stability"][0][0]
    assert st["axes"]["roll"]["passed"]


def test_unsettled_step_is_named():
    text = SCN + "\n[requirements]\ndefaults = false\nsettling_time_s = 2.0\n"
    _, r = judge(text, tau=3.0)  # far too slow to settle in the 2 s window
    assert "settling_time_s on pitch: did not settle within the step window (bound 2 s)" in r["failed"]


def test_open_loop_axes_are_not_judged():
    plan, r = judge(SCN + "\n[requirements]\n", open_loop=("roll",), diverge_axis="roll", overshoot=0.0)
    assert plan.not_judged == ("roll",)
    assert r["passed"] and "roll" in r["not_judged"]
    assert all("roll" not in c["axes"] for c in r["checks"])


def test_a_scenario_without_the_measurement_lists_it_as_not_measured():
    text = SCN.replace('kind = "disturbance_step"', 'kind = "gust"\nduration_s = 0.3') + "\n[requirements]\n"
    _, r = judge(text)
    assert "recovery_s" in r["not_measured"]


def test_malformed_requirements_are_refused_naming_the_key():
    with pytest.raises(ScenarioError, match=r"requirements\.overshoot"):
        loads_scenario(SCN + "\n[requirements]\novershoot = 3\n")
    with pytest.raises(ScenarioError, match=r"requirements\.settling_time_s"):
        loads_scenario(SCN + "\n[requirements]\nsettling_time_s = 'fast'\n")
    with pytest.raises(ScenarioError, match="'requirements' must be a table"):
        loads_scenario("requirements = 3\n" + SCN)


# --------------------------------------------------------------------------- interference
PLAN = verdict.RunPlan(setpoint_link="hil")
CLEAN_P = {"cycles": 3200, "stepped_on": 0, "disarmed_in_flight": 0, "address": "127.0.0.1:4000"}
CLEAN_F = {"failsafes": 0, "servo_failsafes": 0, "setpoint_sources": {"hil 127.0.0.1:4000": 16}, "hil": {}}


def names(found):
    return [f["name"] for f in found]


def test_a_clean_run_has_no_interference():
    assert verdict.interference(PLAN, CLEAN_P, CLEAN_F) == []
    assert verdict.interference(PLAN, {}, {}) == []  # no reports at all: nothing to say


def test_disarm_failsafe_foreign_setpoints_params_and_stale_answers_are_named():
    p = dict(CLEAN_P, disarmed_in_flight=1200, stepped_on=185)
    f = dict(
        CLEAN_F,
        failsafes=1,
        setpoint_sources={"hil 127.0.0.1:4000": 16, "gcs 127.0.0.1:5555": 400},
        params_set_armed={"SP_SOURCE": 1, "SP_RATE_MAX": 1, "SR_ATTITUDE": 2},
    )
    found = verdict.interference(PLAN, p, f)
    assert names(found) == ["disarmed", "failsafe", "foreign_setpoints", "params_changed", "stale_answers"]
    by = {x["name"]: x for x in found}
    assert by["foreign_setpoints"]["sources"] == {"gcs 127.0.0.1:5555": 400}
    assert by["params_changed"]["params"] == {"SP_SOURCE": 1, "SP_RATE_MAX": 1}  # stream rates do not count
    assert by["stale_answers"]["count"] == 185


def test_setpoints_over_the_gcs_link_come_from_the_plants_gcs_socket():
    plan = verdict.RunPlan(setpoint_link="gcs")
    p = dict(CLEAN_P, gcs_side_address="127.0.0.1:4001")
    ok = dict(CLEAN_F, setpoint_sources={"gcs 127.0.0.1:4001": 16})
    assert verdict.interference(plan, p, ok) == []
    bad = dict(CLEAN_F, setpoint_sources={"gcs 127.0.0.1:4001": 16, "hil 127.0.0.1:4000": 3})
    assert names(verdict.interference(plan, p, bad)) == ["foreign_setpoints"]


def test_planned_servo_failsafe_and_rare_stale_answers_are_not_interference():
    f = dict(CLEAN_F, servo_failsafes=1)
    assert names(verdict.interference(PLAN, CLEAN_P, f)) == ["failsafe"]
    planned = verdict.RunPlan(setpoint_link="hil", planned_servo_failsafe=True)
    assert verdict.interference(planned, CLEAN_P, f) == []
    few = math.floor(verdict.STALE_FRACTION_MAX * 3200)  # at the allowed fraction
    assert verdict.interference(PLAN, dict(CLEAN_P, stepped_on=few), CLEAN_F) == []


def test_real_time_stale_answers_count_controls_older_than_four_periods():
    rt = dict(CLEAN_P, mode="realtime", cycles=200, stepped_on=150)  # late by a period or two: jitter
    # (issue 24: so many cycles without a fresh answer are a deadline problem of their own, named apart)
    assert names(verdict.interference(PLAN, dict(rt, stale_controls=40), CLEAN_F)) == ["deadline_misses"]
    f, _ = verdict.interference(PLAN, dict(rt, stale_controls=185), CLEAN_F)  # issue 14's 5000-state controller
    assert f["name"] == "stale_answers" and f["count"] == 185 and "185 of 200 cycles" in f["detail"]


def test_real_time_deadline_misses_above_the_threshold_are_named():
    """Firmware overruns plus plant cycles stepped on, as a fraction of the real-time flight's
    cycles: at DEADLINE_MISS_FRACTION_MAX nothing, above it ``deadline_misses``; never in lockstep
    (a lockstep cycle waits for its answer: stepped-on cycles there are stale answers)."""
    limit = verdict.DEADLINE_MISS_FRACTION_MAX
    rt = dict(CLEAN_P, mode="realtime", cycles=24000)
    at = int(limit * 24000)
    assert verdict.interference(PLAN, dict(rt, stepped_on=at - 6), dict(CLEAN_F, overruns=6)) == []
    (f,) = verdict.interference(PLAN, dict(rt, stepped_on=at - 6), dict(CLEAN_F, overruns=7))
    assert f["name"] == "deadline_misses" and f["count"] == at + 1
    assert "7 firmware overruns while armed" in f["detail"] and f"{at - 6} plant cycles" in f["detail"]
    assert verdict.interference(PLAN, dict(CLEAN_P, stepped_on=20), dict(CLEAN_F, overruns=500)) == []
    short = dict(CLEAN_P, mode="realtime", cycles=400)  # a 1 s flight: one 50 ms stall is not judged
    assert verdict.interference(PLAN, dict(short, stepped_on=10), dict(CLEAN_F, overruns=10)) == []
    (f,) = verdict.interference(PLAN, dict(short, stepped_on=11), dict(CLEAN_F, overruns=10))
    assert f["name"] == "deadline_misses" and f["count"] == verdict.DEADLINE_MISS_MIN + 1


def test_exit_codes_are_distinct_and_ordered():
    codes = verdict.EXIT_CODES
    assert len(set(codes)) == len(codes) and verdict.EXIT_REQUIREMENT not in (0, 1, 2)
    ec = verdict.exit_code
    assert ec(run_failed=False, interrupted=False, interfered=False, requirements_passed=True) == 0
    assert ec(run_failed=False, interrupted=False, interfered=False, requirements_passed=False) == 3
    assert ec(run_failed=False, interrupted=False, interfered=True, requirements_passed=False) == 4
    assert ec(run_failed=True, interrupted=False, interfered=True, requirements_passed=False) == 1
    assert ec(run_failed=True, interrupted=True, interfered=True, requirements_passed=False) == 130


def test_the_thesis_scenario_is_the_default_flight_with_the_thesis_requirements():
    from fcsitl.scenario import load_scenario

    d, t = load_scenario("default"), load_scenario("thesis")
    assert d.requirements_table is None and t.requirements_table == {}
    for field in (
        "duration_s",
        "mode",
        "events",
        "gyro_std_rad_s",
        "gyro_bias_rad_s",
        "servo",
        "delay_s",
        "perturbation",
    ):
        assert getattr(d, field) == getattr(t, field), field
    plan = verdict.requirement_plan(t.requirements_table)
    assert {r.name for r in plan.enforced} == set(DEFAULT_BOUNDS)
