"""The rate model fitted to a frequency response by the CIFER cost, with its uncertainty. Pure.

Model (per axis, from the actuator command to the body rate)::

    G(s) = K wn^2 / (s^2 + 2 zeta wn s + wn^2)  *  servo(s)  *  exp(-tau s)  *  ZOH(s)

``servo`` is known (``first_order`` ``ws / (s + ws)``, ``second_order``, ``ideal``) or its
first-order bandwidth is fitted (``fit``); ``ZOH(s) = (1 - exp(-s T)) / (s T)`` is the
sample-and-hold of the logged command at the log's rate (so ``tau`` is the plant's own delay).

Cost (Tischler and Remple; the reference anchors' "CIFER practice")::

    J = (20 / n) sum_k W_g(k) [ W_g (|H| - |G|)_dB^2 + W_p (angle H - angle G)_deg^2 ]
    W_g = 1, W_p = 0.01745, W_gamma = [1.58 (1 - exp(-g2))]^2

over the frequencies with coherence >= 0.6; minimized by ``scipy.optimize.least_squares``
from several starts. Guidelines: J <= 100 acceptable (<= 50: nearly indistinguishable), the
Cramer-Rao bound <= 20 % and the insensitivity <= 10 % of each parameter.

Uncertainty. The data's random error per frequency (from the coherence, :mod:`.freqresp`) is
``sigma_dB = 8.686 eps``, ``sigma_deg = 57.3 eps``; neighbouring frequencies closer than the
window's resolution share data, so each point counts ``c = min(1, spacing / resolution)`` of an
independent one (its variance divided by ``c``). The estimate's covariance is the sandwich of
the CIFER-weighted least squares, ``B^-1 A^T W S W A B^-1`` with ``B = A^T W A``, inflated by
the reduced chi-square when the fit's residuals exceed the random error (a model that does not
fit says so in wider intervals). Cramer-Rao bound = the square root of its diagonal;
insensitivity = ``1 / sqrt(F_ii)`` with ``F = A^T S^-1 A`` (the change of one parameter alone
that the data notice). 95 % intervals: value +/- 1.96 CR.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from .freqresp import COHERENCE_MIN, FrequencyResponse

Array = NDArray[np.float64]

W_G = 1.0
W_P = 0.01745
#: CIFER's normalization of the cost (20 frequency points)
N_REF = 20.0
J_ACCEPT = 100.0
CR_MAX_PCT = 20.0
INSENS_MAX_PCT = 10.0
#: |correlation| above which two parameters are reported as not separable
CORR_WARN = 0.95
Z95 = 1.959963984540054
SERVOS = ("first_order", "second_order", "ideal", "fit")
DB = 20.0 / math.log(10.0)


@dataclass(frozen=True)
class Servo:
    """The servo in the model: ``kind`` in :data:`SERVOS`; ``bandwidth_rad_s`` (first order),
    ``wn_rad_s``, ``zeta`` (second order)."""

    kind: str = "ideal"
    bandwidth_rad_s: float = 0.0
    wn_rad_s: float = 0.0
    zeta: float = 0.0


@dataclass
class Fit:
    """A fitted model and its statistics (SI units; ``names`` orders the arrays)."""

    names: tuple[str, ...]
    values: Array
    cr: Array  #: Cramer-Rao bounds (standard deviations)
    insensitivity: Array
    correlation: Array
    cost: float  #: CIFER J
    n_points: int
    band_hz: tuple[float, float]
    servo: Servo
    sample_s: float
    chi2_scale: float  #: reduced chi-square inflation applied to the covariance (>= 1)
    warnings: list[str] = field(default_factory=list)
    starts: int = 0

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])

    def ci95(self, name: str) -> tuple[float, float]:
        """The 95 % interval (value +/- 1.96 CR; every parameter is positive, so not below 0)."""
        i = self.names.index(name)
        return max(float(self.values[i] - Z95 * self.cr[i]), 0.0), float(self.values[i] + Z95 * self.cr[i])

    def cr_pct(self, name: str) -> float:
        i = self.names.index(name)
        return float(100.0 * self.cr[i] / abs(self.values[i])) if self.values[i] else math.inf

    def insens_pct(self, name: str) -> float:
        i = self.names.index(name)
        return float(100.0 * self.insensitivity[i] / abs(self.values[i])) if self.values[i] else math.inf

    @property
    def acceptable(self) -> bool:
        """Within CIFER's guidelines: J <= 100 and no warning."""
        return self.cost <= J_ACCEPT and not self.warnings


