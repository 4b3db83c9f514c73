"""fcsitl campaign: the campaign file, the plan, the engine (Parquet, resume), search, statistics."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fcsitl.airframe import load_airframe
from fcsitl.campaign.engine import Campaign, chunks_of, make_plan, read_results
from fcsitl.campaign.params import parse_parameters
from fcsitl.campaign.report import clopper_pearson
from fcsitl.campaign.search import stability_boundary, worst_case
from fcsitl.campaign.spec import load_campaign
from fcsitl.cli.main import main
from fcsitl.design.cache import default_coefficient_files

#: a 2 s scenario keeps the flights short: a pitch and roll step, an output disturbance step
SCENARIO = """
[scenario]
name = "short"
duration_s = 2.0
mode = "rate"
[[events]]
time_s = 0.2
axis = "both"
kind = "step"
amplitude = 0.2
[[events]]
time_s = 1.2
axis = "both"
kind = "disturbance_step"
amplitude = 0.1
"""


@pytest.fixture(scope="module")
def hinf(tmp_path_factory):
    return default_coefficient_files(tmp_path_factory.mktemp("coeffs"), method="hinf")


def campaign_file(
    tmp: Path, hinf: dict, extra: str = "", *, flights=40, chunk=16, search=False, replay=False, figures=False
) -> Path:
    """A small campaign file; without its figures unless ``figures`` (drawing them takes seconds:
    only the tests that look at them ask for them)."""
    text = f"""
[campaign]
name = "t"
flights = {flights}
chunk = {chunk}
seed = 7
{SCENARIO.replace("[scenario]", "[scenario]", 1)}
[controllers]
hinf = ["{hinf["pitch"]}", "{hinf["roll"]}"]

[parameters]
delta = {{ scale = 1.0, axes = ["pitch"], components = ["dm", "dc"] }}
delay_s = [0.0, 0.004]
gyro_noise_rad_s = [0.0, 0.002]

[search]
enabled = {str(search).lower()}
maxiter = 3
population = 12

[replay]
enabled = {str(replay).lower()}

[crosscheck]
enabled = false

