"""The one figure style of fcsitl: sizes, fonts, colours, how a bound, an advisory bound and a
limit are drawn, legends, notes on empty panels, and saving (functions on matplotlib objects:
this module computes nothing and writes only where it is told).

Every figure module (:mod:`fcsitl.sitl.plots`, :mod:`fcsitl.campaign.figures`,
:mod:`fcsitl.analysis.plots`, :mod:`fcsitl.analysis.flown_plots`, the µ and coupled-loop figures)
draws inside :func:`style` and
through these helpers, so the same thing looks the same everywhere:

* an **enforced bound** (a requirement the verdict checks): red, dashed;
* an **advisory bound** (reported, not enforced): orange, dash-dot, and its label says
  "advisory";
* a **limit** (a physical one: deflection, servo slew, the divergence attitude): dark grey,
  dotted, thick;
* a panel with nothing to draw (no finite value, every value equal) says so in words
  (:func:`note`) instead of showing empty or made-up axes.

:func:`audit` lists what a figure lacks (a title, axis labels with units in brackets, a legend
entry for each drawn bound or limit); the tests run it on every figure kind.
"""

from __future__ import annotations

import contextlib
import textwrap
from collections.abc import Iterator

#: matplotlib rc settings every figure is drawn with (fonts in points).
RC = {
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "legend.fontsize": 8.0,
    "figure.titlesize": 10.5,
    "legend.framealpha": 0.9,
    "axes.grid": True,
    "grid.alpha": 0.3,
}
DPI = 110  #: every PNG's resolution [dots per inch]
NOTE_SIZE = 9.0  #: the size of a panel's note [pt]

#: colours of the things drawn in many figures
COLORS = {
    "response": "tab:blue",
    "command": "black",
    "measured": "0.6",
    "disturbance": "tab:brown",
    "deflection": "tab:purple",
    "pass": "tab:green",
    "fail": "tab:red",
    "band": "tab:green",
    "recovery_band": "tab:purple",
    "never": "0.45",
}

#: how each kind of line is drawn: an enforced bound, an advisory bound, a physical limit
LINE_STYLES = {
    "bound": {"color": "tab:red", "ls": "--", "lw": 1.4},
    "advisory": {"color": "tab:orange", "ls": "-.", "lw": 1.3},
    "limit": {"color": "0.25", "ls": ":", "lw": 1.8},
}
KINDS = tuple(LINE_STYLES)


