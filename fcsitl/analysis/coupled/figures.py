"""Presentation of the coupled-loop analysis as figures: disk-margin and µ curves and the coupled
rate-step responses, PNG files drawn from :func:`fcsitl.analysis.coupled.analyze_pair`'s result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from firmware_model.axes import ARRAY_ORDER, AXES

from ...figures import lay_out


def _save(fig, path) -> str:
    """Lay out, write (PNG, 110 dpi) and close one figure; its path."""
    import matplotlib.pyplot as plt

    lay_out(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def write_figures(res: dict, outdir, *, tag: str = "pair") -> list[str]:
    """Disk-margin and µ curves (and the step responses, when computed) as PNG files in ``outdir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    made = []
    cv = res.get("curves", {})
    if "disk" in cv:
        d = cv["disk"]
        fig, ax = plt.subplots(figsize=(7, 4))
        for name in (*AXES, "simultaneous"):
            ax.semilogx(d["omega"], d[name], label=name if name != "simultaneous" else "both (simultaneous)")
        ax.set_xlabel("frequency [rad/s]")
        ax.set_ylabel("disk size α (balanced)")
        ax.set_ylim(0, max(2.0, 1.2 * float(np.nanmin([np.min(d[n]) for n in (*AXES, "simultaneous")]))))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{tag}: disk margin vs frequency (plant input)")
        made.append(_save(fig, out / f"{tag}_disk_margins.png"))
    if "mu" in cv:
        m = cv["mu"]
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.semilogx(m["omega"], m["upper"], "b-", label="µ upper (AB13MD)")
        if "mu" in res:
            ax.axhline(
                res["mu"]["lower"], color="r", ls="--", lw=0.8, label=f"µ lower (exact loop) {res['mu']['lower']:.3g}"
            )
        ax.axhline(1.0, color="k", lw=0.6)
        ax.set_xlabel("frequency [rad/s]")
        ax.set_ylabel("µ")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{tag}: robust stability µ, 2x2 loop")
        made.append(_save(fig, out / f"{tag}_mu.png"))
    steps = cv.get("steps")
    if steps:
        fig, axs = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
        for col, name in enumerate(AXES):
            i = ARRAY_ORDER.index(name)
            for label, st in steps.items():
                t = st["t"]
                axs[0, col].plot(t, st[name]["rate"][:, i], label=f"{label}")
                axs[1, col].plot(t, st[name]["rate"][:, 1 - i], label=f"{label}")
            axs[0, col].set_title(f"{name} step: {name} rate [rad/s]")
            axs[1, col].set_title(f"{name} step: off-axis ({ARRAY_ORDER[1 - i]}) rate [rad/s]")
            for a in axs[:, col]:
                a.grid(True, alpha=0.3)
        axs[1, 0].set_xlabel("time [s]")
        axs[1, 1].set_xlabel("time [s]")
        axs[0, 0].legend(fontsize=8)
        fig.suptitle(f"{tag}: 0.2 rad/s rate steps with rotor coupling")
        made.append(_save(fig, out / f"{tag}_steps_coupling.png"))
    return made
