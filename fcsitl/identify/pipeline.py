"""One axis's identification: segment -> frequency response -> fit -> time-domain check. Pure.

:func:`identify_segment` is what ``fcsitl identify`` runs per axis (and the accuracy and
coverage tools run per seeded sweep); :func:`time_check` simulates the fitted model on a
segment's measured command and compares it with the measured rate (Theil's inequality
coefficient, CIFER's time-domain metric: TIC <= 0.25-0.3 is a good fit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal as sg
from numpy.typing import NDArray

from .fit import Fit, Servo, fit
from .freqresp import FrequencyResponse, composite, log_grid
from .readers import Segment

Array = NDArray[np.float64]
#: analysis frequencies per sweep band
N_FREQ = 60
#: TIC at or below which the time-domain check passes
TIC_MAX = 0.3


@dataclass
class TimeCheck:
    """The fitted model flown on a segment's measured command."""

    t: Array
    y: Array  #: measured rate (mean and trend removed) [rad/s]
    y_model: Array  #: the model's rate [rad/s]
    tic: float  #: Theil's inequality coefficient (0 perfect, 1 useless)
    r2: float  #: coefficient of determination
    rms_rad_s: float
    held_out: bool  #: the segment was not used by the fit
    segment: int


@dataclass
class AxisResult:
    """One axis's identification."""

    segment: Segment
    fr: FrequencyResponse  #: the whole band (coherent or not)
    fit: Fit
    band_hz: tuple[float, float]
    check: TimeCheck | None = None


def sweep_band(seg: Segment, f_band: tuple[float, float] | None) -> tuple[float, float]:
    """The analysis band [Hz]: the sweep's own (when the log says it) within what the record
    and the sample rate allow (two periods in half the record; a fifth of the sample rate)."""
    lo_rec = 4.0 / seg.duration_s
    hi_rate = 0.2 / seg.dt
    lo, hi = f_band if f_band is not None else (lo_rec, hi_rate)
    return max(lo, lo_rec), min(hi, hi_rate)


def identify_segment(seg: Segment, servo: Servo) -> AxisResult:
    """Frequency response and fit of one segment (raises ValueError when it cannot be fitted)."""
    lo, hi = sweep_band(seg, seg.f_band)
    if not hi > 1.5 * lo:
        raise ValueError(f"the sweep's band {lo:.3g}-{hi:.3g} Hz is too narrow to identify")
    fr = composite(seg.r, seg.u, seg.y, seg.dt, log_grid(lo, hi, N_FREQ))
    return AxisResult(seg, fr, fit(fr, servo, seg.dt), (lo, hi))


def _detrend(x: Array) -> Array:
    return np.asarray(sg.detrend(x, type="linear"))


def time_check(f: Fit, seg: Segment, *, held_out: bool) -> TimeCheck:
    """Fly the fitted model on ``seg.u`` (exact ZOH discretization; the delay as whole samples
    plus the fraction by linear interpolation of the command); mean and trend removed."""
    wn, zeta, k, tau = (f.values[i] for i in range(4))
    num = np.array([k * wn**2])
    den = np.array([1.0, 2.0 * zeta * wn, wn**2])
    s = f.servo
    if s.kind == "first_order":
        num, den = np.polymul(num, [s.bandwidth_rad_s]), np.polymul(den, [1.0, s.bandwidth_rad_s])
    elif s.kind == "second_order":
        num = np.polymul(num, [s.wn_rad_s**2])
        den = np.polymul(den, [1.0, 2.0 * s.zeta * s.wn_rad_s, s.wn_rad_s**2])
    elif s.kind == "fit":
        ws = f.values[4]
        num, den = np.polymul(num, [ws]), np.polymul(den, [1.0, ws])
    dt = seg.dt
    a, b, c, d = sg.tf2ss(num / den[0], den / den[0])
    sysd = sg.cont2discrete((a, b, c, d), dt, method="zoh")
    u = seg.u - seg.u[0]
    m = tau / dt
    whole = int(np.floor(m))
    frac = m - whole
    ud = np.concatenate([np.zeros(whole + 1), u])[: len(u) + 1]
    ud = (1.0 - frac) * ud[1:] + frac * ud[:-1]
    _, yout, _ = sg.dlsim((sysd[0], sysd[1], sysd[2], sysd[3], dt), ud)
    y_model = _detrend(np.ravel(yout))
    y = _detrend(seg.y)
    skip = min(len(y) // 10, int(round(1.0 / dt)))  # the model's start-up transient
    e = y[skip:] - y_model[skip:]
    ym = y_model[skip:]
    yy = y[skip:]
    rms = float(np.sqrt(np.mean(e**2)))
    tic = rms / (float(np.sqrt(np.mean(yy**2))) + float(np.sqrt(np.mean(ym**2))) + 1e-300)
    r2 = 1.0 - float(np.sum(e**2)) / max(float(np.sum((yy - yy.mean()) ** 2)), 1e-300)
    return TimeCheck(seg.t[skip:], yy, ym, tic, r2, rms, held_out, seg.index)


__all__ = ["N_FREQ", "TIC_MAX", "AxisResult", "TimeCheck", "identify_segment", "sweep_band", "time_check"]
