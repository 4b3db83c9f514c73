"""The run folder of ``fcsitl sitl``: locked, written atomically, a full disk is one line per file.

A full disk is simulated with RLIMIT_FSIZE on ``fcsitl sitl`` (inherited by both children): a
write beyond the limit fails with EFBIG ("File too large"), as a full disk fails with ENOSPC;
Python ignores SIGXFSZ, so the error reaches the writer.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time

import pytest
from sitl_helpers import assert_no_orphans, sitl

from fcsitl.plant import protocol
from fcsitl.sitl.exitcodes import EXIT_OK, EXIT_RUN_FAILED, EXIT_USAGE

SCN = """
[scenario]
name = "files"
duration_s = {dur}
[[events]]
time_s = 0.3
axis = "both"
kind = "step"
amplitude = 0.1
[[events]]
time_s = 0.8
axis = "both"
kind = "step"
amplitude = -0.1
"""


@pytest.fixture(scope="module")
def coeffs(tmp_path_factory):
    from fcsitl.design.cache import default_coefficient_files

    files = default_coefficient_files(tmp_path_factory.mktemp("coeffs"))
    return f"{files['pitch']},{files['roll']}"


def scenario(tmp_path, dur=2.0):
    p = tmp_path / "s.toml"
    p.write_text(SCN.format(dur=dur))
    return p


def quiet_sitl_argv(tmp_path, coeffs, out, figures):
    """``python -m fcsitl sitl --quiet`` of the short scenario into ``out``."""
    argv = [
        sys.executable,
        "-m",
        "fcsitl",
        "sitl",
        "--quiet",
        "--coeffs",
        coeffs,
        "--scenario",
        str(scenario(tmp_path)),
    ]
    return argv + ["--out", str(out), "--figures", figures]


def run_limited(argv, limit_bytes, timeout=180):
    """Run ``argv`` (and its children) under a file-size limit of ``limit_bytes``.

    They read the run's bytecode cache (conftest ``bytecode_cache``) but write nothing into it: a
    bytecode file cut short at the limit (a short write, not an error) would be renamed into place
    and break every later process that imports that module."""

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, preexec_fn=limit, env=env)


@pytest.mark.slow
def test_a_full_disk_is_one_line_per_file_and_the_complete_files_stay(tmp_path, coeffs):
    out = tmp_path / "run"
    argv = quiet_sitl_argv(tmp_path, coeffs, out, "wait")
    # 60 KB: summary.json, the stats files and gcs.tlog fit; hil.tlog (~210 KB) and plant.csv (~185 KB) do not
    r = run_limited(argv, 60_000)
    assert r.returncode == EXIT_RUN_FAILED, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert "plant: cannot write hil.tlog: File too large; the flight goes on" in lines
    assert "plant: cannot write plant.csv: File too large" in lines
    assert lines[-1].startswith("fcsitl sitl: error: ") and "hil.tlog (File too large)" in lines[-1]
    assert "plant.csv (File too large)" in lines[-1]
    assert len(lines) == 3, lines  # one line per file, and the verdict's
    names = {p.name for p in out.iterdir()}
    assert not any(n.endswith(protocol.TMP_SUFFIX) for n in names), names  # nothing partial left
    assert protocol.HIL_TLOG not in names and protocol.PLANT_CSV not in names
    s = json.loads((out / protocol.SUMMARY).read_text())
    assert not s["ok"] and s["exit_code"] == EXIT_RUN_FAILED
    assert set(s["incomplete"]) >= {protocol.HIL_TLOG, protocol.PLANT_CSV}
    assert {"plant_stats", "firmware_stats", "gcs_tlog"} <= set(s["files"])
    for f in s["files"].values():
        assert (out / f.rsplit("/", 1)[-1]).exists()
    pstats = json.loads((out / protocol.PLANT_STATS).read_text())
    assert pstats["file_errors"] == {"hil.tlog": "File too large", "plant.csv": "File too large"}
    assert pstats["cycles"] == 800  # the flight itself went on to its end
    assert s["figures"]["state"] == "skipped"
    assert_no_orphans(s)


@pytest.mark.slow
def test_summary_that_does_not_fit_is_one_line(tmp_path, coeffs):
    out = tmp_path / "run"
    argv = quiet_sitl_argv(tmp_path, coeffs, out, "none")
    r = run_limited(argv, 2_500)  # the final summary.json (~7 KB) does not fit
    assert r.returncode == EXIT_RUN_FAILED and "Traceback" not in r.stderr, r.stderr
    assert f"fcsitl sitl: cannot write {out / protocol.SUMMARY}: File too large" in r.stderr.splitlines()
    names = {p.name for p in out.iterdir()}
    assert not any(n.endswith(protocol.TMP_SUFFIX) for n in names), names
    # what was complete stays: the first summary.json (state "running"), written before the flight
    if protocol.SUMMARY in names:
        assert json.loads((out / protocol.SUMMARY).read_text())["state"] == "running"


@pytest.mark.slow
def test_a_second_run_with_the_same_out_is_refused_before_it_starts_anything(tmp_path, coeffs):
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "fcsitl", "sitl", "--coeffs", coeffs, "--scenario", str(scenario(tmp_path, 60.0))]
    argv += ["--out", str(out), "--json", "--figures", "none"]
    first = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in first.stderr:
            if "armed; flying" in line:
                break
        before = {p.name for p in out.iterdir()}
        code, s, err = sitl("--coeffs", coeffs, "--scenario", scenario(tmp_path, 1.0), "--out", out)
        assert code == EXIT_USAGE and s is None
        (line,) = err.strip().splitlines()
        assert line.startswith(f"fcsitl sitl: error: --out {out}: another fcsitl sitl run (pid {first.pid})")
        stdout, _ = first.communicate(timeout=300)
        after = {p.name for p in out.iterdir()}
        # nothing of the first run's was removed (its temporary files got their final names)
        assert {n.removesuffix(protocol.TMP_SUFFIX) for n in before} <= after
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    s1 = json.loads(stdout)
    assert first.returncode == EXIT_OK and s1["ok"], s1["error"]
    assert_no_orphans(s1)


@pytest.mark.slow
def test_a_later_run_in_the_same_folder_leaves_no_file_of_the_earlier_one(tmp_path, coeffs):
    out = tmp_path / "run"
    code, s, err = sitl("--coeffs", coeffs, "--scenario", scenario(tmp_path, 1.0), "--out", out, "--figures", "wait")
    assert code == EXIT_OK and (out / protocol.RESPONSE_PNG).exists(), err
    (out / protocol.tmp_path(protocol.HIL_TLOG)).write_bytes(b"partial")  # as if a writer had died
    # a finished run is there: refused in one line, nothing touched, unless --force
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    code, s, err = sitl("--coeffs", coeffs, "--scenario", scenario(tmp_path, 1.0), "--out", out, "--figures", "none")
    assert code == EXIT_USAGE and s is None
    (line,) = err.strip().splitlines()
    assert line == (
        f"fcsitl sitl: error: --out {out}: a finished run is there (summary.json state 'done'); "
        "choose another --out, or --force to replace it"
    )
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    code, s, err = sitl(
        "--coeffs", coeffs, "--scenario", scenario(tmp_path, 1.0), "--out", out, "--figures", "none", "--force"
    )
    assert code == EXIT_OK, err
    names = {p.name for p in out.iterdir()}
    assert protocol.RESPONSE_PNG not in names and protocol.tmp_path(protocol.HIL_TLOG) not in names
    assert "response_png" not in s["files"]


@pytest.mark.slow
def test_figures_in_the_background_are_added_to_the_summary_when_complete(tmp_path, coeffs):
    out = tmp_path / "run"
    code, s, err = sitl(
        "--coeffs", coeffs, "--scenario", scenario(tmp_path, 1.0), "--out", out, "--figures", "background"
    )
    assert code == EXIT_OK, err
    assert s["figures"]["state"] == "pending" and "response_png" not in s["files"]  # the result came first
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        d = json.loads((out / protocol.SUMMARY).read_text())
        if d["figures"]["state"] != "pending":
            break
        time.sleep(0.2)
    assert d["figures"] == {"state": "done", "files": [protocol.RESPONSE_PNG, protocol.ACTUATORS_PNG]}
    assert d["run"]["phases"]["figures"] > 0 and d["ok"] == s["ok"]
    for key in ("response_png", "actuators_png"):
        b = open(d["files"][key], "rb").read()
        assert b[:8] == b"\x89PNG\r\n\x1a\n" and b.endswith(b"IEND\xaeB`\x82")
