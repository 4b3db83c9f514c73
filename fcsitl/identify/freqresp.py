"""Frequency response from a sweep: composite windows, closed-loop estimate, coherence. Pure.

CIFER practice (Tischler and Remple, *Aircraft and Rotorcraft System Identification*, 2nd ed.,
ch. 7-8, as summarized in the reference anchors):

* spectra are averaged over overlapping Hann-windowed segments, for several window lengths;
* for data flown in closed loop the plant's response from the actuator command ``u`` to the
  rate ``y`` is estimated through the injected signal ``r``, ``G = G_ry / G_ru = S_ry / S_ru``,
  so that the noise fed back into ``u`` does not bias it (the direct ``S_uy / S_uu`` would);
* the random error of each window's estimate is ``eps = 0.74 sqrt(1 - g2) / (|g| sqrt(2 n_r))``
  (g2 the coherence, n_r the record length over the window length); the windows are combined per frequency by
  inverse-variance weighting of their estimates (the composite window), which keeps the long
  windows' resolution at low frequency and the short windows' averaging at high frequency.

For the closed-loop estimate the coherence shown is that of the two-step estimate,
``g2 = g2_ry * g2_ru`` (weighted over the windows like the estimate), and its random error adds
both steps' variances. Spectra are evaluated
directly at the analysis frequencies (a windowed DFT per segment), no interpolation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: CIFER's lowest usable coherence for fitting
COHERENCE_MIN = 0.6
#: Hann window's equivalent noise bandwidth [bins]: resolution of a window of length T is 1.5/T
HANN_ENBW = 1.5
#: segment overlap of every window
OVERLAP = 0.5
#: CIFER's random-error factor for overlapped windows (eps = 0.74 sqrt(1 - g2) / (|g| sqrt(2 n_r)))
RANDOM_ERROR_FACTOR = 0.74
#: a window is used at a frequency only with at least this many periods in it
MIN_PERIODS = 2.0


@dataclass(frozen=True)
class FrequencyResponse:
    """An estimated frequency response on a grid.

    Attributes
    ----------
    f_hz : array
        Frequencies [Hz].
    h : complex array
        The estimate ``y / u`` at each frequency.
    coherence : array
        Its coherence (0..1).
    eps : array
        Its normalized random error (relative standard deviation of ``|h|``; ``eps`` rad in phase).
    resolution_hz : array
        Frequency resolution of the window that carries most weight at each frequency [Hz].
    """

    f_hz: Array
    h: NDArray[np.complex128]
    coherence: Array
    eps: Array
    resolution_hz: Array

    def mag_db(self) -> Array:
        return 20.0 * np.log10(np.abs(self.h))

    def phase_deg(self) -> Array:
        return np.degrees(np.unwrap(np.angle(self.h)))

    def select(self, mask: NDArray[np.bool_]) -> FrequencyResponse:
        return FrequencyResponse(
            self.f_hz[mask], self.h[mask], self.coherence[mask], self.eps[mask], self.resolution_hz[mask]
        )


def _spectra(sigs: Array, dt: float, n_win: int, f_hz: Array) -> tuple[NDArray[np.complex128], int]:
    """Averaged auto/cross spectra of the rows of ``sigs`` (r, u, y) at ``f_hz`` for windows of
    ``n_win`` samples: returns ``S[i, j, k]`` = <X_i* X_j> at f_k and the number of segments."""
    n = sigs.shape[1]
    step = max(1, int(round(n_win * (1.0 - OVERLAP))))
    starts = np.arange(0, n - n_win + 1, step)
    w = np.hanning(n_win)
    tt = np.arange(n_win) * dt
    e = np.exp(-2j * np.pi * np.outer(tt, f_hz)) * w[:, None]  # (n_win, F)
    idx = starts[:, None] + np.arange(n_win)[None, :]  # (n_seg, n_win)
    x = np.stack([s[idx] - s[idx].mean(axis=1, keepdims=True) for s in sigs])  # (3, n_seg, n_win)
    x2 = x.reshape(-1, n_win)  # real matrix products (BLAS): a float @ complex product is not
    xf = (x2 @ np.ascontiguousarray(e.real) + 1j * (x2 @ np.ascontiguousarray(e.imag))).reshape(3, len(starts), -1)
    s = np.einsum("isk,jsk->ijk", np.conj(xf), xf) / len(starts)
    return s, len(starts)


def composite(
    r: Array, u: Array, y: Array, dt: float, f_hz: Array, windows_s: tuple[float, ...] | None = None
) -> FrequencyResponse:
    """The closed-loop estimate ``G = S_ry / S_ru`` of ``y / u`` at ``f_hz``, composite windows.

    Parameters
    ----------
    r, u, y : array
        Injected signal, actuator command and measured rate, sampled every ``dt`` [s].
    f_hz : array
        Analysis frequencies [Hz].
    windows_s : tuple of float, optional
        Window lengths [s]; default :func:`default_windows`. A window is used only at
        frequencies with at least :data:`MIN_PERIODS` periods in it.
    """
    n = len(y)
    t_rec = n * dt
    if windows_s is None:
        windows_s = default_windows(t_rec)
    sigs = np.vstack([r, u, y]).astype(float)
    f_hz = np.asarray(f_hz, float)
    num = np.zeros(len(f_hz), complex)
    wsum = np.zeros(len(f_hz))
    cohsum = np.zeros(len(f_hz))
    best_w = np.zeros(len(f_hz))
    best_res = np.full(len(f_hz), np.nan)
    for tw in windows_s:
        n_win = int(round(tw / dt))
        if n_win < 16 or n_win > n:
            continue
        s, _n_seg = _spectra(sigs, dt, n_win, f_hz)
        srr, suu, syy = s[0, 0].real, s[1, 1].real, s[2, 2].real
        sru, sry = s[0, 1], s[0, 2]
        g2_ru = np.clip(np.abs(sru) ** 2 / np.maximum(srr * suu, 1e-300), 1e-12, 1.0)
        g2_ry = np.clip(np.abs(sry) ** 2 / np.maximum(srr * syy, 1e-300), 1e-12, 1.0)
        h = sry / np.where(np.abs(sru) > 0, sru, 1e-300)
        n_r = t_rec / (n_win * dt)  # Tischler's n_r: record length over window length
        var = sum(RANDOM_ERROR_FACTOR**2 * (1.0 - g) / (2.0 * g * n_r) for g in (g2_ru, g2_ry))
        ok = f_hz * (n_win * dt) >= MIN_PERIODS
        wgt = np.where(ok, 1.0 / np.maximum(var, 1e-16), 0.0)
        num += wgt * h
        wsum += wgt
        cohsum += wgt * g2_ru * g2_ry
        better = wgt > best_w
        best_w = np.where(better, wgt, best_w)
        best_res = np.where(better, HANN_ENBW / (n_win * dt), best_res)
    have = wsum > 0
    hc = np.asarray(num / np.where(have, wsum, 1.0), dtype=np.complex128)
    eps = np.where(have, 1.0 / np.sqrt(np.where(have, wsum, 1.0)), np.inf)
    coh = np.where(have, cohsum / np.where(have, wsum, 1.0), 0.0)
    return FrequencyResponse(f_hz, hc, coh, eps, best_res)


def default_windows(t_rec: float) -> tuple[float, ...]:
    """Five window lengths [s], halving from half the record (CIFER's longest), none below 1 s."""
    longest = t_rec / 2.0
    out = tuple(longest / 2.0**k for k in range(5) if longest / 2.0**k >= 1.0)
    return out or (t_rec / 4.0,)


def log_grid(f_lo: float, f_hi: float, n: int) -> Array:
    """``n`` log-spaced frequencies from ``f_lo`` to ``f_hi`` [Hz]."""
    return np.geomspace(f_lo, f_hi, n)


__all__ = ["COHERENCE_MIN", "FrequencyResponse", "composite", "log_grid"]
