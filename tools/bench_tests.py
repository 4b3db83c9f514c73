#!/usr/bin/env python3
"""Benchmark: how long the test suite takes, before and after, measured in the same session.

Runs, one after the other on the same machine (so the load is shared alike), and prints the wall
time of each with its test counts:

1. ``before``: the full suite of another checkout (``--before DIR``, e.g. a ``git worktree`` of
   the commit to compare with), run as its own configuration says (``python -m pytest -q``),
   with ``PYTHONPATH=DIR``, no bytecode written and no pytest cache (the checkout is not
   modified);
2. ``full``: this checkout's full suite, ``python -m pytest -q`` (as CI runs it);
3. ``fast``: this checkout's quick subset, ``python -m pytest -q -m "not slow"``.

Ratios: ``full / before`` (target <= 0.5) and ``fast / full`` (target <= 0.2). ``--order``
changes the sequence (default ``before,full,fast``); ``--only`` runs a subset (then only the
ratios whose both terms ran are printed). ``--json`` prints one JSON object.

``--modules`` instead checks that the quick subset exercises every module: it runs
``pytest -m "not slow"`` under coverage.py (child processes too: the test workers, the SITL's
plant and firmware processes) and lists every module of ``fcsitl`` and ``firmware_model`` none of
whose functions ran a line (a module without functions counts when it was imported); exit 1 if
any.

Usage: python tools/bench_tests.py --before DIR [--only full,fast] [--json]
       python tools/bench_tests.py --modules [--json]
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run_suite(cwd: Path, extra: list[str], pythonpath: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(pythonpath), PYTHONDONTWRITEBYTECODE="1")
    argv = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *extra]
    t0 = time.perf_counter()
    r = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    tail = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
    counts = {k: int(v) for v, k in re.findall(r"(\d+) (passed|failed|skipped|deselected|errors?)", tail)}
    return {
        "command": " ".join(["python", "-m", "pytest", "-q", *extra]),
        "wall_s": wall,
        "exit": r.returncode,
        "summary": tail,
        "failed_tests": [ln.split(" ", 1)[1] for ln in r.stdout.splitlines() if ln.startswith(("FAILED ", "ERROR "))],
        # what a failure said (pytest's FAILURES section, the last 20 000 characters): a failure
        # seen once in a loaded run is otherwise lost with the run
        "failures_text": _failures_section(r.stdout) if r.returncode else "",
        **counts,
    }


def _failures_section(out: str, limit: int = 20_000) -> str:
    start = out.find("= FAILURES =")
    if start < 0:
        start = out.find("= ERRORS =")
    text = out[max(start, 0) :] if start >= 0 else out
    return text[-limit:]


PACKAGES = ("fcsitl", "firmware_model")


def function_body_lines(path: Path) -> set[int]:
    """Line numbers of the statements inside the module's functions (docstrings left out)."""
    lines: set[int] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant):
                body = body[1:]
            for stmt in body:
                lines.update(range(stmt.lineno, (stmt.end_lineno or stmt.lineno) + 1))
    return lines


def check_modules() -> dict:
    """The quick subset under coverage.py; which modules none of its tests exercised."""
    import coverage

    with tempfile.TemporaryDirectory(prefix="fcsitl-modules-") as tmp:
        rc = Path(tmp) / "coveragerc"
        data = Path(tmp) / ".coverage"
        rc.write_text(
            f"[run]\nsource = {', '.join(PACKAGES)}\nparallel = true\npatch = subprocess\ndata_file = {data}\n"
        )
        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONDONTWRITEBYTECODE="1")
        argv = [sys.executable, "-m", "coverage", "run", f"--rcfile={rc}", "-m", "pytest", "-q"]
        argv += ["-p", "no:cacheprovider", "-m", "not slow"]
        t0 = time.perf_counter()
        r = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        cov = coverage.Coverage(data_file=str(data), config_file=str(rc))
        cov.combine(data_paths=[tmp], keep=False, strict=False)
        cov.load()
        measured = cov.get_data()
        executed = {Path(f).resolve(): set(measured.lines(f) or ()) for f in measured.measured_files()}
    modules = sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))
    missing, imported_only = [], []
    for path in modules:
        ran = executed.get(path.resolve(), set())
        body = function_body_lines(path)
        name = str(path.relative_to(ROOT))
        if not ran:
            missing.append(name)
        elif body and not (ran & body):
            imported_only.append(name)
    tail = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
    return {
        "command": " ".join(["coverage run -m pytest -q -m 'not slow'"]),
        "wall_s_under_coverage": wall,
        "exit": r.returncode,
        "summary": tail,
        "failed_tests": [ln.split(" ", 1)[1] for ln in r.stdout.splitlines() if ln.startswith(("FAILED ", "ERROR "))],
        "modules": len(modules),
        "never_imported": missing,
        "imported_only": imported_only,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", type=Path, help="checkout to compare with (its own tests and code)")
    ap.add_argument("--order", default="before,full,fast", help="sequence of the runs (default before,full,fast)")
    ap.add_argument("--only", default=None, help="comma-separated subset of before,full,fast")
    ap.add_argument("--modules", action="store_true", help="check that 'not slow' exercises every module")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.modules:
        m = check_modules()
        if a.json:
            print(json.dumps(m, indent=1))
        else:
            print(f"not slow under coverage: {m['wall_s_under_coverage']:.1f} s  {m['summary']}")
            for name in m["failed_tests"]:
                print(f"  failed: {name}")
            bad = m["never_imported"] + m["imported_only"]
            print(f"{m['modules'] - len(bad)} of {m['modules']} modules exercised")
            for name in m["never_imported"]:
                print(f"  never imported: {name}")
            for name in m["imported_only"]:
                print(f"  imported, no function ran: {name}")
        return 1 if (m["never_imported"] or m["imported_only"] or m["exit"] != 0) else 0
    order = [x for x in a.order.split(",") if x]
    if a.only:
        order = [x for x in order if x in a.only.split(",")]
    if "before" in order and a.before is None:
        ap.error("--before DIR is needed for the before run (or --only full,fast)")
    res: dict = {"load_avg_start": os.getloadavg()}
    for name in order:
        if name == "before":
            res[name] = run_suite(a.before, [], a.before.resolve())
        elif name == "full":
            res[name] = run_suite(ROOT, [], ROOT)
        elif name == "fast":
            res[name] = run_suite(ROOT, ["-m", "not slow"], ROOT)
        print(f"{name:7s} {res[name]['wall_s']:8.1f} s  {res[name]['summary']}", file=sys.stderr, flush=True)
    res["load_avg_end"] = os.getloadavg()
    if "before" in res and "full" in res:
        res["full_over_before"] = res["full"]["wall_s"] / res["before"]["wall_s"]
    if "full" in res and "fast" in res:
        res["fast_over_full"] = res["fast"]["wall_s"] / res["full"]["wall_s"]
    if a.json:
        print(json.dumps(res, indent=1))
        return 0
    for k, target in (("full_over_before", 0.5), ("fast_over_full", 0.2)):
        if k in res:
            print(f"{k}: {res[k]:.3f} (target <= {target}): {'met' if res[k] <= target else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
