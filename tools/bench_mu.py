#!/usr/bin/env python
"""Benchmark: µ analysis of one controller vs a plain loop of AB13MD calls; D-K of one axis.

Prints, for the thesis's H∞ controller (SB10FD central controller at γ = 1) of an axis:

* ``baseline``: a plain loop of slycot ``ab13md`` calls on the same grid (RS structure on M11 and
  RP structure on the padded M, 2 × n_freq calls), frequency response included;
* ``robust_analysis``: NP + RS (exact, refined) + RP (AB13MD upper, power-iteration lower on the
  grid, peak refinement to 1e-5 and the worst-case-gain polish at the peak);
* their ratio (both measured in this process, best of ``--repeat``), and
* optionally (``--dk``) the time of ``dk_iteration`` for the axis (alone: what ``--no-polish``
  runs), and with ``--polish`` of what ``fcsitl design --method mu`` runs (its quick profile,
  ``musyn.design_options()``: D-K + µ-K polish; ``--thorough`` for the longer one), against one ``control.hinfsyn``
  on the augmented plant in the same process (median of 5 calls before and 5 after the
  synthesis, wall and CPU time). Two baselines are printed: ``hinfsyn`` on the performance
  plant (d → e_p, e_u; the ~230x of issue 13 and ``tools/bench_design.py``) and on the full
  generalized plant with the uncertainty channels (what D-K scales). The target is judged on
  the first, the smaller (stricter) baseline.

Targets: analysis of one controller < 2 s; D-K of one axis < 60 s; issue 23: D-K + polish
(``fcsitl design --method mu``) ≤ 60 × one ``control.hinfsyn``, ``--thorough`` ≤ 300 ×, each with
the same RP µ (to 1e-6) and controller order as before.

usage: python tools/bench_mu.py [--axis pitch] [--n-freq 400] [--repeat 3] [--dk [--polish [--thorough]]]
"""

from __future__ import annotations

import fcsitl  # noqa: F401  (first: one BLAS thread, as the fcsitl command line; see fcsitl/__init__.py)

# isort: split

import argparse
import os
import statistics
import time

import control as ct
import numpy as np
import slycot

from fcsitl.airframe import load_airframe
from fcsitl.analysis.mu import frequency_response
from fcsitl.analysis.robstab import default_omega
from fcsitl.analysis.robust import robust_analysis
from fcsitl.models.generalized import close_loop, generalized_plant, performance_plant


def hinf_controller(axis):
    P = generalized_plant(axis)
    Pp = P[[3, 4, 5], [3, 4]]
    Ak, Bk, Ck, Dk, _ = slycot.sb10fd(Pp.nstates, 2, 3, 1, 1, 1.0, Pp.A, Pp.B, Pp.C, Pp.D)
    return ct.ss(Ak, Bk, Ck, Dk)


def baseline(M, omega):
    Mf = frequency_response(M, omega)
    rs = np.empty(len(omega))
    rp = np.empty(len(omega))
    nb_rs, it_rs = np.array([1, 1, 1]), np.array([1, 1, 1])
    nb_rp, it_rp = np.array([1, 1, 1, 2]), np.array([1, 1, 1, 2])
    for k, z in enumerate(Mf):
        rs[k] = slycot.ab13md(np.ascontiguousarray(z[:3, :3]), nb_rs, it_rs)[0]
        rp[k] = slycot.ab13md(np.hstack([z, np.zeros((5, 1))]), nb_rp, it_rp)[0]
    return rs.max(), rp.max()


def hinfsyn_times(P, n=5):
    """Wall and CPU time of ``n`` calls of ``control.hinfsyn(P, 1, 1)``."""
    wall, cpu = [], []
    for _ in range(n):
        t, c = time.perf_counter(), time.process_time()
        ct.hinfsyn(P, 1, 1)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return wall, cpu