[figures]
enabled = {str(figures).lower()}
{extra}
"""
    p = tmp / "campaign.toml"
    p.write_text(text)
    return p


def table_dict(out: Path, name: str = "hinf") -> dict:
    t = read_results(out, name)
    return {c: t.column(c).to_pylist() for c in t.column_names}


def assert_same_tables(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        va, vb = a[k], b[k]
        if va and isinstance(va[0], float):
            np.testing.assert_array_equal(np.array(va, float), np.array(vb, float), err_msg=k)  # NaN == NaN here
        else:
            assert va == vb, k


# --------------------------------------------------------------------------- plan and search (pure)
def test_plan_has_every_vertex_then_quasi_random_points():
    af = load_airframe()
    params = parse_parameters({"delta": {"scale": 2.0, "axes": ["roll"]}, "delay_s": [0.0, 0.01]}, af)
    for sampling in ("sobol", "lhs"):
        p = make_plan(params, 100, sampling, seed=3)
        assert p.n == 2**4 + 100
        assert p.vertex[:16].all() and not p.vertex[16:].any()
        corners = {tuple(r) for r in p.unit[:16]}
        assert corners == {tuple(float(b) for b in f"{i:04b}") for i in range(16)}
        assert np.all((p.unit[16:] > 0) & (p.unit[16:] < 1))
        np.testing.assert_array_equal(p.values()[:, 0], -2.0 + 4.0 * p.unit[:, 0])  # the box x scale
        q = make_plan(params, 100, sampling, seed=3)
        np.testing.assert_array_equal(p.unit, q.unit)  # deterministic
        np.testing.assert_array_equal(p.seeds, q.seeds)
    assert chunks_of(10, 4) == [(0, 4), (4, 8), (8, 10)]


def test_clopper_pearson_exact_interval():
    # scipy's exact interval; k = 0 of n = 10: upper = 1 - 0.025^(1/10) = 0.30850
    lo, hi = clopper_pearson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 10), rel=1e-9)
    lo, hi = clopper_pearson(10, 10)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 10), rel=1e-9)
    lo, hi = clopper_pearson(50, 100)
    assert lo < 0.5 < hi and hi - lo == pytest.approx(0.2034, abs=1e-3)


def test_worst_case_search_finds_the_maximum_in_whole_populations():
    calls = []

    def f(U):
        calls.append(U.shape[0])
        return -np.sum((U - np.array([0.8, 0.1, 0.35])) ** 2, axis=1)

    r = worst_case(f, 3, x0=np.array([0.5, 0.5, 0.5]), maxiter=60, population=30, seed=1)
    np.testing.assert_allclose(r["x"], [0.8, 0.1, 0.35], atol=0.02)
    assert min(calls[1:]) >= 30  # vectorized: one call per population


def test_stability_boundary_brackets_the_first_unstable_scale():
    b = stability_boundary(lambda s: s >= 1.2345, 0.5, 2.0, per_round=16, rounds=4)
    assert b["bracket"][0] < 1.2345 <= b["bracket"][1]
    assert b["bracket"][1] - b["bracket"][0] < 1.5 / 15**4 * 1.01
    assert stability_boundary(lambda s: s > 5, 0.5, 2.0)["scale"] is None


# --------------------------------------------------------------------------- bad input
def _bad(tmp_path, capsys, argv, key):
    out = tmp_path / "out"
    code = main(["campaign", *argv, *([] if "--resume" in argv else ["--out", str(out)]), "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert key in err, err
    assert len(err.splitlines()) == 1, err
    assert not out.exists()  # nothing written


@pytest.mark.parametrize(
    "extra,key",
    [
        ("[bogus]\nx = 1", "bogus"),
        ("[requirements]\novershot_pct = 20", "requirements.overshot_pct"),
        ("[requirements.pitch]\nrecovery_s = 1.0\n[requirements.roll]\ngrowth = 1", "requirements.roll.growth"),
    ],
)
def test_bad_campaign_file_is_one_line_naming_the_key(tmp_path, capsys, hinf, extra, key):
    _bad(tmp_path, capsys, [str(campaign_file(tmp_path, hinf, extra))], key)


@pytest.mark.parametrize(
    "old,new,key",
    [
        ("flights = 40", "flights = -3", "campaign.flights"),
        ("chunk = 16", "chunk = 0", "campaign.chunk"),
        ("seed = 7", "seed = 7\nsampling = 'random'", "campaign.sampling"),
        ("delay_s = [0.0, 0.004]", "delay_s = [0.004, 0.0]", "parameters.delay_s"),
        ("delay_s = [0.0, 0.004]", "delay_s = [nan, 0.004]", "parameters.delay_s"),
        ("scale = 1.0,", "scale = nan,", "parameters.delta.scale"),
        ("scale = 1.0,", "scale = 9.0,", "parameters.delta"),  # m would reach zero
        ("delay_s = [0.0, 0.004]", 'airframe = { "axes.pitch.mass_kg" = [1, 2] }', "axes.pitch.mass_kg"),
        ("delay_s = [0.0, 0.004]", 'airframe = { "axes.pitch.rate" = [1, 2] }', "axes.pitch.rate"),
        (
            "delay_s = [0.0, 0.004]",
            'airframe = { "axes.pitch.weights.wp.gain" = [1, 2] }',
            "axes.pitch.weights.wp.gain",
        ),
        ("maxiter = 3", "maxiter = -1", "search.maxiter"),
        ("hinf = [", "hinf = 'nope'\nx = [", "controllers.hinf"),
        ("[crosscheck]", "[crosscheck]\nfast = true", "crosscheck.fast"),
        ("[figures]\nenabled = false", "[figures]\nenabled = 'no'", "figures.enabled"),
    ],
)
def test_bad_values_name_the_key(tmp_path, capsys, hinf, old, new, key):
    p = campaign_file(tmp_path, hinf)
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new, 1))
    _bad(tmp_path, capsys, [str(p)], key)


def test_requirement_the_scenario_cannot_measure(tmp_path, capsys, hinf):
    p = campaign_file(tmp_path, hinf, "[requirements]\nrecovery_s = 0.5")
    p.write_text(p.read_text().replace('kind = "disturbance_step"', 'kind = "gust"\nduration_s = 0.3'))
    _bad(tmp_path, capsys, [str(p)], "requirements.recovery_s")


def test_missing_controller_file_and_bad_options(tmp_path, capsys, hinf):
    p = campaign_file(tmp_path, hinf)
    _bad(tmp_path, capsys, [str(p), "--controllers", f"{tmp_path / 'no.json'},{hinf['roll']}"], "--controllers")
    _bad(tmp_path, capsys, [str(p), "--workers", "0"], "--workers")
    _bad(tmp_path, capsys, [str(p), "--flights", "-1"], "--flights")
    _bad(tmp_path, capsys, [str(p), "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0"], "--connect-timeout")
    _bad(tmp_path, capsys, ["--resume", str(tmp_path / "nothing")], "no campaign there")


@pytest.mark.slow
def test_unreachable_scheduler_names_the_address(tmp_path, capsys, hinf):
    """Refused within --connect-timeout (here 0.5 s: Dask retries a refused connection until then;
    the default 5 s waits for a scheduler that is still starting), nothing written."""
    argv = [str(campaign_file(tmp_path, hinf)), "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.5"]
    _bad(tmp_path, capsys, argv, "127.0.0.1:9")


# --------------------------------------------------------------------------- a campaign
@pytest.mark.slow
def test_small_campaign_writes_every_flight_once_and_reports(tmp_path, hinf):
    spec = load_campaign(campaign_file(tmp_path, hinf, search=True, replay=False, figures=True))
    out = tmp_path / "run"
    s = Campaign(spec, out, progress=False).run()
    tab = table_dict(out)
    n = 2**4 + 40  # 4 parameters: dm, dc of pitch, delay, gyro noise
    assert s["flights_per_controller"] == n and s["vertices"] == 16
    assert sorted(tab["flight"]) == list(range(n))  # every flight exactly once
    assert len(list((out / "results" / "hinf").glob("chunk-*.parquet"))) == math.ceil(n / 16)
    c = s["controllers"]["hinf"]
    assert c["passed"] == sum(tab["passed"])
    for name, st in c["requirements"].items():
        v = np.array(tab[f"req.{name}.value"], float)
        ok = np.array(tab[f"req.{name}.passed"])
        assert st["passed"] == int(ok.sum())
        lo, hi = st["pass_ci95"]
        assert lo <= st["pass_fraction"] <= hi
        ws = st["worst_sampled"]
        if np.all(np.isfinite(v)):
            assert ws["value"] == pytest.approx(float(np.max(v)))  # bounds are equal across axes here
        # the search starts from the worst sampled flight: it can only be as bad or worse
        inf = float("inf")  # None in the JSON: +inf (never settles)
        rs = st["worst_searched"]["relative"]
        assert (inf if rs is None else rs) >= (inf if ws["relative"] is None else ws["relative"]) - 1e-12
        assert st["worst_searched"]["evaluations"] > 0
    assert (out / "summary.json").exists() and (out / "plan.parquet").exists()
    assert json.loads((out / "summary.json").read_text())["name"] == "t"
    assert "figures_error" not in s, s.get("figures_error")
    figs = {Path(f).name for f in s["figures"]}
    assert {f"hist_{name}.png" for name in c["requirements"]} <= figs  # one histogram per requirement
    assert {"scatter_hinf.png", "sensitivity_hinf.png"} <= figs  # pass/fail scatter, metric vs parameter
    assert all(Path(f).stat().st_size > 1000 for f in s["figures"])


@pytest.mark.slow
def test_resume_of_a_finished_campaign_flies_nothing_and_refuses_changes(tmp_path, hinf, capsys):
    spec = load_campaign(campaign_file(tmp_path, hinf, flights=8))
    out = tmp_path / "run"
    Campaign(spec, out, progress=False).run()
    before = table_dict(out)
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "results").rglob("*.parquet")}
    Campaign(None, out, progress=False, resume=True).run()
    assert {p: p.stat().st_mtime_ns for p in (out / "results").rglob("*.parquet")} == mtimes
    assert_same_tables(before, table_dict(out))
    # the same folder with another campaign: refused
    code = main(["campaign", str(campaign_file(tmp_path, hinf, flights=9)), "--out", str(out), "-q"])
    assert code == 2 and "--resume" in capsys.readouterr().err


@pytest.mark.slow
def test_help_has_examples_and_json_prints_the_summary(tmp_path, hinf, capsys):
    with pytest.raises(SystemExit) as e:
        main(["campaign", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "examples:" in text and "--resume runs/clearance" in text and "--json" in text
    f = campaign_file(tmp_path, hinf, flights=4)
    code = main(["campaign", str(f), "--out", str(tmp_path / "run"), "--json", "-q"])
    assert code == 0
    s = json.loads(capsys.readouterr().out)
    assert s["schema"] == "fcsitl.campaign.summary" and s["flights_per_controller"] == 2**4 + 4
    assert s["figures"] == [] and not (tmp_path / "run" / "figures").exists()  # [figures] enabled = false


# --------------------------------------------------------------------------- the shell
def test_progress_line_shows_flights_rate_and_eta():
    import io

    from fcsitl.campaign.engine import Progress

    s = io.StringIO()  # not a terminal: one line per 10 s and the last one
    pr = Progress(10, s)
    pr.add(4)
    pr.add(6)
    lines = s.getvalue().splitlines()
    assert len(lines) == 2, lines
    assert "4/10 flights" in lines[0] and "flights/s" in lines[0] and "ETA" in lines[0]
    assert "10/10 flights" in lines[1] and "ETA     0 s" in lines[1]
    resumed = io.StringIO()  # a resume that finds every flight done
    Progress(10, resumed).add(10, already=True)
    assert "10/10 flights" in resumed.getvalue() and "ETA     0 s" in resumed.getvalue()
    quiet = io.StringIO()
    Progress(10, quiet, enabled=False).add(10)
    assert quiet.getvalue() == ""


@pytest.mark.slow
def test_campaign_without_quiet_shows_progress_on_stderr(tmp_path, hinf, capsys):
    code = main(["campaign", str(campaign_file(tmp_path, hinf, flights=4)), "--out", str(tmp_path / "run")])
    assert code == 0
    cap = capsys.readouterr()
    status = [line for line in cap.err.replace("\r", "\n").splitlines() if line.startswith("campaign: [")]
    assert status and f"{2**4 + 4}/{2**4 + 4} flights" in status[-1] and "ETA" in status[-1], cap.err
    assert "pass every requirement" in cap.out  # the table on stdout


def test_no_argument_runs_the_shipped_default(monkeypatch, tmp_path):
    """``fcsitl campaign`` alone: the four methods' pairs, 10 000 Sobol flights each plus the
    vertices, the default parameters and the thesis's requirements, search, replays, cross-check."""
    import fcsitl.campaign.engine as engine
    from fcsitl.campaign.spec import DEFAULT_PARAMETERS, METHODS

    seen = {}

    class Fake:
        def __init__(self, spec, out, **kw):
            seen.update(spec=spec, out=out, kw=kw)
            self.out = out

        def run(self):
            return {"name": seen["spec"].name, "out": str(self.out), "flights_per_controller": 0, "controllers": {}}

    monkeypatch.setattr(engine, "Campaign", Fake)
    monkeypatch.chdir(tmp_path)
    assert main(["campaign", "-q"]) == 0
    spec = seen["spec"]
    assert spec.controllers == {m: m for m in METHODS}
    assert spec.flights == 10_000 and spec.sampling == "sobol"
    assert spec.parameters_tbl == DEFAULT_PARAMETERS and spec.requirements_tbl is None
    assert spec.search["enabled"] and spec.replay["enabled"] and spec.crosscheck["enabled"]
    assert seen["kw"]["workers"] is None and seen["kw"]["scheduler"] is None  # in-process
    assert Path(seen["out"]).parent == Path("runs") and Path(seen["out"]).name.startswith("campaign-")


