"""Figures of an identification: Bode with coherence (data and fit), the time-domain check.

Presentation only (the numbers come from :mod:`.pipeline`); degrees and dB at this user edge.
Each PNG is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .. import figures as fs
from .fit import model
from .freqresp import COHERENCE_MIN
from .pipeline import AxisResult


def _save(fig, path: Path) -> str:
    """The project's save (lay-out, PNG, close) under a temporary name, then renamed."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        fs.save(fig, f)
    os.replace(tmp, path)
    return str(path)


def bode(res: AxisResult, path: Path) -> str:
    """Magnitude, phase and coherence of the data and the fitted model."""
    with fs.style():
        return _bode(res, path)


def _bode(res: AxisResult, path: Path) -> str:
    plt = fs.pyplot()
    fr, f = res.fr, res.fit
    w = 2 * np.pi * fr.f_hz
    g = model(f.values, w, f.servo, f.sample_s)
    ok = fr.coherence >= COHERENCE_MIN
    fig, ax = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True, gridspec_kw={"height_ratios": [3, 3, 1.6]})
    ax[0].semilogx(fr.f_hz, fr.mag_db(), ".", color="0.6", label="data")
    ax[0].semilogx(fr.f_hz[ok], fr.mag_db()[ok], "o", ms=3.5, color="C0", label=f"data, coherence >= {COHERENCE_MIN:g}")
    ax[0].semilogx(fr.f_hz, 20 * np.log10(np.abs(g)), "-", color="C3", label=f"fit (J = {f.cost:.1f})")
    ax[0].set_ylabel("magnitude [dB]")
    fs.legend(ax[0])
    ph = np.degrees(np.unwrap(np.angle(fr.h)))
    phg = np.degrees(np.unwrap(np.angle(g)))
    phg += 360.0 * np.round((ph[ok].mean() - phg[ok].mean()) / 360.0) if ok.any() else 0.0
    ax[1].semilogx(fr.f_hz, ph, ".", color="0.6")
    ax[1].semilogx(fr.f_hz[ok], ph[ok], "o", ms=3.5, color="C0")
    ax[1].semilogx(fr.f_hz, phg, "-", color="C3")
    ax[1].set_ylabel("phase [deg]")
    ax[2].semilogx(fr.f_hz, fr.coherence, "-", color="C2")
    fs.hline(ax[2], COHERENCE_MIN, "limit", f"fit only where coherence >= {COHERENCE_MIN:g}")
    fs.legend(ax[2])
    ax[2].set_ylim(0, 1.05)
    ax[2].set_ylabel("coherence [-]")
    ax[2].set_xlabel("frequency [Hz]")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    names = {"natural_frequency_rad_s": "wn", "damping": "zeta", "dc_gain": "K", "delay_s": "tau"}
    txt = ", ".join(
        f"{names.get(n, n)} = {f.value(n) * (1e3 if n == 'delay_s' else 1):.4g}{' ms' if n == 'delay_s' else ''}"
        for n in f.names
    )
    fs.title(ax[0], f"{res.segment.axis} rate / command, identified: {txt}")
    return _save(fig, path)


def time_check(res: AxisResult, path: Path) -> str:
    """The measured rate and the fitted model's on the check segment."""
    with fs.style():
        return _time_check(res, path)


def _time_check(res: AxisResult, path: Path) -> str:
    plt = fs.pyplot()
    c = res.check
    assert c is not None
    fig, ax = plt.subplots(1, 1, figsize=(8, 3.4))
    ax.plot(c.t, np.degrees(c.y), lw=0.7, color="C0", label="measured")
    ax.plot(c.t, np.degrees(c.y_model), lw=0.7, color="C3", label="model")
    kind = "held-out segment" if c.held_out else "the fitted segment (no held-out sweep of this axis)"
    fs.title(ax, f"{res.segment.axis}: time-domain check on {kind}: TIC {c.tic:.3f}, R² {c.r2:.3f}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rate [deg/s]")
    fs.legend(ax)
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


__all__ = ["bode", "time_check"]
