"""Figures of the analysis results (matplotlib, Agg backend; files only at the caller's path)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..figures import lay_out  # noqa: E402


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lay_out(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_sensitivity(result: dict, title: str, path) -> Path:
    """|S(jω)| against 1/|Wp(jω)| (thesis figures 26/27)."""
    c = result["curves"]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.loglog(c["w"], c["S"], label="|S|")
    ax.loglog(c["w"], c["inv_wp"], "--", label="1/|Wp|")
    ax.set_xlabel("frequency [rad/s]")
    ax.set_ylabel("magnitude")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return _save(fig, path)


def _corner(f: dict) -> str:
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
    linear) with the deflection ``limits`` [normalized] as dashed lines, so a reader sees which
    members would saturate a real servo.
    """
    c = result["curves"]
    fig, (ax, axu) = plt.subplots(2, 1, figsize=(7.2, 6.4), sharex=True)
    stable = [f for f in c["family"] if f["stable"]]
    colors = plt.get_cmap("tab10")
    for i, f in enumerate(stable):
        nominal = f["wn_pct"] == 0 and f["zeta_pct"] == 0
        style = {"color": "k", "lw": 2.0, "zorder": 3} if nominal else {"color": colors(i % 10), "lw": 0.9, "zorder": 1}
        ax.plot(f["t"], f["y"], label=_corner(f), **style)
        axu.plot(f["t"], step_amplitude * np.asarray(f["u"]), **style)
    unstable = [f for f in c["family"] if not f["stable"]]
    ax.set_ylabel("rate / step [-]")
    note = "; unstable, not drawn: " + "; ".join(_corner(f) for f in unstable) if unstable else ""
    ax.set_title(f"{title}\nfamily wn ±30 %, ζ ±25 %{note}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    if limits is not None:
        for v in limits:
            axu.axhline(v, color="r", ls="--", lw=1.0)
        axu.plot([], [], color="r", ls="--", lw=1.0, label=f"deflection limits [{limits[0]:g}, {limits[1]:g}]")
        axu.legend(fontsize=7, loc="upper right")
    axu.set_ylabel(f"cyclic for a {step_amplitude:g} rad/s step\n[normalized]")
    axu.set_xlabel("time [s]")
    axu.grid(alpha=0.3)
    return _save(fig, path)


def plot_disturbance(result: dict, title: str, path) -> Path:
    """Response to a 0.1 output-disturbance step (figures 34/35)."""
    c = result["curves"]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(c["t"], c["dist_y"])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rate [rad/s]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_di(result: dict, title: str, path) -> Path:
    """DI attitude and rate responses, nominal and perturbed (figures 4–9)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    for key, style in (("nominal", "-"), ("perturbed", "--")):
        r = result[key]
        c = r["curves"]
        lbl = key if key == "nominal" else f"wn {r['wn_pct']:+.0f} %, ζ {r['zeta_pct']:+.0f} %"
        a1.plot(c["t"], c["attitude"], style, label=lbl)
        a2.plot(c["t"], c["rate"], style, label=f"rate ({lbl})")
        a2.plot(c["t"], c["rate_des"], ":", label=f"desired ({lbl})")
    a1.set_ylabel("attitude / step [-]")
    a1.set_title(title)
    a1.grid(alpha=0.3)
    a1.legend()
    a2.set_ylabel("rate [rad/s per rad]")
    a2.set_xlabel("time [s]")
    a2.grid(alpha=0.3)
    a2.legend(fontsize=7)
    return _save(fig, path)


def plot_curves(series: dict, title: str, ylabel: str, path, *, logx=True, logy=False) -> Path:
    """Generic overlay of named (x, y) curves."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for name, (x, y) in series.items():
        x, y = np.asarray(x), np.asarray(y)
        if logx and logy:
            ax.loglog(x, y, label=name)
        elif logx:
            ax.semilogx(x, y, label=name)
        else:
            ax.plot(x, y, label=name)
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    ax.set_xlabel("frequency [rad/s]" if logx else "time [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return _save(fig, path)


def plot_as_flown(result: dict, title: str, path) -> Path:
    """The as-flown flight of one axis (:func:`fcsitl.asflown.as_flown`): response, command, deflection.

    Upper panel: setpoint and the flown response (rate in rate mode, attitude in attitude mode);
    lower panel: the controller's command and the servo's deflection, with the deflection limits.
    """
    af = result["as_flown"]
    c = af["curves"]
    pl = af["plant"]
    fig, (ax, axu) = plt.subplots(2, 1, figsize=(7.2, 6.0), sharex=True)
    unit = "rad/s" if af["scenario"]["mode"] == "rate" else "rad"
    ax.plot(c["t"], c["setpoint"], "k--", lw=1.0, label="setpoint")
    ax.plot(c["t"], c["y"], lw=1.4, label="as flown")
    ax.set_ylabel(f"{'rate' if unit == 'rad/s' else 'attitude'} [{unit}]")
    m = af["metrics"]
    ax.set_title(
        f"{title}\nscenario {af['scenario']['name']!r}: overshoot {m['overshoot_pct']:.3g} %, "
        f"settling {m['settling_time_s']:.3g} s, peak actuator {m['peak_actuator']:.3g}",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    axu.plot(c["t"], c["u"], lw=1.0, label="command")
    axu.plot(c["t"], c["deflection"], lw=1.0, label="deflection")
    for v in pl["deflection_limits"]:
        axu.axhline(v, color="r", ls="--", lw=1.0)
    axu.plot([], [], color="r", ls="--", lw=1.0, label="deflection limits")
    axu.set_ylabel("cyclic [normalized]")
    axu.set_xlabel("time [s]")
    axu.grid(alpha=0.3)
    axu.legend(fontsize=8)
    return _save(fig, path)
