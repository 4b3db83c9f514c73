"""`fcsitl reproduce`: every thesis number has a row, and every difference is explained."""

import pytest

from fcsitl.reproduce import NOTES, markdown, reproduce


@pytest.fixture(scope="module")
def rep():
    return reproduce(methods=("hinf", "lsdp", "di"), robust=True)


def _row(rep, method, axis, quantity):
    rows = [r for r in rep["rows"] if (r["method"], r["axis"], r["quantity"]) == (method, axis, quantity)]
    assert len(rows) == 1, (method, axis, quantity)
    return rows[0]


@pytest.mark.slow
@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_numbers_within_tolerance_match(rep, axis):
    assert _row(rep, "hinf", axis, "NP peak")["status"] == "match"
    assert _row(rep, "lsdp", axis, "emax")["status"] == "match"
    assert _row(rep, "di", axis, "attitude settling (2 %) [s]")["status"] == "match"
    assert _row(rep, "di", axis, "attitude overshoot [%]")["status"] == "match"
    for m in ("hinf", "lsdp"):
        coeff = [
            r
            for r in rep["rows"]
            if r["method"] == m and r["axis"] == axis and r["quantity"].startswith("controller coefficients")
        ]
        assert coeff and coeff[0]["status"] == "match"


@pytest.mark.slow
def test_every_difference_is_explained(rep):
    differs = [r for r in rep["rows"] if r["status"] == "differs"]
    assert differs, "the table is expected to show the thesis's known differences (RS µ, H∞ family)"
    for r in differs:
        assert r["note"] in NOTES, r


@pytest.mark.slow
def test_rs_rows_carry_evidence(rep):
    r = _row(rep, "hinf", "pitch", "RS µ peak")
    # thesis 0.6586; ours is the exact (refined) peak, higher, with its destabilizing δ and pole
    assert r["thesis"] == 0.6586 and r["ours"] > r["thesis"]
    assert "destabilizing" in r["evidence"] and "closed-loop pole" in r["evidence"]


@pytest.mark.slow
def test_markdown_has_every_row_and_note(rep):
    md = markdown(rep)
    assert md.count("\n| hinf |") + md.count("\n| lsdp |") + md.count("\n| di |") == len(rep["rows"])
    for key in NOTES:
        assert f"### {key}" in md


@pytest.mark.slow
def test_worker_processes_give_the_same_rows(rep):
    # reproduce(jobs=2) runs the method x axis jobs in worker processes: same rows, same order
    par = reproduce(methods=("hinf", "lsdp", "di"), robust=True, jobs=2)
    assert [(r["method"], r["axis"], r["quantity"]) for r in par["rows"]] == [
        (r["method"], r["axis"], r["quantity"]) for r in rep["rows"]
    ]
    for a, b in zip(par["rows"], rep["rows"], strict=True):
        assert a["status"] == b["status"]
        if isinstance(a["ours"], float):
            assert a["ours"] == pytest.approx(b["ours"], rel=1e-12, abs=1e-15)
        else:
            assert a["ours"] == b["ours"]
    assert set(par["results"]) == set(rep["results"])


@pytest.mark.slow
def test_cli_reproduce_with_workers(tmp_path, capsys):
    from fcsitl.cli.main import main

    assert main(["reproduce", "--methods", "di", "--jobs", "2", "--out", str(tmp_path), "-q"]) == 0
    assert (tmp_path / "thesis-comparison.md").exists()
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == [
        "di_pair_disk_margins.png",  # the coupled-rotor section's figures of the DI pair (docs/plant.md)
        "di_pair_steps_coupling.png",
        "di_pitch_step.png",
        "di_roll_step.png",
    ]
    assert main(["reproduce", "--methods", "di", "--jobs", "0", "--out", str(tmp_path), "-q"]) == 2  # user mistake
    assert "--jobs must be at least 1" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_json_reports_the_phases(tmp_path, capsys):
    import json

    from fcsitl.cli.main import main

    # --jobs 1: the same task graph in this process (figures drawn as soon as their numbers are in)
    assert main(["reproduce", "--methods", "di", "--jobs", "1", "--out", str(tmp_path), "-q", "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    # a Python warning is one 'warning:' line without a source path (DI's model raises one)
    assert "Warning:" not in cap.err and ".py:" not in cap.err
    assert any(line.startswith("warning: ") for line in cap.err.splitlines())
    ph = out["phases"]
    assert len(out["figures"]) == 4 and ph["workers"] == 1 and ph["imports_s"] >= 0
    assert set(ph["jobs"]) == {"di pitch", "di roll"} and set(ph["pairs"]) == {"di"}
    assert set(ph["figures"]) == {"di pitch", "di roll", "di pair"} and all(v > 0 for v in ph["figures"].values())
    for job in ph["jobs"].values():
        assert job["design_s"] >= 0 and job["analysis_s"] > 0 and 0 < job["done_s"] <= ph["numbers_s"]
    # the pair waits for both axes' jobs
    assert ph["pairs"]["di"]["done_s"] >= max(j["done_s"] for j in ph["jobs"].values())
    assert ph["pairs"]["di"]["analysis_s"] > 0
    parts = ph["numbers_s"] + ph["figures_after_numbers_s"] + ph["report_s"]
    assert parts == pytest.approx(ph["total_s"], abs=1e-6) and out["wall_seconds"] == ph["total_s"]
    assert main(["reproduce", "--methods", "di", "--no-plots", "--out", str(tmp_path / "np"), "-q", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["figures"] == [] and out["phases"]["figures"] == {}
