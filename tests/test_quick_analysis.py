"""Cheap unit tests of the analysis summary and figures, the "as flown" metrics and the thesis
comparison's rows and markdown.

The tests proper run ``fcsitl analyze`` and ``fcsitl reproduce`` in child processes on designed
controllers (tests/test_cli_design.py, tests/test_asflown.py, tests/test_reproduce.py); these
call the same functions directly on a hand-made PI controller, a one-and-a-half-second flight and
a hand-made report, so that the quick subset (``pytest -m "not slow"``) exercises every module.
"""

from __future__ import annotations

import json
import math

import control as ct
import numpy as np
import pytest

from fcsitl import reproduce
from fcsitl.analysis import plots
from fcsitl.analysis.summary import analyze_controller, json_summary
from fcsitl.asflown import LINEAR_RANGE_SCALE, REPORTED, as_flown, linear_columns, scenario_events
from fcsitl.scenario import loads_scenario
from fcsitl.thesis import REFERENCE
from firmware_model import coeffs as schema
from firmware_model.testing import pi_doc

#: the PI rate controller of these tests, u = KP e + KI ∫e: on the pitch design model it
#: overshoots a rate step by 11.7 % (linear analysis), without saturating a 0.3 rad/s step
KP, KI = 0.6, 4.0

FLIGHT = """
[scenario]
name = "quick"
duration_s = 1.5
mode = "rate"
[plant]
servo = "{servo}"
[[events]]
time_s = 0.1
axis = "pitch"
kind = "step"
amplitude = {step}
[[events]]
time_s = 0.9
axis = "pitch"
kind = "disturbance_step"
amplitude = 0.1
"""


@pytest.fixture(scope="module")
def pi_analysis(af):
    """The linear analysis (no µ) of the continuous PI on the pitch design model."""
    K = ct.ss(ct.tf([KP, KI], [1.0, 0.0]))
    return analyze_controller(af.axis("pitch"), K, "pi", robust=False)


@pytest.fixture(scope="module")
def pi_ctrl():
    return {a: schema.loads(json.dumps(pi_doc(KP, KI, axis=a))) for a in ("pitch", "roll")}


def test_json_summary_is_the_analysis_without_curves(pi_analysis):
    """analysis.summary: the CLI's JSON object carries the analysis's figures, no array curves,
    and the γ figures only for an H∞ design."""
    res = pi_analysis
    assert res["stable"] and res["kind"] == "rate" and "curves" in res
    j = json_summary("pi", "pitch", res, figures={"gamma": 1.3, "order": 1}, file="pi_pitch.json")
    assert (j["method"], j["axis"], j["file"], j["order"]) == ("pi", "pitch", "pi_pitch.json", 1)
    assert j["gamma"] is None and j["gamma_opt"] is None and j["emax"] is None  # not an H∞ / LSDP design
    assert (
        j["np_peak"] == res["np_peak"]["peak"]
        and j["np_peak_frequency_rad_s"] == res["np_peak"]["peak_frequency_rad_s"]
    )
    for k in ("overshoot_pct", "settling_time_s", "rise_time_s"):
        assert j["step"][k] == res["step"][k]
    assert j["disturbance"] == res["disturbance"] and j["family"] == res["family"]
    assert "curves" not in json.dumps(j)
    h = json_summary("hinf", "pitch", res, figures={"gamma": 1.3, "gamma_opt": 1.2})
    assert (h["gamma"], h["gamma_opt"]) == (1.3, 1.2)


def test_linear_columns_are_the_linear_figures_in_the_flight_definitions(pi_analysis):
    """asflown.linear_columns: overshoot and settling as analysed; the unit-step command scaled to
    the scenario's step; the disturbance peak of an output step is the step itself (scaled to the
    scenario's size), recovered within the run."""
    scn = loads_scenario(FLIGHT.format(servo="ideal", step=0.3))
    lin = linear_columns(pi_analysis, scn, "pitch")
    assert lin["overshoot_pct"] == pi_analysis["step"]["overshoot_pct"]
    assert lin["settling_time_s"] == pi_analysis["step"]["settling_time_s"]
    assert lin["peak_actuator_at_full_amplitude"] == pytest.approx(0.3 * pi_analysis["step_peak_actuator"], rel=1e-12)
    assert lin["peak_deviation"] == pytest.approx(0.1, rel=1e-6)
    assert 0 < lin["recovery_s"] < 10
    assert scenario_events(scn, "roll") == {"step": None, "disturbance": None}


def test_as_flown_in_the_linear_range_is_linear(af, pi_ctrl, pi_analysis):
    """asflown.as_flown with an ideal servo and a step too small to saturate: the flight and its
    linear-range variant (1 % amplitudes) are the same linear loop, so the overshoot and the peak
    command scaled back agree to float32 rounding (measured: 3e-7 relative); no ideal-servo
    variant (the servo is ideal already). The discrete loop is the continuous design model up to
    the 400 Hz hold: the same overshoot within 1 percentage point, the same peak command within 1 %."""
    scn = loads_scenario(FLIGHT.format(servo="ideal", step=0.05))
    out = as_flown("pitch", pi_ctrl, af, scn)
    m, lr = out["metrics"], out["linear_range"]
    assert set(m) == set(REPORTED) and "ideal_servo" not in out
    assert m["saturation_s"] == 0.0 and 0.0 < m["peak_actuator"] < 0.2
    assert m["overshoot_pct"] > 5.0  # a real overshoot to compare
    assert lr["amplitude_scale"] == LINEAR_RANGE_SCALE
    assert lr["overshoot_pct"] == pytest.approx(m["overshoot_pct"], rel=1e-5)
    assert lr["peak_actuator_at_full_amplitude"] == pytest.approx(m["peak_actuator"], rel=1e-5)
    assert abs(m["overshoot_pct"] - pi_analysis["step"]["overshoot_pct"]) < 1.0
    assert m["peak_actuator"] == pytest.approx(0.05 * pi_analysis["step_peak_actuator"], rel=0.01)
    assert out["plant"]["servo"] == "ideal" and out["plant"]["slew_limit_per_s"] is None
    assert out["scenario"]["step"] == {"time_s": 0.1, "amplitude": 0.05, "kind": "step"}
    c = out["curves"]
    assert c["t"].shape == c["u"].shape == (600,)  # 1.5 s at the airframe's 400 Hz loop


