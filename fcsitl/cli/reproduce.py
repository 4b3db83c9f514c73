"""``fcsitl reproduce``: every method × axis against the thesis, with table and figures."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from ..design.methods import THESIS_METHODS as METHODS  # the thesis's: reproduce has no PID numbers
from ..errors import FcsitlError
from ._common import EXIT_USAGE, INTERRUPTED_MEANING, USAGE_MEANING, add_airframe, print_json, progress

HELP = """\
Design every controller of the thesis (H∞, LSDP, DI, µ) for both axes, analyze each, and write
a comparison table thesis-vs-ours (thesis-comparison.md) with the figures into --out. This is the
command a reader of the thesis runs first.

The work runs in one pool of --jobs worker processes: the designs longest first (µ-synthesis),
each method's coupled-rotor analysis as soon as both its axes are designed, each figure as soon
as its numbers are in (after every number still to compute). --json reports where the time went
under "phases" [s, wall]: the imports, the numbers, the figures after them, the report; per job
its design and analysis time and when it was done; per pair and per figure task its time.

examples:
  fcsitl reproduce                       # into ./reproduce/
  fcsitl reproduce --out docs            # refresh docs/thesis-comparison.md and docs/figures/
  fcsitl reproduce --methods hinf,lsdp --json
  fcsitl reproduce --jobs 1              # one process (default: one worker per CPU, at most 8)
"""


#: this command's exit codes (the end of its --help)
EXIT_CODES = {
    0: "reproduced: every table and figure written under --out",
    EXIT_USAGE: USAGE_MEANING,
    130: INTERRUPTED_MEANING,
}


#: one line for ``fcsitl --help``
SUMMARY = "reproduce the thesis's numbers and figures, with a comparison table"


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help=SUMMARY,
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", metavar="DIR", default="reproduce", help="output folder (default: ./reproduce)")
    add_airframe(p)
    p.add_argument(
        "--methods", default=",".join(METHODS), help=f"comma-separated subset of {','.join(METHODS)} (default: all)"
    )
    p.add_argument("--no-robust", action="store_true", help="skip µ analysis")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="worker processes for the designs, analyses and figures (default: the number of CPUs, at most 8; "
        "1: one process). The results do not depend on N",
    )
    p.add_argument("--json", action="store_true", help="print the rows as one JSON object on stdout")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run)


def _plots_of(item) -> tuple[list[str], float]:
    """One controller's figures, ``item = (method, axis, analysis, document, folder)`` (a task for
    the worker pool): the files and the seconds they took [s, wall, in the worker]."""
    from .analyze import write_plots

    t0 = time.perf_counter()
    method, axis, analysis, doc, folder = item
    source = f"designed by fcsitl reproduce, sha256 {doc['sha256'][:12]}"
    limits = (doc["actuator"]["min"], doc["actuator"]["max"]) if "actuator" in doc else None
    return write_plots(analysis, method, axis, folder, source=source, limits=limits), time.perf_counter() - t0


def _pair_figures(res: dict, folder: Path, tag: str) -> tuple[list[str], float]:
    """One method pair's coupled-rotor figures (a task for the worker pool) and their seconds."""
    from ..analysis.coupled import write_figures

    t0 = time.perf_counter()
    return write_figures(res, folder, tag=tag), time.perf_counter() - t0


def _one_line_warnings() -> None:
    """Python warnings as one ``warning:`` line each on stderr (no source path), once per message
    and process; the forked workers inherit it (like ``fcsitl design``'s warning lines)."""
    import sys
    import warnings

    seen: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None):
        msg = str(message)
        if msg not in seen:
            seen.add(msg)
            print(f"warning: {msg}", file=sys.stderr)

    warnings.showwarning = show


def run(args) -> int:
    t_run = time.perf_counter()
    _one_line_warnings()
    from ..reproduce import PAIR_PLOT_PRIORITY, PLOT_PRIORITY, markdown, reproduce
    from ..workers import PriorityPool

    say = progress(args.quiet)
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise FcsitlError(f"unknown method(s) {', '.join(bad)}; choose from {', '.join(METHODS)}")
    jobs = args.jobs if args.jobs is not None else min(os.cpu_count() or 1, 8)
    if jobs < 1:
        raise FcsitlError(f"--jobs must be at least 1, got {jobs}")
    t0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    folder = out / "figures"
    plots: dict = {}  # (method, axis) -> future of its figures
    pair_plots: dict = {}  # method -> future of its pair's figures
    # one pool for everything: each controller's figures are drawn as soon as its analysis is in,
    # each pair's as soon as its coupled analysis is, while the longer designs still run
    with PriorityPool(jobs) as pool:

        def on_controller(method, axis, doc, analysis):
            if not args.no_plots:
                plots[method, axis] = pool.submit(PLOT_PRIORITY, _plots_of, (method, axis, analysis, doc, folder))

        def on_pair(method, res):
            if not args.no_plots:
                pair_plots[method] = pool.submit(PAIR_PLOT_PRIORITY, _pair_figures, res, folder, f"{method}_pair")

        rep = reproduce(
            args.airframe,
            methods,
            robust=not args.no_robust,
            progress=say,
            pool=pool,
            on_controller=on_controller,
            on_pair=on_pair,
        )
        t_numbers = time.perf_counter() - t0
        left = sum(not f.done() for f in (*plots.values(), *pair_plots.values()))
        if left:
            say(f"every number in after {t_numbers:.1f} s; waiting for {left} figure task(s)")
        pool.wait([*plots.values(), *pair_plots.values()], every=True)
        figs = [f for key in rep["results"] for f in plots[key].result()[0]] if plots else []
        if pair_plots:
            rep["coupled_figures"] = {m: pair_plots[m].result()[0] for m in rep.get("coupled", {})}
            figs += [f for v in rep["coupled_figures"].values() for f in v]
        figure_s = {f"{m} {a}": f.result()[1] for (m, a), f in plots.items()}
        figure_s.update({f"{m} pair": f.result()[1] for m, f in pair_plots.items()})
    t_figures = time.perf_counter() - t0
    md = out / "thesis-comparison.md"
    cmd = "fcsitl reproduce" + (f" --out {args.out}" if args.out != "reproduce" else "")
    md.write_text(markdown(rep, cmd))
    elapsed = time.perf_counter() - t0
    say(f"wrote {md} and {len(figs)} figure(s) in {elapsed:.1f} s")
    n_diff = sum(r["status"] == "differs" for r in rep["rows"])
    phases = {
        "imports_s": t0 - t_run,
        "numbers_s": t_numbers,
        "figures_after_numbers_s": t_figures - t_numbers,
        "report_s": elapsed - t_figures,
        "total_s": elapsed,
        "workers": jobs,
        "jobs": rep["timing"]["jobs"],
        "pairs": rep["timing"]["pairs"],
        "figures": figure_s,
    }
    if args.json:
        print_json(
            {
                "table": str(md),
                "figures": figs,
                "rows": rep["rows"],
                "wall_seconds": elapsed,
                "phases": phases,
                "differs": n_diff,
            }
        )
    else:
        print(
            f"{md}: {len(rep['rows'])} rows, {sum(r['status'] == 'match' for r in rep['rows'])} match, {n_diff} differ (explained in the notes)"
        )
    return 0
