"""The D-K iteration's text: one line per iteration and the thesis's Tables 7/8 (presentation
only; the numbers come from :func:`fcsitl.design.musyn.dk.dk_iteration`'s info)."""

from __future__ import annotations

__all__ = ["format_row", "format_iterations", "format_polish"]


def format_row(row: dict, mode: str = "complex") -> str:
    """One iteration as a line: order, D-scale order, γ achieved, peak µ."""
    return (
        f"D-K iteration {row['iteration']}: controller order {row['controller_order']}, "
        f"total D-scale order {row['dscale_order']}, gamma achieved {row['gamma']:.4g}, "
        f"peak mu {row['peak_mu']:.4g} ({mode}; mixed-µ peak {row['peak_mu_mixed']:.4g} "
        f"at {row['peak_frequency_rad_s']:.3g} rad/s)"
    )


def format_iterations(iters: list[dict], mode: str | None = None) -> str:
    """Iteration summary like the thesis's Tables 7/8."""
    head = ["Iteration #", "Controller Order", "Total D-Scale Order", "Gamma Achieved", "Peak mu-Value"]
    cols = [
        [str(r["iteration"]) for r in iters],
        [str(r["controller_order"]) for r in iters],
        [str(r["dscale_order"]) for r in iters],
        [f"{r['gamma']:.4g}" for r in iters],
        [f"{r['peak_mu']:.4g}" for r in iters],
    ]
    w = max(len(h) for h in head)
    lines = []
    if mode:
        lines.append(
            f"D-K iteration summary (mode={mode}: "
            + ("real parameters treated as complex" if mode == "complex" else "mixed real/complex D scalings")
            + ")"
        )
    for h, c in zip(head, cols, strict=True):
        lines.append(h.ljust(w) + "  " + "  ".join(x.rjust(8) for x in c))
    return "\n".join(lines)


def format_polish(info: dict) -> str:
    """The polish's outcome as a line (:func:`~.polish.polish_and_judge`'s ``info``)."""
    before, before_lower, after = info["mixed_peak_before"], info["mixed_peak_before_lower"], info["mixed_peak_after"]
    was = f"{before:.4g}" if before is not None else f"≥ {before_lower:.4g} (D-K grid)"
    return (
        f"µ-K polish: order {info.get('order')}, sampled RP level {info.get('objective_start', float('nan')):.4g}"
        f" -> {info.get('objective', float('nan')):.4g}; refined mixed-µ peak {was} -> {after:.4g}"
        f" ({'accepted' if info['accepted'] else 'rejected'})"
    )