PARAM_NAMES = ("natural_frequency_rad_s", "damping", "dc_gain", "delay_s")


def model(theta: Array, w: Array, servo: Servo, sample_s: float) -> NDArray[np.complex128]:
    """The model's frequency response at ``w`` [rad/s] for ``theta`` = (wn, zeta, K, tau[, ws])."""
    wn, zeta, k, tau = theta[0], theta[1], theta[2], theta[3]
    s = 1j * w
    g = k * wn**2 / (s**2 + 2.0 * zeta * wn * s + wn**2) * np.exp(-s * tau)
    if servo.kind == "first_order":
        g = g * servo.bandwidth_rad_s / (s + servo.bandwidth_rad_s)
    elif servo.kind == "second_order":
        g = g * servo.wn_rad_s**2 / (s**2 + 2.0 * servo.zeta * servo.wn_rad_s * s + servo.wn_rad_s**2)
    elif servo.kind == "fit":
        g = g * theta[4] / (s + theta[4])
    if sample_s > 0:
        g = g * (1.0 - np.exp(-s * sample_s)) / (s * sample_s)
    return np.asarray(g)


def _errors(theta: Array, fr: FrequencyResponse, servo: Servo, sample_s: float) -> Array:
    """Magnitude [dB] and phase [deg] errors, stacked (2 n)."""
    g = model(theta, 2.0 * np.pi * fr.f_hz, servo, sample_s)
    ratio = fr.h / g
    return np.concatenate([DB * np.log(np.abs(ratio)), np.degrees(np.angle(ratio))])


def cifer_weights(coherence: Array) -> Array:
    """CIFER's coherence weighting ``W_gamma = [1.58 (1 - exp(-g2))]^2``."""
    return (1.58 * (1.0 - np.exp(-coherence))) ** 2


def coherent(fr: FrequencyResponse, g2_min: float = COHERENCE_MIN) -> FrequencyResponse:
    """The frequencies with coherence >= ``g2_min``, the coherent band's contiguous part around
    its largest run (isolated coherent points at the band's edges are noise)."""
    ok = (fr.coherence >= g2_min) & np.isfinite(fr.eps)
    if not ok.any():
        return fr.select(ok)
    # the longest run of coherent points
    best = (0, 0)
    i = 0
    n = len(ok)
    while i < n:
        if ok[i]:
            j = i
            while j < n and ok[j]:
                j += 1
            if j - i > best[1] - best[0]:
                best = (i, j)
            i = j
        else:
            i += 1
    mask = np.zeros(n, bool)
    mask[best[0] : best[1]] = True
    return fr.select(mask)