def test_searches_flown_together_each_get_their_own_data():
    """Several searches share batches; each population is flown with its own search's data (in
    the campaign: its start flight's noise seed), whatever order the threads arrive in."""
    from fcsitl.campaign.search import worst_cases_together

    targets = [np.array([0.9, 0.1]), np.array([0.2, 0.7]), np.array([0.5, 0.5])]
    seen = []

    def fly(ids, pops):
        seen.append(list(ids))
        return [-np.sum((U - targets[i]) ** 2, axis=1) for i, U in zip(ids, pops, strict=True)]

    res = worst_cases_together([lambda v: v] * 3, fly, 2, maxiter=40, population=20, seed=3)
    for r, t in zip(res, targets, strict=True):
        np.testing.assert_allclose(r["x"], t, atol=0.02)
    assert all(ids == sorted(ids) for ids in seen) and max(len(i) for i in seen) == 3  # shared batches


def test_designed_pairs_are_keyed_by_the_design_code(tmp_path, monkeypatch):
    # a campaign flies the pair today's design code makes: its cached pair lives in a folder keyed
    # by the design code's fingerprint (a pair cached by other code is not reused), under the
    # design cache's $FCSITL_CACHE_DIR; with the cache turned off it is designed into the run
    import fcsitl.design.cache as dcache
    from fcsitl.campaign.engine import designed_files

    af = load_airframe()
    monkeypatch.setenv("FCSITL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(dcache, "_fingerprint", "a" * 64)
    first = designed_files("hinf", af, lambda s: None, tmp_path / "run1")
    assert all(p.exists() and p.is_relative_to(tmp_path / "cache") for p in first.values())
    monkeypatch.setattr(dcache, "_fingerprint", "b" * 64)
    second = designed_files("hinf", af, lambda s: None, tmp_path / "run2")
    assert {p.parent for p in second.values()} != {p.parent for p in first.values()}
    # one cache layout: the design cache's own designs/<key>/ files, as fcsitl sitl uses them
    assert all(p.parent.parent == tmp_path / "cache" / "designs" for p in [*first.values(), *second.values()])
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == ["designs"]
    monkeypatch.setenv("FCSITL_CACHE_DIR", "")
    off = designed_files("hinf", af, lambda s: None, tmp_path / "run3")
    assert all(p.parent == tmp_path / "run3" / "designed" and p.exists() for p in off.values())
