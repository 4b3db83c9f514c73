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
    lo, hi = f_band if f_band is not None else excited_band(seg)
    return max(lo, lo_rec), min(hi, hi_rate)


def excited_band(seg: Segment) -> tuple[float, float]:
    """Where the injected signal has power (a log that does not say the sweep's band, PX4's):
    the frequencies whose Welch spectrum of ``r`` is within 20 dB of its peak [Hz]."""
    n = min(len(seg.r), int(round(8.0 / seg.dt)))
    f, p = sg.welch(seg.r - np.mean(seg.r), fs=1.0 / seg.dt, nperseg=n)
    on = np.flatnonzero(p >= 0.01 * p.max())
    if len(on) < 2:
        raise ValueError("the injected signal has no excited band (a constant signal)")
    return float(max(f[on[0]], f[1])), float(f[on[-1]])


def identify_segment(seg: Segment, servo: Servo) -> AxisResult:
    """Frequency response and fit of one segment (raises ValueError when it cannot be fitted).

    BLAS runs single-threaded here: the products are small, and on a loaded 2-core machine
    OpenBLAS's threads made one window's product 200x slower (3 s instead of 14 ms, measured)."""
    from threadpoolctl import threadpool_limits

    lo, hi = sweep_band(seg, seg.f_band)
    if not hi > 1.5 * lo:
        raise ValueError(f"the sweep's band {lo:.3g}-{hi:.3g} Hz is too narrow to identify")
    with threadpool_limits(1):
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
