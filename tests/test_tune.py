"""``fcsitl tune`` (docs/tune.md): the [tune] table's checks, a tuning run that improves its
objective on the model set, --json, --resume. The runs use a tiny campaign (a 2 s step scenario,
one uncertain parameter: 2 vertices, 6 sampled flights) so they take seconds, not minutes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fcsitl.cli.main import main
from fcsitl.tune.objective import initial_model_set
from fcsitl.tune.spec import TuneError, parse_tune

TINY = """
[campaign]
name = "tiny"
flights = 6
[scenario]
name = "short-step"
duration_s = 2.0
mode = "rate"
[[events]]
time_s = 0.2
axis = "both"
kind = "step"
amplitude = 0.2
[parameters]
servo_bandwidth_rad_s = [40.0, 80.0]
[search]
maxiter = 1
population = 5
[tune]
method = "pid"
style = "px4"
flights = 6
evaluations = 6
max_outer = 1
[tune.pid]
I = [0.05, 2.0]
"""


def _file(tmp_path, text=TINY):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("tbl", "words"),
    [
        ({"flightz": 3}, "unknown key 'tune.flightz'"),
        ({"pid": {"Q": [0.0, 1.0]}}, "unknown key 'tune.pid.Q'"),
        ({"pid": {"I": [2.0, 1.0]}}, "tune.pid.I': bounds reversed"),
        ({"pid": {"I": [0.1]}}, "tune.pid.I' must be [lo, hi]"),
        ({"pid": {}}, "method pid without tunables"),
        ({"method": "hinf"}, "method hinf: no tunable parameter"),
        ({"style": "betaflight"}, "unknown style 'betaflight'"),
        ({"evaluations": 0}, "'tune.evaluations' must be a whole number"),
    ],
)
def test_bad_tune_table_is_refused_naming_the_key(tbl, words):
    with pytest.raises(TuneError) as e:
        parse_tune(tbl)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_cli_refuses_a_bad_table_in_one_line_and_writes_nothing(tmp_path, capsys):
    p = _file(tmp_path, TINY.replace("I = [0.05, 2.0]", "I = [2.0, 0.05]"))
    out = tmp_path / "run"
    assert main(["tune", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fcsitl tune: error:") and "tune.pid.I" in err and "\n" not in err
    assert not out.exists()
    assert main(["tune", str(_file(tmp_path)), "--method", "lsdp", "--out", str(out)]) == 2
    assert "method lsdp: no tunable parameter" in capsys.readouterr().err
    assert not out.exists()


def test_initial_model_set_is_the_nominal_and_the_vertices_or_a_stated_subset():
    from fcsitl.airframe import load_airframe
    from fcsitl.campaign.params import parse_parameters
    from fcsitl.campaign.spec import DEFAULT_PARAMETERS

    params = parse_parameters(DEFAULT_PARAMETERS, load_airframe("joker3"))
    ms, note = initial_model_set(params, 16, seed=1)
    lo = np.array([p.lo for p in params])
    hi = np.array([p.hi for p in params])
    assert ms.n == 17 and ms.sources[0] == "nominal"
    assert np.allclose(ms.V[1], lo) and np.allclose(ms.V[2], hi)  # the all-low and all-high corners
    assert np.all((ms.V[1:] == lo) | (ms.V[1:] == hi))  # every other row a vertex
    assert f"16 of the {2 ** len(params)} vertices" in note
    few, note2 = initial_model_set(params[-2:], 16, seed=1)
    assert few.n == 5 and "all 4 vertices" in note2


@pytest.mark.slow
def test_tuning_improves_its_objective_and_resumes(tmp_path, capsys):
    p = _file(tmp_path)
    out = tmp_path / "run"
    assert main(["tune", str(p), "--out", str(out), "--json", "-q"]) == 0
    summary = json.loads(capsys.readouterr().out)
    state = json.loads((out / "tune.json").read_text())
    # what the run measured: the best evaluation beats the start (the rule's gains) on its model set
    ev = state["evaluations"]
    assert len(ev) == 6 and ev[0]["x"] == state["start"]
    it = state["iterations"][0]
    assert it["start_objective"] == ev[0]["objective"]
    assert it["best_objective"] == min(e["objective"] for e in ev) < it["start_objective"]
    # and on the final model set (grown by the campaign's failing flights), measured again
    fin = state["final_model_set"]
    assert summary["objective"] == {
        "start": fin["start"]["objective"],
        "tuned": fin["tuned"]["objective"],
        "on": "final model set",
    }
    assert summary["objective"]["tuned"] < summary["objective"]["start"]
    # the outputs: the pair, the campaign's pass fraction and interval, the figure
    from firmware_model import coeffs

    for a in ("pitch", "roll"):
        c = coeffs.load(summary["files"][a])
        assert c.axis == a
    camp = json.loads((out / "iterations" / "01" / "campaign" / "summary.json").read_text())["controllers"]["tuned"]
    assert summary["pass_fraction"] == camp["pass_fraction"] and summary["pass_ci95"] == camp["pass_ci95"]
    assert summary["flights"] == 8  # 6 sampled + 2 vertices
    assert (out / "convergence.png").stat().st_size > 0
    assert summary["outer_iterations"] == 1 and len(summary["files"]) == 2
    # the start pair flown on the same flights: the comparison
    base = summary["baseline"]
    assert base["flights"] == summary["flights"] and set(base["requirements"]) == set(summary["final_requirements"])
    assert coeffs.load(base["files"]["pitch"]).law.gains["I"] == pytest.approx(summary["start_gains"]["pitch"]["I"])
    # --resume with a larger --max-outer continues from tune.json: the first iteration is kept as it was
    if summary["status"] == "converged":
        pytest.skip("converged in one iteration: nothing to resume")
    assert main(["tune", "--resume", str(out), "--max-outer", "2", "-q"]) == 0
    state2 = json.loads((out / "tune.json").read_text())
    assert len(state2["iterations"]) == 2 and state2["iterations"][0] == state["iterations"][0]
    assert state2["evaluations"][:6] == ev and len(state2["evaluations"]) == 12
    assert state2["iterations"][1]["model_set_flights"] == len(state["model_set"])
    # a second run into the same folder is refused (nothing overwritten)
    assert main(["tune", str(p), "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err


def test_space_maps_the_unit_box_onto_the_bounds_log_or_linear():
    from fcsitl.tune.space import Space

    sp = Space(("pitch.K", "pitch.FF"), np.array([1.0, 0.0]), np.array([100.0, 0.5]), np.array([True, False]))
    assert np.allclose(sp.values([0.5, 0.5]), [10.0, 0.25])  # log: the geometric mean; linear: the middle
    assert np.allclose(sp.values([0.0, 1.0]), [1.0, 0.5])
    x = np.array([3.7, 0.12])
    assert np.allclose(sp.values(sp.unit(x)), x)
    assert np.allclose(sp.unit([1000.0, -1.0]), [1.0, 0.0])  # clipped into the box


def test_resume_of_a_folder_without_a_run_is_refused(tmp_path):
    from fcsitl.tune.loop import Tuner

    with pytest.raises(TuneError, match="no tuning run there"):
        Tuner(None, None, tmp_path, resume=True)
    (tmp_path / "tune.json").write_text("{not json")
    with pytest.raises(TuneError, match="not a tuning run"):
        Tuner(None, None, tmp_path, resume=True)


def test_comparison_table_names_every_requirement_and_never_settled_values():
    from fcsitl.tune.report import comparison_table

    start = {"requirements": {"settling_time_s": {"pass_fraction": 0.0, "worst_sampled": None, "worst_searched": None}}}
    tuned = {"settling_time_s": {"pass_fraction": 0.5, "worst_sampled": 1.25, "worst_searched": 1.5, "unit": "s"}}
    text = comparison_table(start, tuned)
    assert "settling_time_s" in text and "not finite" in text and "1.25 (1.5) s" in text


@pytest.mark.slow
@pytest.mark.parametrize("style", ["px4", "ardupilot"])
def test_the_start_point_is_the_design_rules_pair(style):
    """The start of a PID space is the rule's gains (fcsitl design --method pid --plant flown)."""
    from fcsitl.airframe import load_airframe
    from fcsitl.design.pipeline import design
    from fcsitl.tune.space import pid_problem

    af = load_airframe("joker3")
    pb = pid_problem(af, parse_tune({"style": style, "pid": {"I": [0.0, 10.0]}}))
    docs = pb.documents(pb.start())
    for a in ("pitch", "roll"):
        ref = design("pid", a, airframe=af, plant="flown", style=style)
        assert docs[a]["law"] == ref.doc["law"]
