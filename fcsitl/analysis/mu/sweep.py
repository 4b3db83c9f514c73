"""µ over frequency: both bounds at one frequency, the frequency response of a state-space model on a
grid (one factorization reused), sweeps, and the peak refined between grid points.
"""

from __future__ import annotations

from collections.abc import Callable

import control as ct
import numpy as np

from ...errors import FcsitlError
from .blocks import RP_BLOCKS, parse_blocks
from .lower import det_check, mu_lower, power_lower_batch
from .rank_one import all_rank_one, rank_one_lp
from .upper import mu_upper, scaled_upper_bound
from .vertex import vertex_lower_batch


def mu_bounds(M, blocks=RP_BLOCKS, *, polish: bool = False, seed: int = 0) -> dict:
    """Upper and lower bound at one frequency.

    Returns a dict ``upper, lower, d, g, delta, det`` (``det = |det(I - M Δ)|``)."""
    up = mu_upper(M, blocks)
    lo, D = mu_lower(M, blocks, polish=polish, seed=seed)
    return {
        "upper": up.value,
        "lower": lo,
        "d": up.d,
        "g": up.g,
        "delta": D,
        "det": det_check(M, D) if D is not None else None,
    }


class FrequencyResponder:
    """Frequency response of one state-space system at any frequencies, on matrices.

    The Hessenberg form ``A = Q H Qᵀ`` is computed once; each call solves
    ``(jω I − H) X = Qᵀ B`` for a batch of frequencies at once (numpy's batched LU), so repeated
    single-frequency evaluations (peak refinement) cost one small solve each and no
    python-control objects.

    Parameters
    ----------
    sys : control.StateSpace or tuple
        The system, or its ``(A, B, C, D)`` matrices (continuous time).
    """

    def __init__(self, sys):
        import scipy.linalg as la

        if isinstance(sys, tuple):
            A, B, C, D = (np.asarray(X, float) for X in sys)
        else:
            A, B, C, D = (np.asarray(X, float) for X in (sys.A, sys.B, sys.C, sys.D))
        self.D = D
        self.n = A.shape[0]
        if self.n:
            self.H, Qh = la.hessenberg(A, calc_q=True)
            self.Bh = Qh.T @ B
            self.Ch = C @ Qh
        else:
            self.H = A
            self.Bh = B
            self.Ch = C

    def __call__(self, omega) -> np.ndarray:
        """Response ``(nf, ny, nu)`` at ``s = jω`` for the frequencies ``omega`` [rad/s]."""
        omega = np.atleast_1d(np.asarray(omega, float))
        nf = omega.size
        if self.n == 0:
            return np.broadcast_to(self.D.astype(complex), (nf,) + self.D.shape).copy()
        out = np.empty((nf,) + self.D.shape, dtype=complex)
        eye = np.eye(self.n)
        for k0 in range(0, nf, 256):
            w = omega[k0 : k0 + 256]
            X = np.linalg.solve(
                1j * w[:, None, None] * eye - self.H, np.broadcast_to(self.Bh, (w.size,) + self.Bh.shape)
            )
            out[k0 : k0 + w.size] = self.Ch @ X + self.D
        return out

    def at(self, w: float) -> np.ndarray:
        """Response ``(ny, nu)`` at one frequency ``w`` [rad/s]."""
        if self.n == 0:
            return self.D.astype(complex)
        X = np.linalg.solve(1j * w * np.eye(self.n) - self.H, self.Bh)
        return self.Ch @ X + self.D


def frequency_response(sys: ct.StateSpace, omega) -> np.ndarray:
    """Frequency response ``(nf, ny, nu)`` at ``s = jω`` (ω in rad/s) by Hessenberg solves
    (:class:`FrequencyResponder`)."""
    return FrequencyResponder(sys)(omega)