def best_of(fn, repeat):
    ts, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--axis", default="pitch", choices=("pitch", "roll"))
    ap.add_argument("--n-freq", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dk", action="store_true", help="also time dk_iteration for the axis")
    ap.add_argument(
        "--polish",
        action="store_true",
        help="with --dk: D-K + polish with the options of `fcsitl design --method mu` (musyn.design_options())",
    )
    ap.add_argument(
        "--thorough",
        action="store_true",
        help="with --dk --polish: the longer profile, what `fcsitl design --method mu --thorough` runs",
    )
    a = ap.parse_args(argv)
    axis = load_airframe().axis(a.axis)
    K = hinf_controller(axis)
    M = close_loop(generalized_plant(axis), K)
    omega = default_omega(a.n_freq)
    robust_analysis(axis, K, n_freq=a.n_freq)  # warm-up (imports, caches)
    tb, (rs_b, rp_b) = best_of(lambda: baseline(M, omega), a.repeat)
    ta, res = best_of(lambda: robust_analysis(axis, K, n_freq=a.n_freq), a.repeat)
    print(
        f"axis {a.axis}, H∞ controller (γ = 1), {a.n_freq} frequencies 1e-3..1e4 rad/s, best of {a.repeat}; "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
    )
    print(f"  baseline  2x{a.n_freq} plain ab13md calls:  {tb:7.3f} s   RS peak {rs_b:.4f}  RP peak {rp_b:.4f} (grid)")
    print(
        f"  robust_analysis (NP+RS+RP, refined):  {ta:7.3f} s   RS µ {res['rs']['upper']:.4f} (exact)  "
        f"RP µ {res['rp']['upper']:.4f} [{res['rp']['lower']:.4f}] at {res['rp']['peak_frequency_rad_s']:.5g} rad/s"
    )
    print(
        f"  ratio robust_analysis / baseline = {ta / tb:.3f}   (target: analysis < 2 s: "
        f"{'met' if ta < 2 else 'NOT met'})"
    )
    if a.dk:
        from fcsitl.design.musyn import design_options, dk_iteration

        P = generalized_plant(axis)
        Pp = performance_plant(P)
        hp_w, hp_c = hinfsyn_times(Pp)
        hf_w, hf_c = hinfsyn_times(P)
        t, c = time.perf_counter(), time.process_time()
        opts = design_options({} if a.polish else {"polish": False}, thorough=a.thorough)
        Kmu, info = dk_iteration(P, **opts)
        tdk, cdk = time.perf_counter() - t, time.process_time() - c
        w2, c2 = hinfsyn_times(Pp)
        hp_w, hp_c = hp_w + w2, hp_c + c2
        w2, c2 = hinfsyn_times(P)
        hf_w, hf_c = hf_w + w2, hf_c + c2
        bp, bpc = statistics.median(hp_w), statistics.median(hp_c)
        bf, bfc = statistics.median(hf_w), statistics.median(hf_c)
        target = 300 if a.thorough else 60  # issue 23 (the quick profile and --thorough)
        it = info["iterations"][info["best_iteration"] - 1]
        print(
            f"  dk_iteration ({info['mode']}{', polish' if a.polish else ''}{', thorough' if a.thorough and a.polish else ''}): {tdk:7.2f} s (cpu {cdk:.2f} s), "
            f"{len(info['iterations'])} iterations ({info['stopped']}), best #{info['best_iteration']}: "
            f"D-K peak µ {it['peak_mu']:.4f} (mixed {it['peak_mu_mixed']:.4f})   "
            f"(target < 60 s: {'met' if tdk < 60 else 'NOT met'}); "
            f"ratio to the baseline loop: {tdk / tb:.1f}"
        )
        print(
            f"  control.hinfsyn, performance plant: {bp * 1e3:.1f} ms (cpu {bpc * 1e3:.1f} ms); "
            f"full generalized plant: {bf * 1e3:.1f} ms (cpu {bfc * 1e3:.1f} ms); medians of {len(hp_w)}"
        )
        print(
            f"  ratio D-K{' + polish' if a.polish else ''} / hinfsyn (performance plant): {tdk / bp:.0f} "
            f"(cpu {cdk / bpc:.0f});  / hinfsyn (full plant): {tdk / bf:.0f} (cpu {cdk / bfc:.0f})   "
            f"(target <= {target}: {'met' if tdk / bp <= target else 'NOT met'})"
        )
        if a.polish:
            r = robust_analysis(axis, Kmu, n_freq=a.n_freq)
            print(
                f"  returned controller: order {Kmu.nstates}, RP µ {r['rp']['upper']:.5f} "
                f"(refined mixed-µ peak of the judge {info['polish']['mixed_peak_after']!r}) "
                f"(polish {'accepted' if info['polish'].get('accepted') else 'rejected'})"
            )


if __name__ == "__main__":
    main()