def test_as_flown_servo_variant_and_its_figure(af, pi_ctrl, tmp_path):
    """With the first-order servo the ideal-servo variant is flown too: the servo's lag adds more
    than 5 points of overshoot (measured 25.2 % against 12.6 %), and without it the 0.3 rad/s step
    flies the 0.05 rad/s step's overshoot (nothing saturates: the loop is linear). analysis.plots
    draws the as-flown figure."""
    scn = loads_scenario(FLIGHT.format(servo="first_order", step=0.3))
    out = as_flown("pitch", pi_ctrl, af, scn, linear_range_variant=False)
    assert "linear_range" not in out and set(out["ideal_servo"]) == set(REPORTED)
    assert out["metrics"]["overshoot_pct"] - out["ideal_servo"]["overshoot_pct"] > 5.0
    assert out["metrics"]["saturation_s"] == 0.0 and out["ideal_servo"]["saturation_s"] == 0.0
    small = as_flown(
        "pitch", pi_ctrl, af, loads_scenario(FLIGHT.format(servo="ideal", step=0.05)), linear_range_variant=False
    )
    assert out["ideal_servo"]["overshoot_pct"] == pytest.approx(small["metrics"]["overshoot_pct"], rel=1e-5)
    assert out["plant"]["slew_limit_per_s"] == af.axis("pitch").u_rate_limit
    assert out["plant"]["deflection_limits"] == [af.axis("pitch").u_min, af.axis("pitch").u_max]
    p = plots.plot_as_flown({"as_flown": out}, "PI pitch", tmp_path / "fig" / "as_flown.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_family_curve_labels_name_their_corner():
    assert plots.corner_label({"wn_pct": 0.0, "zeta_pct": 0.0}) == "nominal"
    assert plots.corner_label({"wn_pct": -30.0, "zeta_pct": 25.0}) == "wn -30 %, ζ +25 %"


def test_coefficient_errors_of_a_known_transfer_function():
    """reproduce.coefficient_errors: monic coefficients against printed ones, relative errors."""
    K = ct.tf([2.0, 6.0], [2.0, 6.0, 4.0])  # monic: (s + 3) / (s² + 3 s + 2)
    rows = reproduce.coefficient_errors(ct.ss(K), [1.0, 3.0], [1.0, 3.0, 2.2])
    assert [r["coef"] for r in rows] == ["num s^1", "num s^0", "den s^2", "den s^1", "den s^0"]
    np.testing.assert_allclose([r["ours"] for r in rows], [1.0, 3.0, 1.0, 3.0, 2.0], rtol=1e-9)
    np.testing.assert_allclose([r["rel_err"] for r in rows], [0, 0, 0, 0, 0.2 / 2.2], atol=1e-9)


def test_rows_compare_with_the_thesis_reference():
    """reproduce.comparison_row: status from the shared thesis reference and its tolerance (match within it,
    differs outside), 'reported' without a tolerance; plain_arrays unwraps array subclasses."""
    ref = REFERENCE[("hinf", "np_peak")]
    ok = reproduce.comparison_row("hinf", "pitch", "NP peak", ref["pitch"] * (1 + 0.5 * ref["rtol"]), ref_key="np_peak")
    assert ok["status"] == "match" and ok["thesis"] == ref["pitch"] and ok["tolerance"] == ref["rtol"]
    assert ok["rel_diff"] == pytest.approx(0.5 * ref["rtol"])
    bad = reproduce.comparison_row("hinf", "pitch", "NP peak", ref["pitch"] * (1 + 2 * ref["rtol"]), ref_key="np_peak")
    assert bad["status"] == "differs"
    assert reproduce.comparison_row("hinf", "pitch", "gamma optimal", 1.1)["status"] == "reported"
    sub = np.ma.masked_array([1.0, 2.0])
    out = reproduce.plain_arrays({"a": [sub, (sub,)], "b": 3})
    assert type(out["a"][0]) is np.ndarray and type(out["a"][1][0]) is np.ndarray and out["b"] == 3


def test_markdown_of_a_hand_made_report():
    """reproduce.markdown: one table line per row (∞ and missing values readable), every note as
    a section, the row's note linked to it."""
    rows = [
        reproduce.comparison_row("hinf", "pitch", "NP peak", 0.97, ref_key="np_peak", note="gamma"),
        reproduce.comparison_row("lsdp", "roll", "emax", math.inf, ref_key="emax"),
        reproduce.comparison_row("di", "pitch", "order", None),
    ]
    rep = {"rows": rows, "results": {}, "airframe": "joker3", "notes": {"gamma": "why γ differs"}}
    md = reproduce.markdown(rep, command="fcsitl reproduce --quick")
    lines = md.splitlines()
    table = [ln for ln in lines if ln.startswith("| hinf") or ln.startswith("| lsdp") or ln.startswith("| di")]
    assert len(table) == 3 and "`fcsitl reproduce --quick`" in md
    assert "[gamma](#gamma)" in table[0] and "| 0.97 |" in table[0]
    assert "| ∞ |" in table[1] and "| — |" in table[2]
    assert "### gamma" in lines and "why γ differs" in lines