def mu_sweep(Mf: np.ndarray, blocks, *, lower: bool = True, exact_rank_one: bool = True) -> dict:
    """µ bounds on a frequency grid.

    Parameters
    ----------
    Mf : (nf, p, m) complex
        Frequency response (see :func:`frequency_response`).
    blocks : block structure
    lower : bool
        Also compute the power-iteration lower bound.
    exact_rank_one : bool
        For all-real structures with rank-one M, use the exact formula for both bounds (the
        D-G upper bound is exact for rank-one matrices) instead of calling AB13MD.

    Returns
    -------
    dict with ``upper``, ``lower`` (arrays (nf,)), ``method`` (str).
    """
    blocks = parse_blocks(blocks)
    nf = Mf.shape[0]
    allreal = all(b.kind == "real" for b in blocks)
    if allreal and exact_rank_one and all_rank_one(Mf):
        mu, _ = rank_one_lp(np.einsum("kii->ki", Mf))
        return {"upper": mu, "lower": mu.copy(), "method": "exact (rank-one M, real parameters)"}
    up = np.array([mu_upper(Mf[k], blocks).value for k in range(nf)])
    lo = np.zeros(nf)
    if lower:
        lo, _ = power_lower_batch(Mf, blocks, n_starts=1)
        lo = np.maximum(lo, vertex_lower_batch(Mf, blocks)[0])
    return {"upper": up, "lower": lo, "method": "AB13MD upper; power-iteration and real-vertex lower"}


def upper_peak(
    resp: FrequencyResponder, omega, blocks, *, rtol: float = 1e-5, n_peaks: int = 3
) -> tuple[float, float, np.ndarray]:
    """Peak over frequency of the AB13MD upper bound of a closed loop, refined between grid points.

    AB13MD at every grid frequency, then Brent's method (:func:`refine_peak` ``method='brent'``)
    on the brackets of the ``n_peaks`` largest local maxima. A secondary bracket
    ``[ω_{k-1}, ω_{k+1}]`` is skipped when it provably cannot hold a higher AB13MD value: the
    scalings AB13MD found at ``ω_{k-1}``, ``ω_k`` and ``ω_{k+1}`` each certify an upper bound on
    the whole bracket (:func:`scaled_upper_bound`); their pointwise minimum, maximized over the
    bracket (33 points, then golden section), plus 1e-5 (AB13MD's own values were found up to
    6e-7 above such certified bounds, its optimization having a tolerance) is below the best
    peak found.

    Parameters
    ----------
    resp : FrequencyResponder
        The closed loop M.
    omega : (nf,) array, rad/s
    blocks : block structure
    rtol : float
        Relative frequency accuracy of the peak.
    n_peaks : int

    Returns
    -------
    (peak, peak_frequency_rad_s, upper_curve) : (float, float, (nf,) array)
    """
    blocks = parse_blocks(blocks)
    omega = np.asarray(omega, float)
    nf = len(omega)
    Mf = resp(omega)
    ups = [mu_upper(Mf[k], blocks) for k in range(nf)]
    up = np.array([u.value for u in ups])

    def bracket_bound(k, w_lo, w_hi):
        nbr = [j for j in (k - 1, k, k + 1) if 0 <= j < nf]

        def beta(w):
            Z = resp(np.atleast_1d(w))
            return np.min([scaled_upper_bound(Z, blocks, ups[j]) for j in nbr], axis=0)

        x = np.linspace(np.log(w_lo), np.log(w_hi), 33)
        b = beta(np.exp(x))
        j = int(np.argmax(b))
        lo, hi = x[max(j - 1, 0)], x[min(j + 1, len(x) - 1)]
        best = float(b[j])
        gr = (np.sqrt(5) - 1) / 2
        for _ in range(12):  # golden section on the sampled maximum's bracket
            x1, x2 = hi - gr * (hi - lo), lo + gr * (hi - lo)
            f1, f2 = beta(np.exp([x1, x2]))
            best = max(best, float(f1), float(f2))
            if f1 >= f2:
                hi = x2
            else:
                lo = x1
        return best * (1 + 1e-5)

    peak, w_pk = refine_peak(
        lambda w: mu_upper(resp.at(w), blocks).value,
        omega,
        up,
        rtol=rtol,
        n_peaks=n_peaks,
        method="brent",
        bracket_bound=bracket_bound,
    )
    return peak, w_pk, up


