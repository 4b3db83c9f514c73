"""The design-side CLI as a user runs it: JSON contract, errors without tracebacks."""

import json
import subprocess
import sys

import pytest

import firmware_model.coeffs as schema


def fcsitl(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "fcsitl", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.mark.slow
def test_design_json_contract(tmp_path):
    out = tmp_path / "h.json"
    r = fcsitl("design", "--method", "hinf", "--axis", "roll", "-o", str(out), "--json")
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    for key in ("method", "axis", "file", "gamma", "emax", "np_peak", "step"):
        assert key in j
    assert j["method"] == "hinf" and j["axis"] == "roll" and j["file"] == str(out)
    assert j["gamma"] == pytest.approx(1 + 9 / 2**14)
    assert j["np_peak"] == pytest.approx(0.9697, rel=0.01)  # thesis NP peak, 1 %
    assert set(j["step"]) >= {"overshoot_pct", "settling_time_s"}
    assert len(j["gamma_iterations"]) == 15
    schema.load(out)
    assert "γ = 10.00000" in r.stderr  # progress on stderr


@pytest.mark.slow
def test_design_lsdp_emax_json(tmp_path):
    r = fcsitl("design", "--method", "lsdp", "--axis", "pitch", "-o", str(tmp_path / "l.json"), "--json", "-q")
    j = json.loads(r.stdout)
    assert j["emax"] == pytest.approx(0.38435, rel=0.01)  # thesis emax, 1 %
    assert r.stderr == ""


@pytest.mark.slow
def test_analyze_json(tmp_path):
    f = tmp_path / "d.json"
    assert fcsitl("design", "--method", "di", "--axis", "pitch", "-o", str(f), "-q", "--no-analysis").returncode == 0
    r = fcsitl("analyze", str(f), "--json", "--plots", str(tmp_path / "p"), "-q")
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["method"] == "di" and j["step"]["settling_time_s"] <= 0.2
    assert all((tmp_path / "p").joinpath(p.split("/")[-1]).exists() for p in j["plots"])


@pytest.mark.parametrize(
    "args,needle",
    [
        (("design", "--method", "hinf", "--axis", "pitch", "--gamma", "0.5"), "below the optimal"),
        (("design", "--method", "hinf", "--axis", "pitch", "--airframe", "nope.toml"), "neither a shipped airframe"),
        (("analyze", "missing.json"), "cannot read"),
        (("design", "--method", "lsdp", "--axis", "pitch", "--gamma", "2"), "--gamma applies"),
        (("design", "--method", "hinf", "--axis", "pitch", "--thorough"), "--thorough apply to --method mu only"),
    ],
)
@pytest.mark.slow
def test_user_errors_are_one_line(tmp_path, args, needle):
    r = fcsitl(*args, cwd=tmp_path)
    assert r.returncode == 2
    assert needle in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.slow
def test_analyze_refuses_tampered_file(tmp_path):
    f = tmp_path / "h.json"
    assert fcsitl("design", "--method", "hinf", "--axis", "pitch", "-o", str(f), "-q", "--no-analysis").returncode == 0
    d = json.loads(f.read_text())
    d["discrete"]["D"][0][0] += 1.0
    f.write_text(json.dumps(d))
    r = fcsitl("analyze", str(f))
    assert r.returncode == 2 and "sha256 mismatch" in r.stderr and "Traceback" not in r.stderr


def test_help_teaches():
    r = fcsitl("design", "--help")
    assert r.returncode == 0 and "examples:" in r.stdout and "--gamma" in r.stdout


@pytest.mark.parametrize("command", ["design", "analyze", "reproduce", "reduce", "export"])
def test_every_command_help_has_examples_and_json(command):
    from fcsitl.cli.main import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    text = sub.format_help()
    assert "examples:" in text and "--json" in text


@pytest.mark.slow
def test_hinf_text_output_shows_the_gamma_iteration_once(tmp_path):
    r = fcsitl("design", "--method", "hinf", "--axis", "roll", "-o", str(tmp_path / "h.json"), "--no-analysis")
    assert r.returncode == 0, r.stderr
    assert "γ = " not in r.stderr  # no per-step progress lines ...
    rows = [ln for ln in r.stdout.splitlines() if ln.rstrip().endswith((" P", " F"))]
    assert len(rows) == 15  # ... the table on stdout has the 15 steps, once


@pytest.mark.slow
def test_design_warning_is_one_line_without_a_source_path(tmp_path):
    # at 40 Hz the LSDP pitch controller's fastest pole (159 rad/s) lies beyond Nyquist (126 rad/s)
    out = tmp_path / "l.json"
    r = fcsitl("design", "--method", "lsdp", "--axis", "pitch", "--rate", "40", "--fast", "keep", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert "UserWarning" not in r.stderr and ".py:" not in r.stderr
    warned = [ln for ln in r.stdout.splitlines() if "beyond the Nyquist frequency" in ln]
    assert len(warned) == 1 and warned[0].strip().startswith("warning: kept 1 pole(s)")
    j = json.loads(
        fcsitl(
            "design",
            "--method",
            "lsdp",
            "--axis",
            "pitch",
            "--rate",
            "40",
            "--fast",
            "keep",
            "-o",
            str(out),
            "--json",
            "-q",
        ).stdout
    )
    assert len([w for w in j["warnings"] if "beyond the Nyquist" in w]) == 1


def test_mu_progress_names_the_polish_in_words(monkeypatch):
    from fcsitl.design import musyn, pipeline

    class Stop(Exception):
        pass

    def stop(*a, **k):
        raise Stop

    monkeypatch.setattr(musyn, "dk_iteration", stop)
    said = []
    with pytest.raises(Stop):
        pipeline.design("mu", "pitch", progress=said.append)
    assert said == ["pitch: µ-synthesis by D-K iteration, then the µ-K polish"]
    said.clear()
    with pytest.raises(Stop):
        pipeline.design("mu", "pitch", mu_options={"polish": False, "mode": "mixed"}, progress=said.append)
    assert said == ["pitch: µ-synthesis by D-K iteration, mode mixed"]


def test_mu_profiles_reach_the_d_k_iteration_and_an_explicit_max_iter_wins(monkeypatch, tmp_path):
    """``design --method mu`` runs the D-K iteration with the quick profile (musyn.QUICK; the
    synthesis itself: tests/test_musyn_default.py), ``--thorough`` with DKOptions's own defaults,
    ``--no-polish`` D-K alone with its defaults; ``--max-iter`` replaces the profile's."""
    from fcsitl.cli.main import main
    from fcsitl.design import musyn

    class Stop(Exception):
        pass

    seen = []

    def stop(P, **opts):
        seen.append({k: v for k, v in opts.items() if k != "progress"})
        raise Stop

    monkeypatch.setattr(musyn, "dk_iteration", stop)
    for extra in ([], ["--max-iter", "5"], ["--thorough"], ["--no-polish"]):
        with pytest.raises(Stop):
            main(["design", "--method", "mu", "--axis", "roll", "-q", "-o", str(tmp_path / "m.json"), *extra])
    assert seen[0] == {"polish": True, **musyn.QUICK}
    assert seen[1] == {"polish": True, **musyn.QUICK, "max_iter": 5}
    assert seen[2] == {"polish": True}
    assert seen[3] == {"polish": False}
