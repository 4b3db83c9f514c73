"""Figures of the flown-plant analysis (:mod:`fcsitl.analysis.flown`): files only at the caller's path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..figures import lay_out  # noqa: E402


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lay_out(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_loop_design_vs_flown(fr: dict, title: str, path):
    """Bode of the loop on the design plant and on the flown plant (``loop_frequency_responses``)."""
    fig, (am, ap) = plt.subplots(2, 1, figsize=(6.8, 5.6), sharex=True)
    w = fr["omega"]
    for name, style in (("design", "-"), ("flown", "--")):
        d = fr[name]
        lab = f"{name} plant"
        if d["crossover_rad_s"]:
            lab += f" (crossover {d['crossover_rad_s']:.3g} rad/s, PM {d['phase_margin_deg']:.3g}°)"
        am.loglog(w, d["mag"], style, label=lab)
        ap.semilogx(w, d["phase_deg"], style)
    am.axhline(1.0, color="k", lw=0.6)
    ap.axhline(-180.0, color="k", lw=0.6)
    am.set_ylabel("|L|")
    ap.set_ylabel("phase L [deg]")
    ap.set_xlabel("frequency [rad/s]")
    am.set_title(title, fontsize=9)
    am.legend(fontsize=8)
    for a in (am, ap):
        a.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def plot_predicted_vs_flown(as_flown: dict, title: str, path):
    """The flight as predicted (the exactly sampled linear flown loop) and as flown."""
    c, p = as_flown["curves"], as_flown["predicted"]["curves"]
    fig, (ay, ad) = plt.subplots(2, 1, figsize=(7.2, 6.0), sharex=True)
    ay.plot(c["t"], c["setpoint"], "k--", lw=1.0, label="setpoint")
    ay.plot(c["t"], c["y"], lw=1.6, label="as flown")
    ay.plot(p["t"], p["y"], ":", lw=1.6, label="predicted (linear, sampled)")
    ay.set_ylabel("rate [rad/s]")
    ay.set_title(title, fontsize=9)
    ay.legend(fontsize=8)
    ad.plot(c["t"], c["deflection"], lw=1.4, label="deflection as flown")
    ad.plot(p["t"], p["deflection"], ":", lw=1.4, label="deflection predicted")
    for v in as_flown["plant"]["deflection_limits"]:
        ad.axhline(v, color="r", ls="--", lw=1.0)
    ad.set_ylabel("cyclic [normalized]")
    ad.set_xlabel("time [s]")
    ad.legend(fontsize=8)
    for a in (ay, ad):
        a.grid(alpha=0.3)
    return _save(fig, path)