def refine_peak(
    f: Callable[[float], float],
    omega: np.ndarray,
    values: np.ndarray,
    *,
    n_peaks: int = 3,
    rtol: float = 1e-5,
    method: str = "golden",
    bracket_bound: Callable[[int, float, float], float] | None = None,
) -> tuple[float, float]:
    """Refine the maximum of ``f(ω)`` around the largest local maxima of gridded ``values``.

    Parameters
    ----------
    f : callable
        ``f(ω)`` for one frequency [rad/s].
    omega : (nf,) array
        Increasing grid [rad/s] on which ``values = f(omega)`` were computed.
    values : (nf,) array
    n_peaks : int
        The brackets ``[ω_{k-1}, ω_{k+1}]`` of the ``n_peaks`` largest local maxima are searched,
        largest first.
    rtol : float
        Relative frequency accuracy (width of the final bracket in log ω).
    method : {'golden', 'brent'}
        'golden': golden-section search in log ω until the bracket is below ``rtol``
        (robust on cusps; ~20 evaluations per bracket). 'brent': Brent's bounded minimizer
        (scipy ``minimize_scalar(method='bounded')``, parabolic steps with golden-section
        safeguards, ``xatol = rtol``): ~8 evaluations on a smooth peak.
    bracket_bound : callable, optional
        ``bracket_bound(k, ω_lo, ω_hi)``: an upper bound of ``f`` on the bracket of grid index
        ``k``. A bracket whose bound is below the best value found so far is not searched (it
        cannot hold the peak).

    Returns
    -------
    (peak_value, peak_frequency_rad_s) : (float, float)
        The best of the grid and the refinements.
    """
    omega = np.asarray(omega, float)
    values = np.asarray(values, float)
    nf = omega.size
    if method not in ("golden", "brent"):
        raise FcsitlError(f"refine_peak: method must be 'golden' or 'brent', got {method!r}")
    loc = [
        k for k in range(nf) if (k == 0 or values[k] >= values[k - 1]) and (k == nf - 1 or values[k] >= values[k + 1])
    ]
    loc = sorted(loc, key=lambda k: -values[k])[:n_peaks]
    best_v = float(values.max())
    best_w = float(omega[int(values.argmax())])
    gr = (np.sqrt(5) - 1) / 2
    for k in loc:
        lo = np.log(omega[max(k - 1, 0)])
        hi = np.log(omega[min(k + 1, nf - 1)])
        if hi - lo <= 0:
            continue
        if bracket_bound is not None and k != loc[0]:
            if bracket_bound(k, float(np.exp(lo)), float(np.exp(hi))) < best_v:
                continue
        if method == "brent":
            from scipy.optimize import minimize_scalar

            r = minimize_scalar(lambda x: -f(np.exp(x)), bounds=(lo, hi), method="bounded", options={"xatol": rtol})
            if -r.fun > best_v:
                best_v, best_w = float(-r.fun), float(np.exp(r.x))
            continue
        x1 = hi - gr * (hi - lo)
        x2 = lo + gr * (hi - lo)
        f1, f2 = f(np.exp(x1)), f(np.exp(x2))
        while hi - lo > rtol:
            if f1 >= f2:
                hi, x2, f2 = x2, x1, f1
                x1 = hi - gr * (hi - lo)
                f1 = f(np.exp(x1))
            else:
                lo, x1, f1 = x1, x2, f2
                x2 = lo + gr * (hi - lo)
                f2 = f(np.exp(x2))
        for x, v in ((x1, f1), (x2, f2)):
            if v > best_v:
                best_v, best_w = float(v), float(np.exp(x))
    return best_v, best_w
