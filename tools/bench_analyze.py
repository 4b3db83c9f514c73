#!/usr/bin/env python
"""Benchmark: one rate controller's full ``fcsitl analyze`` against a plain AB13MD loop.

For each shipped rate controller (``fcsitl design`` defaults of H∞, LSDP and µ; written once
as coefficient files into ``--cache`` and reused, so "before" and "after" runs analyze the
same files), in one process and alternating round by round so that machine load hits both:

* ``analyze``: what ``fcsitl analyze FILE`` computes (the file loaded as the CLI loads it,
  then :func:`fcsitl.analysis.summary.analyze_controller`: NP with its refined peak, the step,
  the perturbed family, the disturbance step, RS exact and refined, RP bounds with the refined
  peak and the verified destabilizing perturbation), imports excluded (one warm-up call first);
* ``baseline``: the plain loop of ``tools/bench_mu.py``: on the same 400-point grid
  (1e-3 … 1e4 rad/s) and the same closed loop M(jω), one ``slycot.ab13md`` call per frequency
  for the RS structure (M11, real δm, δc, δk) and one for the RP structure (the 1×2
  performance block padded to 2×2): 2 × 400 mixed-µ calls, upper bounds only, no refinement, no
  lower bound. M(jω) is computed before the clock starts. The RP calls alone are also timed
  (``rp_only``): the analysis itself must make those 400 calls (its RP upper curve is AB13MD's
  on the grid), so ``analyze / rp_only`` shows what the rest costs.

Prints the median times over ``--rounds`` and their ratios (target, issue 13:
``analyze / baseline`` ≤ 1; that ratio was ~1.8 when the issue was filed).

usage: python tools/bench_analyze.py [--methods hinf,lsdp,mu] [--axes pitch,roll] [--rounds 5]
       [--cache DIR] [--json]
"""

from __future__ import annotations

import fcsitl  # noqa: F401  (first: one BLAS thread, as the fcsitl command line; see fcsitl/__init__.py)

# isort: split

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import slycot

import firmware_model.coeffs as schema
from fcsitl.analysis.mu import frequency_response
from fcsitl.analysis.robstab import default_omega
from fcsitl.analysis.summary import analyze_controller
from fcsitl.cli.analyze import airframe_of, controller_of
from fcsitl.design.cache import default_coefficient_files
from fcsitl.models.generalized import close_loop, generalized_plant

NB_RS = IT_RS = np.array([1, 1, 1])
NB_RP = IT_RP = np.array([1, 1, 1, 2])


def rp_loop(Mf: np.ndarray) -> float:
    """One AB13MD call per frequency on the padded 5×5 RP matrix; returns the grid maximum."""
    pad = np.zeros((Mf.shape[1], 1))
    best = 0.0
    for z in Mf:
        best = max(best, slycot.ab13md(np.hstack([z, pad]), NB_RP, IT_RP)[0])
    return best


def baseline_loop(Mf: np.ndarray) -> float:
    """RS (3×3 real) and RP AB13MD calls at every frequency (tools/bench_mu.py's baseline)."""
    for z in Mf:
        slycot.ab13md(np.ascontiguousarray(z[:3, :3]), NB_RS, IT_RS)
    return rp_loop(Mf)


def timed(fn):
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t, time.process_time() - c, out


def bench_file(path: Path, rounds: int) -> dict:
    c = schema.load(path)
    af = airframe_of(c, None)
    axis = af.axis(c.axis)
    K = controller_of(c)
    M = close_loop(generalized_plant(axis), K)
    Mf = frequency_response(M, default_omega(400))
    res = analyze_controller(axis, K, c.method)  # warm-up: imports, caches
    base_w, base_c, an_w, an_c, rp_w = [], [], [], [], []
    grid_peak = 0.0
    for _ in range(rounds):
        w, cpu, grid_peak = timed(lambda: baseline_loop(Mf))
        base_w.append(w)
        base_c.append(cpu)
        rp_w.append(timed(lambda: rp_loop(Mf))[0])
        w, cpu, res = timed(lambda: analyze_controller(axis, K, c.method))
        an_w.append(w)
        an_c.append(cpu)
    rs, rp = res["rs"], res["rp"]
    bw, aw = statistics.median(base_w), statistics.median(an_w)
    bc, ac = statistics.median(base_c), statistics.median(an_c)
    return {
        "file": path.name,
        "method": c.method,
        "axis": c.axis,
        "order": c.order,
        "baseline_s": bw,
        "analyze_s": aw,
        "ratio": aw / bw,
        "rp_only_s": statistics.median(rp_w),
        "ratio_rp_only": aw / statistics.median(rp_w),
        "baseline_cpu_s": bc,
        "analyze_cpu_s": ac,
        "ratio_cpu": ac / bc,
        "baseline_grid_rp_peak": float(grid_peak),
        "np_peak": res["np_peak"]["peak"],
        "rs_mu": rs["upper"],
        "rs_frequency_rad_s": rs["peak_frequency_rad_s"],
        "rp_upper": rp["upper"],
        "rp_lower": rp["lower"],
        "rp_frequency_rad_s": rp["peak_frequency_rad_s"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", default="hinf,lsdp,mu", help="comma-separated rate-controller methods")
    ap.add_argument("--axes", default="pitch,roll", help="comma-separated axes")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds per controller (median)")
    ap.add_argument(
        "--cache",
        default=str(Path(tempfile.gettempdir()) / "fcsitl-bench-analyze"),
        help="folder of the designed coefficient files (reused when valid)",
    )
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    a = ap.parse_args(argv)
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    axes = [x.strip() for x in a.axes.split(",") if x.strip()]
    bad = [m for m in methods if m not in ("hinf", "lsdp", "mu")]
    if bad:
        print(f"bench_analyze: --methods: rate controllers only (hinf, lsdp, mu), got {bad}", file=sys.stderr)
        return 2
    if not a.json:
        print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, {a.rounds} alternating rounds, medians")
    rows = []
    for m in methods:
        files = default_coefficient_files(a.cache, method=m)
        for ax in axes:
            rows.append(bench_file(files[ax], a.rounds))
            r = rows[-1]
            if not a.json:
                print(
                    f"{r['method']:5s} {r['axis']:5s} order {r['order']:2d}:  analyze {r['analyze_s']:6.3f} s   "
                    f"baseline 2x400 ab13md {r['baseline_s']:6.3f} s   ratio {r['ratio']:5.2f} "
                    f"(cpu {r['ratio_cpu']:5.2f}; to the 400 RP calls alone {r['rp_only_s']:.3f} s: "
                    f"{r['ratio_rp_only']:.2f})\n      RS µ {r['rs_mu']:.5f}  RP µ [{r['rp_lower']:.5f}, "
                    f"{r['rp_upper']:.5f}] at {r['rp_frequency_rad_s']:.5g} rad/s (grid {r['baseline_grid_rp_peak']:.5f})",
                    flush=True,
                )
    worst = max(r["ratio"] for r in rows)
    if a.json:
        print(json.dumps({"rounds": a.rounds, "rows": rows, "worst_ratio": worst}, indent=2))
    else:
        print(f"worst ratio analyze / baseline: {worst:.2f}  (target <= 1: {'met' if worst <= 1 else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