def _starts(fr: FrequencyResponse, servo: Servo) -> list[Array]:
    f = fr.f_hz
    k0 = float(np.median(np.abs(fr.h[: max(3, len(f) // 8)])))
    wns = np.geomspace(2 * np.pi * f[0] * 1.2, 2 * np.pi * f[-1] / 1.5, 5)
    out = []
    for wn in wns:
        for z in (0.15, 0.5):
            th = [wn, z, max(k0, 1e-3), 0.005]
            if servo.kind == "fit":
                th.append(2 * np.pi * f[-1])
            out.append(np.array(th))
    return out


def fit(fr_all: FrequencyResponse, servo: Servo, sample_s: float, *, g2_min: float = COHERENCE_MIN) -> Fit:
    """Fit the rate model to the coherent part of ``fr_all``.

    Raises
    ------
    ValueError
        Fewer than 8 coherent frequencies (the message says the band and the best coherence).
    """
    fr = coherent(fr_all, g2_min)
    n = len(fr.f_hz)
    if n < 8:
        best = float(np.max(fr_all.coherence)) if len(fr_all.coherence) else 0.0
        raise ValueError(
            f"only {n} frequencies with coherence >= {g2_min:g} (best {best:.2f}); the sweep is too noisy or too short"
        )
    if servo.kind not in SERVOS:
        raise ValueError(f"unknown servo model {servo.kind!r}")
    names = PARAM_NAMES + (("servo_bandwidth_rad_s",) if servo.kind == "fit" else ())
    wg = cifer_weights(fr.coherence)
    wres = np.sqrt(N_REF / n * np.concatenate([wg * W_G, wg * W_P]))
    lo = [0.05, 0.003, 1e-6, 0.0] + ([0.5] if servo.kind == "fit" else [])
    hi = [5000.0, 5.0, 1e6, 0.5] + ([1e4] if servo.kind == "fit" else [])

    def res(th: Array) -> Array:
        return wres * _errors(th, fr, servo, sample_s)

    best_r = None
    starts = _starts(fr, servo)
    for th0 in starts:
        th0 = np.clip(th0, np.array(lo) * 1.0001, np.array(hi) * 0.9999)
        r = least_squares(res, th0, bounds=(lo, hi), x_scale="jac", method="trf")
        if best_r is None or r.cost < best_r.cost:
            best_r = r
    assert best_r is not None
    theta = best_r.x
    cost = float(np.sum(best_r.fun**2))
    # -------- uncertainty: sandwich covariance of the weighted least squares
    a = _jacobian(theta, fr, servo, sample_s)
    sig = np.concatenate([DB * fr.eps, np.degrees(fr.eps)])
    spacing = np.gradient(fr.f_hz)
    c = np.clip(spacing / np.maximum(fr.resolution_hz, 1e-12), 1e-3, 1.0)
    var = sig**2 / np.concatenate([c, c])
    w = wres**2
    b = a.T @ (w[:, None] * a)
    meat = a.T @ ((w**2 * var)[:, None] * a)
    binv = np.linalg.pinv(b)
    cov = binv @ meat @ binv
    e = _errors(theta, fr, servo, sample_s)
    chi2 = float(np.sum(e**2 / var))
    dof = max(2.0 * float(np.sum(c)) - len(theta), 1.0)
    scale = max(1.0, chi2 / dof)
    cov = cov * scale
    cr = np.sqrt(np.maximum(np.diag(cov), 0.0))
    fisher = a.T @ (a / var[:, None])
    insens = 1.0 / np.sqrt(np.maximum(np.diag(fisher), 1e-300))
    d = np.where(cr > 0, cr, 1.0)
    corr = cov / np.outer(d, d)
    out = Fit(
        names=names,
        values=theta,
        cr=cr,
        insensitivity=insens,
        correlation=corr,
        cost=cost,
        n_points=n,
        band_hz=(float(fr.f_hz[0]), float(fr.f_hz[-1])),
        servo=servo,
        sample_s=sample_s,
        chi2_scale=scale,
        starts=len(starts),
    )
    out.warnings.extend(_warnings(out))
    return out


def _jacobian(theta: Array, fr: FrequencyResponse, servo: Servo, sample_s: float) -> Array:
    """d errors / d theta by central differences (relative steps; the delay absolute)."""
    cols = []
    for i in range(len(theta)):
        h = 1e-6 * max(abs(theta[i]), 1e-3) if i != 3 else 1e-7
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        cols.append((_errors(tp, fr, servo, sample_s) - _errors(tm, fr, servo, sample_s)) / (2 * h))
    return np.column_stack(cols)


def _warnings(f: Fit) -> list[str]:
    out = []
    if f.cost > J_ACCEPT:
        out.append(f"cost J = {f.cost:.0f} > {J_ACCEPT:.0f}: the model does not fit the data (CIFER guideline)")
    for i, name in enumerate(f.names):
        if name == "delay_s" and f.values[i] < 2.0 * f.cr[i]:
            continue  # a delay near zero: its percentage means nothing
        if f.cr_pct(name) > CR_MAX_PCT:
            out.append(f"{name}: Cramer-Rao bound {f.cr_pct(name):.0f} % > {CR_MAX_PCT:.0f} %")
    for i in range(len(f.names)):
        for j in range(i + 1, len(f.names)):
            if abs(f.correlation[i, j]) > CORR_WARN:
                out.append(
                    f"{f.names[i]} and {f.names[j]} cannot be separated (correlation {f.correlation[i, j]:+.2f})"
                )
    return out


__all__ = [
    "CR_MAX_PCT",
    "INSENS_MAX_PCT",
    "J_ACCEPT",
    "PARAM_NAMES",
    "SERVOS",
    "Fit",
    "Servo",
    "cifer_weights",
    "coherent",
    "fit",
    "model",
]
