"""Figures of the flown-plant analysis (:mod:`fcsitl.analysis.flown`): files only at the caller's path."""

from __future__ import annotations

from pathlib import Path

from .. import figures as fs

plt = fs.pyplot()


def _save(fig, path) -> Path:
    path = Path(path)
    fs.save(fig, path)
    return path


def plot_loop_design_vs_flown(fr: dict, title: str, path):
    """Bode of the loop on the design plant and on the flown plant (``loop_frequency_responses``)."""
    with fs.style():
        fig, (am, ap) = plt.subplots(2, 1, figsize=(7.0, 5.8), sharex=True)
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
        am.set_ylabel("|L| [-]")
        ap.set_ylabel("phase L [deg]")
        ap.set_xlabel("frequency [rad/s]")
        fs.title(am, title)
        fs.legend(am)
        for a in (am, ap):
            a.grid(True, which="both", alpha=0.3)
        return _save(fig, path)


def plot_predicted_vs_flown(as_flown: dict, title: str, path):
    """The flight as predicted (the exactly sampled linear flown loop) and as flown."""
    c, p = as_flown["curves"], as_flown["predicted"]["curves"]
    with fs.style():
        fig, (ay, ad) = plt.subplots(2, 1, figsize=(7.4, 6.2), sharex=True)
        ay.plot(c["t"], c["setpoint"], color=fs.COLORS["command"], ls="--", lw=1.0, label="setpoint")
        ay.plot(c["t"], c["y"], color=fs.COLORS["response"], lw=1.6, label="as flown")
        ay.plot(p["t"], p["y"], ":", lw=1.6, label="predicted (linear, sampled)")
        ay.set_ylabel("rate [rad/s]")
        fs.title(ay, title)
        fs.legend(ay)
        ad.plot(c["t"], c["deflection"], color=fs.COLORS["deflection"], lw=1.4, label="deflection as flown")
        ad.plot(p["t"], p["deflection"], ":", lw=1.4, label="deflection predicted")
        lo, hi = as_flown["plant"]["deflection_limits"]
        fs.hline(ad, lo, "limit", f"deflection limits [{lo:g}, {hi:g}]")
        fs.hline(ad, hi, "limit", "_nolegend_")
        ad.set_ylabel("cyclic [normalized]")
        ad.set_xlabel("time [s]")
        fs.legend(ad)
        return _save(fig, path)
