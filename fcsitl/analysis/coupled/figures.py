"""Presentation of the coupled-loop analysis as figures: disk-margin and µ curves and the coupled
rate-step responses, PNG files drawn from :func:`fcsitl.analysis.coupled.analyze_pair`'s result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from firmware_model.axes import ARRAY_ORDER, AXES

from ... import figures as fs

#: how each disk-margin curve is drawn: the simultaneous one wide and pale underneath, the single
#: loops thin on top with their own dash patterns (a loop whose curve equals "both" stays visible)
_DISK_STYLE = {
    "simultaneous": {"color": "0.55", "lw": 4.0, "alpha": 0.6, "zorder": 1, "label": "both (simultaneous)"},
    AXES[0]: {"color": "tab:blue", "lw": 1.4, "ls": "-", "zorder": 3},
    AXES[1]: {"color": "tab:orange", "lw": 1.4, "ls": (0, (5, 2)), "zorder": 3},
}


def _save(fig, path) -> str:
    """Lay out, write (PNG) and close one figure; its path."""
    fs.save(fig, path)
    return str(path)


def _disk_figure(d: dict, tag: str):
    plt = fs.pyplot()
    fig, ax = plt.subplots(figsize=(7.2, 4.2))
    for name in ("simultaneous", *AXES):
        style = dict(_DISK_STYLE[name])
        style.setdefault("label", name)
        ax.semilogx(d["omega"], d[name], **style)
    ax.set_xlabel("frequency [rad/s]")
    ax.set_ylabel("disk size α (balanced) [-]")
    ax.set_ylim(0, max(2.0, 1.2 * float(np.nanmin([np.min(d[n]) for n in (*AXES, "simultaneous")]))))
    ax.grid(True, which="both", alpha=0.3)
    fs.legend(ax)
    fs.title(ax, f"{tag}: disk margin vs frequency (plant input)")
    return fig


def _mu_figure(m: dict, res: dict, tag: str):
    plt = fs.pyplot()
    fig, ax = plt.subplots(figsize=(7.2, 4.2))
    ax.semilogx(m["omega"], m["upper"], "b-", label="µ upper (AB13MD)")
    if "mu" in res:
        ax.axhline(
            res["mu"]["lower"], color="r", ls="--", lw=0.8, label=f"µ lower (exact loop) {res['mu']['lower']:.3g}"
        )
    fs.hline(ax, 1.0, "bound", "µ = 1 (robust stability bound)")
    ax.set_xlabel("frequency [rad/s]")
    ax.set_ylabel("µ [-]")
    ax.grid(True, which="both", alpha=0.3)
    fs.legend(ax)
    fs.title(ax, f"{tag}: robust stability µ, 2x2 loop")
    return fig


def _steps_figure(steps: dict, tag: str):
    plt = fs.pyplot()
    fig, axs = plt.subplots(2, 2, figsize=(10.5, 6.6), sharex=True)
    for col, name in enumerate(AXES):
        i = ARRAY_ORDER.index(name)
        for label, st in steps.items():
            t = st["t"]
            axs[0, col].plot(t, st[name]["rate"][:, i], label=f"{label}")
            axs[1, col].plot(t, st[name]["rate"][:, 1 - i], label=f"{label}")
        axs[0, col].set_title(f"{name} step: {name} rate")
        axs[1, col].set_title(f"{name} step: off-axis ({ARRAY_ORDER[1 - i]}) rate")
        axs[0, col].set_ylabel(f"{name} rate [rad/s]")
        axs[1, col].set_ylabel(f"{ARRAY_ORDER[1 - i]} rate [rad/s]")
    axs[1, 0].set_xlabel("time [s]")
    axs[1, 1].set_xlabel("time [s]")
    fs.figure_legend(fig, axs.ravel(), ncol=4)
    fs.suptitle(fig, f"{tag}: 0.2 rad/s rate steps with rotor coupling")
    return fig


def write_figures(res: dict, outdir, *, tag: str = "pair") -> list[str]:
    """Disk-margin and µ curves (and the step responses, when computed) as PNG files in ``outdir``."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    made = []
    cv = res.get("curves", {})
    with fs.style():
        if "disk" in cv:
            made.append(_save(_disk_figure(cv["disk"], tag), out / f"{tag}_disk_margins.png"))
        if "mu" in cv:
            made.append(_save(_mu_figure(cv["mu"], res, tag), out / f"{tag}_mu.png"))
        if cv.get("steps"):
            made.append(_save(_steps_figure(cv["steps"], tag), out / f"{tag}_steps_coupling.png"))
    return made
