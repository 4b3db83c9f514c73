#!/usr/bin/env python3
"""Benchmark: ``fcsitl reproduce`` end to end, this checkout against another, back to back.

Runs ``python -m fcsitl reproduce --out DIR -q --json`` once per round for each checkout (the
``--before`` one and this one, alternating, the before one first), each from an empty temporary
folder outside both checkouts, with ``PYTHONPATH`` at the checkout, an empty
``$FCSITL_CACHE_DIR`` and no bytecode written (neither checkout is modified). Prints each run's
wall and CPU time (children included: the worker processes) and the machine load, and the ratio
after / before of the median wall times (issue 13 §4 target: <= 0.25).

It also checks that both runs computed the same numbers: the rows of the JSON (every quantity
of the thesis table) must be equal value by value, to a relative 1e-9 (the upper-lower bound
gaps, ~1e-13, and a pole's real part at ~1e-13 rad/s differ in their last bits between the
code versions, see docs/benchmarks.md; an infinity written as the string "inf" by an older
checkout equals the null a newer one writes for it); the rows that differ are listed, with the
rows only one side has.

This checkout's run also reports its phases (``phases`` in the JSON: the numbers, the figures
after them, the report; per job the design and analysis time and when it was done).

Usage: python tools/bench_reproduce.py --before DIR [--rounds N] [--methods hinf,lsdp,di]
       [--jobs N] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run_reproduce(checkout: Path, extra: list[str]) -> dict:
    """One ``fcsitl reproduce`` of ``checkout`` in a fresh temporary folder; its times and JSON."""
    with tempfile.TemporaryDirectory(prefix="bench-reproduce-") as tmp:
        env = dict(
            os.environ,
            PYTHONPATH=str(checkout),
            PYTHONDONTWRITEBYTECODE="1",
            FCSITL_CACHE_DIR=str(Path(tmp) / "cache"),
        )
        argv = [sys.executable, "-m", "fcsitl", "reproduce", "--out", str(Path(tmp) / "out"), "-q", "--json", *extra]
        load = os.getloadavg()[0]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        r = subprocess.run(argv, cwd=tmp, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"bench_reproduce: {checkout}: exit {r.returncode}\n{r.stderr[-2000:]}")
    out = json.loads(r.stdout)
    return {
        "wall_s": wall,
        "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
        "load_1min": load,
        "rows": out["rows"],
        "figures": len(out.get("figures", [])),
        "phases": out.get("phases"),
    }


def _same(a, b) -> bool:
    infinities = {("inf", None), (None, "inf"), ("-inf", None), (None, "-inf")}
    if (isinstance(a, str) or isinstance(b, str)) and (a, b) in infinities:
        return True  # the same infinity: older checkouts wrote it as the string "inf", newer as null (+ note)
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)) or not isinstance(b, (int, float)):
        return a == b
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


def compare_rows(before: list[dict], after: list[dict]) -> dict:
    """Rows keyed by (method, axis, quantity): those whose 'ours' or status differ, and those one side lacks."""
    kb = {(r["method"], r["axis"], r["quantity"]): r for r in before}
    ka = {(r["method"], r["axis"], r["quantity"]): r for r in after}
    differ = [
        {"row": list(k), "before": kb[k]["ours"], "after": ka[k]["ours"]}
        for k in kb
        if k in ka and (not _same(kb[k]["ours"], ka[k]["ours"]) or kb[k]["status"] != ka[k]["status"])
    ]
    return {
        "compared": len(set(kb) & set(ka)),
        "differ": differ,
        "only_before": [list(k) for k in kb if k not in ka],
        "only_after": [list(k) for k in ka if k not in kb],
    }


def worker_seconds(ph: dict) -> dict:
    """The work the pool did, from a run's phases [s, wall in the workers]: the µ designs apart
    (the longest jobs) and everything else (with the µ designs d_p, d_r and the rest W on two
    workers, the run takes about imports + max(d_p, d_r, (d_p + d_r + W) / 2))."""
    jobs = ph.get("jobs") or {}
    if not jobs or "figures" not in ph:
        return {}
    mu = {k: v["design_s"] for k, v in jobs.items() if k.startswith("mu ")}
    out = {
        "mu_design_s": mu,
        "analyses_s": sum(v.get("analysis_s", 0.0) for v in jobs.values()),
        "other_designs_s": sum(v["design_s"] for k, v in jobs.items() if k not in mu),
        "pairs_s": sum(v["analysis_s"] for v in ph.get("pairs", {}).values()),
        "figures_s": sum(ph["figures"].values()),
    }
    out["other_s"] = out["analyses_s"] + out["other_designs_s"] + out["pairs_s"] + out["figures_s"]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--before", required=True, type=Path, metavar="DIR", help="the checkout to compare with")
    p.add_argument("--rounds", type=int, default=1, help="before/after pairs (default 1); medians reported")
    p.add_argument("--methods", help="passed to reproduce --methods (default: all)")
    p.add_argument("--jobs", type=int, help="passed to reproduce --jobs (default: its own default)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    a = p.parse_args(argv)
    if not (a.before / "fcsitl" / "__init__.py").is_file():
        p.error(f"--before {a.before}: not a checkout (no fcsitl/__init__.py)")
    if a.rounds < 1:
        p.error("--rounds must be at least 1")
    extra = [*(["--methods", a.methods] if a.methods else []), *(["--jobs", str(a.jobs)] if a.jobs else [])]
    runs: dict[str, list[dict]] = {"before": [], "after": []}
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    for i in range(a.rounds):
        for name, checkout in (("before", a.before.resolve()), ("after", ROOT)):
            r = run_reproduce(checkout, extra)
            runs[name].append(r)
            if not a.json:
                print(
                    f"round {i + 1} {name:6s}: wall {r['wall_s']:7.2f} s  CPU {r['cpu_s']:7.2f} s  "
                    f"load {r['load_1min']:.2f}  {len(r['rows'])} rows, {r['figures']} figures",
                    flush=True,
                )
    wall = {k: statistics.median(r["wall_s"] for r in v) for k, v in runs.items()}
    cmp = compare_rows(runs["before"][-1]["rows"], runs["after"][-1]["rows"])
    result = {
        "started": started,
        "finished": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        "command": "python -m fcsitl reproduce --out DIR -q --json" + "".join(f" {x}" for x in extra),
        "before": str(a.before),
        "wall_s": wall,
        "cpu_s": {k: statistics.median(r["cpu_s"] for r in v) for k, v in runs.items()},
        "load_1min": {k: [round(r["load_1min"], 2) for r in v] for k, v in runs.items()},
        "runs": {k: [{x: r[x] for x in ("wall_s", "cpu_s", "load_1min")} for r in v] for k, v in runs.items()},
        "ratio_after_before": wall["after"] / wall["before"],
        "rows": cmp,
        "after_phases": runs["after"][-1]["phases"],
        "after_worker_seconds": worker_seconds(runs["after"][-1]["phases"] or {}),
    }
    if a.json:
        print(json.dumps(result, indent=1))
    else:
        print(
            f"median wall: before {wall['before']:.2f} s, after {wall['after']:.2f} s, "
            f"ratio after/before {result['ratio_after_before']:.3f} (target <= 0.25)"
        )
        print(
            f"rows: {cmp['compared']} compared, {len(cmp['differ'])} differ, "
            f"{len(cmp['only_before'])} only before, {len(cmp['only_after'])} only after"
        )
        for d in cmp["differ"]:
            print(f"  differs: {' / '.join(d['row'])}: {d['before']!r} -> {d['after']!r}")
        ph = result["after_phases"] or {}
        if ph:
            print(
                f"after phases: numbers {ph['numbers_s']:.2f} s, figures after them {ph['figures_after_numbers_s']:.2f} s, "
                f"report {ph['report_s']:.2f} s (in-command total {ph['total_s']:.2f} s)"
            )
            w = worker_seconds(ph)
            if w:
                print(
                    "after worker seconds: µ designs "
                    + ", ".join(f"{k} {v:.2f} s" for k, v in w["mu_design_s"].items())
                    + f"; everything else {w['other_s']:.2f} s (analyses {w['analyses_s']:.2f}, pairs {w['pairs_s']:.2f}, "
                    f"figures {w['figures_s']:.2f}, other designs {w['other_designs_s']:.2f}); imports {ph.get('imports_s', 0):.2f} s"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
