"""Presentation of a tuning run: the convergence figure and the one-screen text (no computation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import figures as fg


def convergence_figure(state: dict, path: Path) -> Path:
    """Objective of every evaluation (and the best so far) on the model set, outer iterations
    marked, with each campaign's pass fraction on the right axis."""
    ev = state["evaluations"]
    with fg.style():
        plt = fg.pyplot()
        fig, ax = plt.subplots(figsize=(7.5, 4.2))
        obj = np.array([e["objective"] for e in ev], float)
        i = np.arange(1, len(obj) + 1)
        ax.semilogy(i, np.where(np.isfinite(obj), np.maximum(obj, 1e-9), np.nan), ".", color="0.6", label="evaluation")
        ax.semilogy(
            i,
            np.maximum(np.fmin.accumulate(np.where(np.isfinite(obj), obj, np.inf)), 1e-9),
            "-",
            color="tab:blue",
            label="best on its model set",
        )
        ends = np.cumsum([it["evaluations"] for it in state["iterations"]])
        for k, e in enumerate(ends):
            fg.marker_line(ax, float(e) + 0.5, f"campaign {k + 1}", "tab:gray")
        ax.set_xlabel("objective evaluation [count]")
        ax.set_ylabel("objective [-] (soft + 100 hard + w peak actuator)")
        if state["iterations"]:
            ax2 = ax.twinx()
            pf = [it["campaign"]["pass_fraction"] for it in state["iterations"]]
            ax2.plot(ends + 0.5, pf, "s-", color="tab:green", label="campaign pass fraction")
            ax2.set_ylabel("campaign pass fraction [-]")
            ax2.set_ylim(0.0, 1.02)
        fg.title(ax, "fcsitl tune: convergence (the model set grows at each campaign)")
        fg.legend(ax, loc="upper right")
        fg.save(fig, path)
    return path


def summary_text(summary: dict) -> str:
    """The lines ``fcsitl tune`` prints when it ends (without --json)."""
    lo, hi = summary["pass_ci95"]
    lines = [
        f"tuned {summary['method']} ({summary['style']}): {summary['outer_iterations']} outer iteration(s), "
        f"{summary['evaluations']} evaluations, {summary['status']}",
        f"  objective on the final model set ({summary['model_set']['flights']} flights): "
        f"start {summary['objective']['start']:.5g} -> tuned {summary['objective']['tuned']:.5g}",
        f"  final campaign: {summary['passed']}/{summary['flights']} flights pass every requirement "
        f"(95 % CI {lo:.4f}-{hi:.4f})",
    ]
    if summary.get("feasible"):
        f = summary["feasible"]
        lines.append(
            f"  feasible part: {f['passed']}/{f['flights']} (95 % CI {f['pass_ci95'][0]:.4f}-{f['pass_ci95'][1]:.4f})"
        )
    lines += [f"  {summary['verdict']}", f"  files: {summary['files']['pitch']}, {summary['files']['roll']}"]
    base = summary.get("baseline")
    if base:
        lines.append(comparison_table(base, summary["final_requirements"]))
    return "\n".join(lines)


def _v(x) -> str:
    return "not finite" if x is None else f"{x:.4g}"


def comparison_table(start: dict, tuned: dict) -> str:
    """Start pair vs tuned pair on the same flights: each requirement's pass fraction and worst value."""
    rows = ["  requirement          start: pass  worst (searched)        tuned: pass  worst (searched)"]
    for r, t in tuned.items():
        b = start["requirements"].get(r, {})
        rows.append(
            f"  {r:18s} {b.get('pass_fraction', float('nan')):11.4f}  {_v(b.get('worst_sampled')):>9s} "
            f"({_v(b.get('worst_searched'))}) {t['pass_fraction']:13.4f}  {_v(t['worst_sampled']):>9s} "
            f"({_v(t['worst_searched'])}) {t['unit']}"
        )
    return "\n".join(rows)


__all__ = ["comparison_table", "convergence_figure", "summary_text"]
