"""Figures of the analysis results (matplotlib, Agg backend; files only at the caller's path)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import figures as fs

plt = fs.pyplot()


def _save(fig, path) -> Path:
    path = Path(path)
    fs.save(fig, path)
    return path


def plot_sensitivity(result: dict, title: str, path) -> Path:
    """|S(jω)| against 1/|Wp(jω)| (thesis figures 26/27)."""
    c = result["curves"]
    with fs.style():
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        ax.loglog(c["w"], c["S"], color=fs.COLORS["response"], label="|S|")
        (ln,) = ax.loglog(c["w"], c["inv_wp"], label="1/|Wp| (performance bound)", **fs.LINE_STYLES["bound"])
        ln.set_gid("bound")
        ax.set_xlabel("frequency [rad/s]")
        ax.set_ylabel("magnitude [-]")
        fs.title(ax, title)
        ax.grid(True, which="both", alpha=0.3)
        fs.legend(ax)
        return _save(fig, path)


def corner_label(f: dict) -> str:
    """The label of one member of the perturbed family: which corner of the (wn, ζ) box it is."""
    if f["wn_pct"] == 0 and f["zeta_pct"] == 0:
        return "nominal"
    return f"wn {f['wn_pct']:+.0f} %, ζ {f['zeta_pct']:+.0f} %"


def plot_step_family(
    result: dict, title: str, path, *, limits: tuple[float, float] | None = None, step_amplitude: float = 1.0
) -> Path:
    """Rate step responses for the nominal and the perturbed plants (figures 32/33).

    Every curve is labelled with its corner of the family (wn ±30 %, ζ ±25 %); the lower panel
    shows the actuator command for a step of ``step_amplitude`` [rad/s] (the responses are
    linear) with the deflection ``limits`` [normalized] drawn as limits, so a reader sees which
    members would saturate a real servo.
    """
    c = result["curves"]
    with fs.style():
        fig, (ax, axu) = plt.subplots(2, 1, figsize=(7.4, 6.8), sharex=True)
        stable = [f for f in c["family"] if f["stable"]]
        colors = plt.get_cmap("tab10")
        for i, f in enumerate(stable):
            nominal = f["wn_pct"] == 0 and f["zeta_pct"] == 0
            style = (
                {"color": "k", "lw": 2.0, "zorder": 3} if nominal else {"color": colors(i % 10), "lw": 0.9, "zorder": 1}
            )
            ax.plot(f["t"], f["y"], label=corner_label(f), **style)
            axu.plot(f["t"], step_amplitude * np.asarray(f["u"]), **style)
        unstable = [f for f in c["family"] if not f["stable"]]
        ax.set_ylabel("rate / step [-]")
        note = "; unstable, not drawn: " + "; ".join(corner_label(f) for f in unstable) if unstable else ""
        fs.title(ax, f"{title}\nfamily wn ±30 %, ζ ±25 %{note}")
        fs.legend(ax, ncol=2)
        if limits is not None:
            fs.hline(axu, limits[0], "limit", f"deflection limits [{limits[0]:g}, {limits[1]:g}]")
            fs.hline(axu, limits[1], "limit", "_nolegend_")
            fs.legend(axu, loc="upper right")
        axu.set_ylabel(f"cyclic for a {step_amplitude:g} rad/s step\n[normalized]")
        axu.set_xlabel("time [s]")
        return _save(fig, path)


def plot_disturbance(result: dict, title: str, path) -> Path:
    """Response to a 0.1 output-disturbance step (figures 34/35)."""
    c = result["curves"]
    with fs.style():
        fig, ax = plt.subplots(figsize=(6.4, 3.8))
        ax.plot(c["t"], c["dist_y"], color=fs.COLORS["response"])
        ax.set_xlabel("time [s]")
        ax.set_ylabel("rate [rad/s]")
        fs.title(ax, title)
        return _save(fig, path)


def plot_di(result: dict, title: str, path) -> Path:
    """DI attitude and rate responses, nominal and perturbed (figures 4–9)."""
    with fs.style():
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.8, 6.0), sharex=True)
        for key, style in (("nominal", "-"), ("perturbed", "--")):
            r = result[key]
            c = r["curves"]
            lbl = key if key == "nominal" else f"wn {r['wn_pct']:+.0f} %, ζ {r['zeta_pct']:+.0f} %"
            a1.plot(c["t"], c["attitude"], style, label=lbl)
            a2.plot(c["t"], c["rate"], style, label=f"rate ({lbl})")
            a2.plot(c["t"], c["rate_des"], ":", label=f"desired ({lbl})")
        a1.set_ylabel("attitude / step [-]")
        fs.title(a1, title)
        fs.legend(a1)
        a2.set_ylabel("rate [rad/s per rad]")
        a2.set_xlabel("time [s]")
        fs.legend(a2)
        return _save(fig, path)


def plot_curves(series: dict, title: str, ylabel: str, path, *, logx=True, logy=False) -> Path:
    """Generic overlay of named (x, y) curves."""
    with fs.style():
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        for name, (x, y) in series.items():
            x, y = np.asarray(x), np.asarray(y)
            if logx and logy:
                ax.loglog(x, y, label=name)
            elif logx:
                ax.semilogx(x, y, label=name)
            else:
                ax.plot(x, y, label=name)
        fs.title(ax, title)
        ax.set_ylabel(ylabel)
        ax.set_xlabel("frequency [rad/s]" if logx else "time [s]")
        ax.grid(True, which="both", alpha=0.3)
        fs.legend(ax)
        return _save(fig, path)


def plot_as_flown(result: dict, title: str, path) -> Path:
    """The as-flown flight of one axis (:func:`fcsitl.asflown.as_flown`): response, command, deflection.

    Upper panel: setpoint and the flown response (rate in rate mode, attitude in attitude mode);
    lower panel: the controller's command and the servo's deflection, with the deflection limits.
    """
    af = result["as_flown"]
    c = af["curves"]
    pl = af["plant"]
    with fs.style():
        fig, (ax, axu) = plt.subplots(2, 1, figsize=(7.4, 6.2), sharex=True)
        unit = "rad/s" if af["scenario"]["mode"] == "rate" else "rad"
        ax.plot(c["t"], c["setpoint"], color=fs.COLORS["command"], ls="--", lw=1.0, label="setpoint")
        ax.plot(c["t"], c["y"], color=fs.COLORS["response"], lw=1.4, label="as flown")
        ax.set_ylabel(f"{'rate' if unit == 'rad/s' else 'attitude'} [{unit}]")
        m = af["metrics"]
        fs.title(
            ax,
            f"{title}\nscenario {af['scenario']['name']!r}: overshoot {m['overshoot_pct']:.3g} %, "
            f"settling {m['settling_time_s']:.3g} s, peak actuator {m['peak_actuator']:.3g}",
        )
        fs.legend(ax)
        axu.plot(c["t"], c["u"], color=fs.COLORS["response"], lw=1.0, label="command")
        axu.plot(c["t"], c["deflection"], color=fs.COLORS["deflection"], lw=1.0, label="deflection")
        lo, hi = pl["deflection_limits"]
        fs.hline(axu, lo, "limit", f"deflection limits [{lo:g}, {hi:g}]")
        fs.hline(axu, hi, "limit", "_nolegend_")
        axu.set_ylabel("cyclic [normalized]")
        axu.set_xlabel("time [s]")
        fs.legend(axu)
        return _save(fig, path)