def pyplot():
    """matplotlib.pyplot on the Agg backend (files only, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@contextlib.contextmanager
def style() -> Iterator[None]:
    """Draw inside this: :data:`RC` applies to every artist created in the block (the caller's
    own rc settings are back afterwards)."""
    plt = pyplot()
    with plt.rc_context(RC):
        yield


def kind_of(enforced: bool) -> str:
    """``"bound"`` for an enforced requirement, ``"advisory"`` for a reported one."""
    return "bound" if enforced else "advisory"


def bound_label(what: str, value: str, kind: str) -> str:
    """``'overshoot bound 20 %'`` (enforced), ``'overshoot bound 20 % (advisory)'``, or a limit's
    ``'slew limit ±20 /s'``."""
    word = "limit" if kind == "limit" else "bound"
    return f"{what} {word} {value}" + (" (advisory)" if kind == "advisory" else "")


def hline(ax, y: float, kind: str, label: str, *, symmetric: bool = False, xmin=None, xmax=None):
    """A horizontal bound or limit at ``y`` (and ``-y`` when ``symmetric``) with one legend entry.

    ``xmin``/``xmax`` in data coordinates restrict it to a window (default: the whole axis).
    """
    st = LINE_STYLES[kind]
    lines = []
    for k, v in enumerate((y, -y) if symmetric else (y,)):
        lab = label if k == 0 else "_nolegend_"
        if xmin is None:
            ln = ax.axhline(v, label=lab, **st)
        else:
            (ln,) = ax.plot([xmin, xmax], [v, v], label=lab, **st)
        ln.set_gid(kind)
        lines.append(ln)
    return lines


def vline(ax, x: float, kind: str, label: str):
    """A vertical bound or limit at ``x`` (a time bound: settling, recovery) with a legend entry."""
    ln = ax.axvline(x, label=label, **LINE_STYLES[kind])
    ln.set_gid(kind)
    return ln


def marker_line(ax, x: float, label: str, color: str):
    """A thin vertical line marking where a measured time falls (not a bound)."""
    return ax.axvline(x, color=color, lw=1.0, ls=(0, (1, 1.5)), label=label)


def note(ax, text: str, *, where: str = "center") -> None:
    """Words on a panel that has nothing (or nothing honest) to draw, e.g. no finite value."""
    pos = {"center": (0.5, 0.5, "center", "center"), "top": (0.5, 0.96, "center", "top")}[where]
    width_in = 0.85 * ax.figure.get_figwidth() * ax.get_position().width
    t = ax.text(
        pos[0],
        pos[1],
        wrap(text, width_in, NOTE_SIZE),
        transform=ax.transAxes,
        ha=pos[2],
        va=pos[3],
        fontsize=NOTE_SIZE,
        bbox={"boxstyle": "round", "fc": "white", "ec": "0.6", "alpha": 0.95},
    )
    t.set_gid("note")


def result_box(ax, lines: list[tuple[str, str]], *, loc: str = "upper right") -> None:
    """The measured figures of a panel as one boxed block in a corner (no text over the data's
    bound lines): ``lines`` are (text, colour) pairs."""
    x, ha = (0.98, "right") if "right" in loc else (0.02, "left")
    y, va = {"upper": (0.97, "top"), "lower": (0.03, "bottom"), "center": (0.6, "top")}[loc.split()[0]]
    step = 0.085
    for k, (text, color) in enumerate(lines):
        yy = y - k * step if va == "top" else y + (len(lines) - 1 - k) * step
        ax.text(
            x,
            yy,
            text,
            transform=ax.transAxes,
            ha=ha,
            va=va,
            color=color,
            fontsize=RC["legend.fontsize"],
            bbox={"boxstyle": "square,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.9},
        )


def wrap(text: str, width_in: float, fontsize: float | None = None) -> str:
    """``text`` broken into lines that fit ``width_in`` inches at ``fontsize`` points (titles are
    never clipped at the figure's edge); existing line breaks are kept."""
    size = fontsize or RC["axes.titlesize"]
    chars = max(20, int(width_in * 72.0 / (0.56 * size)))
    return "\n".join(textwrap.fill(part, chars) for part in text.split("\n"))


def title(ax, text: str, **kw) -> None:
    """An axes title wrapped to the axes' width."""
    fig = ax.figure
    w = fig.get_figwidth() * ax.get_position().width
    ax.set_title(wrap(text, w, kw.get("fontsize")), **kw)


def suptitle(fig, text: str) -> None:
    """The figure's title wrapped to its width."""
    fig.suptitle(wrap(text, 0.95 * fig.get_figwidth(), RC["figure.titlesize"]))


def legend(ax, **kw):
    """The panel's legend (duplicate labels once), placed where it hides the least data."""
    handles, labels = ax.get_legend_handles_labels()
    seen: dict[str, object] = {}
    for h, lab in zip(handles, labels, strict=True):
        seen.setdefault(lab, h)
    if not seen:
        return None
    kw.setdefault("loc", "best")
    return ax.legend(list(seen.values()), list(seen), **kw)


def figure_legend(fig, axes, *, ncol: int = 4, loc: str = "lower center"):
    """One legend for the whole figure, outside the panels (below them by default), with every
    distinct label of ``axes`` once; room is made for it in :func:`save`."""
    seen: dict[str, object] = {}
    for a in axes:
        for h, lab in zip(*a.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    if not seen:
        return None
    return fig.legend(list(seen.values()), list(seen), loc=loc, ncol=min(ncol, len(seen)), frameon=False)


def lay_out(fig) -> None:
    """``fig.tight_layout()`` (leaving room for a :func:`figure_legend`), then no layout engine
    left on ``fig``.

    ``tight_layout`` leaves a placeholder layout engine on the figure, and for a figure with a
    layout engine ``savefig`` draws the whole figure once more (without output) before drawing
    it; the saved image is the same bytes either way, at half the drawing time.
    """
    renderer = fig.canvas.get_renderer()
    bottom, top = 0.0, 1.0
    sup = fig._suptitle  # noqa: SLF001 - matplotlib keeps no public handle on it
    if sup is not None and sup.get_text():  # the title's own band: no panel title under it
        top = 1.0 - sup.get_window_extent(renderer).height / fig.bbox.height - 0.015
    for leg in fig.legends:  # a figure legend below (or above) the panels: keep the panels out of it
        h = leg.get_window_extent(renderer).height / fig.bbox.height + 0.01
        if leg.get_window_extent(renderer).y0 < fig.bbox.height / 2:
            bottom = max(bottom, h)
        else:
            top = min(top, 1.0 - h)
    fig.tight_layout(rect=(0, bottom, 1, top))
    fig.set_layout_engine(None)


def save(fig, target, *, dpi: int = DPI) -> None:
    """Lay out, write (PNG) to ``target`` (a path or a binary file) and close the figure."""
    from pathlib import Path

    plt = pyplot()
    lay_out(fig)
    try:
        if isinstance(target, (str, Path)):
            Path(target).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(target, dpi=dpi, format="png")
    finally:
        plt.close(fig)


# ----------------------------------------------------------------------------------------------
# what a figure lacks (the tests' check of every figure kind)


def _legend_texts(fig, ax) -> set[str]:
    out: set[str] = set()
    for leg in [ax.get_legend(), *fig.legends]:
        if leg is not None:
            out.update(t.get_text() for t in leg.get_texts())
    return out


def _shared_label(ax, which: str) -> bool:
    """True when ``ax`` or an axes sharing its x (or y) axis has that axis labelled with a unit."""
    group = ax.get_shared_x_axes() if which == "x" else ax.get_shared_y_axes()
    for a in group.get_siblings(ax):
        lab = a.get_xlabel() if which == "x" else a.get_ylabel()
        if lab and "[" in lab and "]" in lab:
            return True
    if which == "x":  # a twin axes (twinx) shares x with its host through the host's group
        for a in ax.figure.axes:
            if a is not ax and a.bbox.bounds == ax.bbox.bounds:
                lab = a.get_xlabel()
                if lab and "[" in lab:
                    return True
                if any((b.get_xlabel() and "[" in b.get_xlabel()) for b in a.get_shared_x_axes().get_siblings(a)):
                    return True
    return False


def audit(fig) -> list[str]:
    """What ``fig`` lacks: a title (the figure's or a panel's), x and y labels with units in
    brackets on every drawn panel (a label shared along a column or row counts), a legend entry for
    every bound, advisory bound or limit drawn (:func:`hline`, :func:`vline`). Empty: nothing."""
    problems = []
    shown = [a for a in fig.axes if a.axison]
    has_sup = fig._suptitle is not None and fig._suptitle.get_text().strip()  # noqa: SLF001
    if not has_sup and not any(a.get_title() or a.get_title(loc="left") for a in shown):
        problems.append("no title")
    for i, a in enumerate(shown):
        who = f"panel {i} ({a.get_title()[:40]!r})"
        if not _shared_label(a, "x"):
            problems.append(f"{who}: no x label with a unit")
        if not _shared_label(a, "y"):
            problems.append(f"{who}: no y label with a unit")
        texts = _legend_texts(fig, a)
        for art in [*a.lines, *a.collections]:
            if art.get_gid() in KINDS and not art.get_label().startswith("_"):
                if art.get_label() not in texts:
                    problems.append(f"{who}: {art.get_gid()} {art.get_label()!r} has no legend entry")
    return problems


__all__ = [
    "COLORS",
    "DPI",
    "KINDS",
    "LINE_STYLES",
    "RC",
    "audit",
    "bound_label",
    "figure_legend",
    "hline",
    "kind_of",
    "lay_out",
    "legend",
    "marker_line",
    "note",
    "pyplot",
    "result_box",
    "save",
    "style",
    "suptitle",
    "title",
    "vline",
    "wrap",
]
