"""µ-synthesis by D-K iteration (thesis chapter 5, MATLAB ``dkit``/``musyn``).

Each iteration is three named steps (as dkpy separates synthesis, D-scale fitting and µ):

1. **K step** (:func:`k_step`) — H∞ synthesis (γ bisection on SLICOT SB10FD with the achieved
   norm checked, then the central controller at ``(1 + gamma_rel)·γ_opt``) on the scaled plant
   ``diag(D(s), I) P diag(D(s)⁻¹, I)``;
2. **analysis** (:func:`analysis_step`) — µ upper bound of ``F_l(P, K)(jω)`` on the frequency
   grid with its pointwise D scalings (AB13MD); the peak is the iteration's "peak µ";
3. **D step** (:func:`d_step`) — each block's scaling ``d_i(ω)`` (normalized to the performance
   block) is fitted by a stable, minimum-phase rational ``D_i(s)``; the order of each fit is the
   lowest (≤ ``max_dorder``) whose fitted scaling keeps the scaled bound within ``fit_tol`` of
   the pointwise optimum.

The options are one :class:`DKOptions` (or its fields by name).

``mode='complex'`` treats the real parameters as complex scalars (what the thesis's ``dkit`` did;
MATLAB ``musyn``'s default); ``mode='mixed'`` takes the D scalings from the mixed real/complex
upper bound (the real blocks' G scalings are computed but not fitted — the K step sees D only),
and reports the mixed µ as the peak. In both modes the info also holds the mixed-µ peak.

The thesis's block structure (real δm, δc, δk and the 1×2 full performance block) is the default.

``polish=True`` adds a **µ-K polish** after the iterations (:func:`mu_k_polish`): the best D-K
controller, reduced to a low order, has its transfer-function coefficients optimized locally on
the real-parameter RP level sampled over the δ box; the polished controller is returned only if
its refined mixed-µ upper bound is lower. On the pitch axis D-K alone stalls at 1.0101 (its complex
µ is equalized at 1.01 while the real-δ µ has slack near the resonance); the polish reaches
0.975–0.977 (docs/mu.md §6, §8).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import control as ct
import numpy as np
import scipy.linalg
import slycot

from ..analysis.mu import RP_BLOCKS, complexified, frequency_response, mu_upper, parse_blocks
from ..errors import DesignError, FcsitlError

__all__ = [
    "DKOptions",
    "DKGrid",
    "DKState",
    "hinf_kstep",
    "fit_dscale",
    "scaled_plant",
    "mu_grid",
    "k_step",
    "analysis_step",
    "d_step",
    "dk_iteration",
    "QUICK",
    "design_options",
    "mixed_peak",
    "polish_and_judge",
    "mu_k_polish",
    "rightmost_pole_gradient",
    "canonical_realization",
    "lft_abcd",
    "format_row",
    "format_iterations",
]


def _linfnorm_abcd(A, B, C, D, tol: float = 1e-10) -> float:
    """L∞ norm of a continuous system on matrices (SLICOT AB13DD, called as
    :func:`control.linfnorm` calls it)."""
    if A.shape[0] == 0:
        return float(np.linalg.svd(D, compute_uv=False)[0])
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    jobd = "Z" if not np.any(D) else "D"
    return float(slycot.ab13dd("C", "I", "S", jobd, n, m, p, A, np.eye(n), B, C, D, tol)[0])


def _try_gamma(P_abcd, g, nmeas, ncon):
    """Central controller at γ (SB10FD) if it exists, stabilizes P and achieves ‖F_l‖∞ < γ.

    Returns ``(K_abcd or None, norm)``; everything on matrices (no python-control objects).
    """
    A, B, C, D = P_abcd
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    try:
        Ak, Bk, Ck, Dk, _ = slycot.sb10fd(n, m, p, ncon, nmeas, g, A, B, C, D)
    except Exception:
        return None, np.inf
    K = (Ak, Bk, Ck, Dk)
    Acl, Bcl, Ccl, Dcl = lft_abcd(P_abcd, K, nmeas, ncon)
    if Acl.shape[0] and np.max(np.linalg.eigvals(Acl).real) >= 0:
        return None, np.inf
    nrm = _linfnorm_abcd(Acl, Bcl, Ccl, Dcl)
    if not nrm < g * (1 + 1e-6):
        return None, nrm
    return K, nrm


def hinf_kstep(P: ct.StateSpace, nmeas: int = 1, ncon: int = 1, gamma_rel: float = 0.01, rel_tol: float = 2e-3):
    """H∞ controller for ``P`` near the optimal γ.

    γ is bisected (log scale, relative accuracy ``rel_tol``) on the test "SLICOT SB10FD returns a
    controller, the loop is stable and ‖F_l(P, K)‖∞ < γ" — SB10AD's own optimal γ is not used
    because with the thesis's ``D11 ≠ 0`` it reports a γ that its controller does not achieve
    (27.4 reported vs 66.5 achieved for the pitch plant; the optimum is ≈ 61.4). The controller
    returned is the central one at ``(1 + gamma_rel)`` times the smallest passing γ.

    Returns
    -------
    (K, gamma_achieved) : (control.StateSpace, float)
        ``gamma_achieved`` is ‖F_l(P, K)‖∞.

    Raises
    ------
    DesignError
        If no γ up to 1e8 passes (check D12/D21 rank and imaginary-axis zeros).
    """
    Pm = tuple(np.asarray(X, float) for X in (P.A, P.B, P.C, P.D))
    hi = 1.0
    K, nrm = _try_gamma(Pm, hi, nmeas, ncon)
    lo = 0.0
    while K is None:
        lo = hi
        hi *= 4.0
        if hi > 1e8:
            raise DesignError(
                "H∞ K step: no γ up to 1e8 passes; check D12/D21 rank and jω-axis zeros of the scaled plant"
            )
        K, nrm = _try_gamma(Pm, hi, nmeas, ncon)
    if lo == 0.0:
        lo = hi
        while lo > 1e-6:
            lo /= 4.0
            Kl, nl = _try_gamma(Pm, lo, nmeas, ncon)
            if Kl is None:
                break
            hi, K, nrm = lo, Kl, nl
        else:
            return ct.ss(*K), nrm
    while hi / lo - 1.0 > rel_tol:
        mid = np.sqrt(lo * hi)
        Km, nm = _try_gamma(Pm, mid, nmeas, ncon)
        if Km is None:
            lo = mid
        else:
            hi, K, nrm = mid, Km, nm
    if gamma_rel > 0:
        Kr, nr = _try_gamma(Pm, hi * (1 + gamma_rel), nmeas, ncon)
        if Kr is not None:
            return ct.ss(*Kr), nr
    return ct.ss(*K), nrm


def _logmag_params(p, w, n):
    """log|D(jω)| for the section parametrization (see :func:`fit_dscale`).

    ``p`` is one parameter vector (npar,) → (nf,), or a stack (k, npar) → (k, nf) computed
    with the same floating-point operations row by row (the finite-difference Jacobian of
    :func:`fit_dscale` evaluates its columns at once).
    """
    p = np.asarray(p, float)
    if p.ndim == 2:
        w = w[None, :]
        p = p.T[:, :, None]  # p[j] is the column (k, 1) of parameter j
    s = 1j * w
    val = np.full(np.broadcast_shapes(np.shape(p[0]), w.shape), p[0])
    k = 1
    if n % 2:
        z, q = np.exp(p[1]), np.exp(p[2])
        val += np.log(np.abs(s + z)) - np.log(np.abs(s + q))
        k = 3
    for _ in range(n // 2):
        wz, zz, wp, zp = (np.exp(p[k + i]) for i in range(4))
        val += np.log(np.abs(wz * wz - w * w + 2j * zz * wz * w)) - np.log(np.abs(wp * wp - w * w + 2j * zp * wp * w))
        k += 4
    return val


def _fd_jacobian(fun_rows, x0, f0, lb, ub, abs_step=None):
    """Forward-difference Jacobian with scipy's ``'2-point'`` steps and bound handling.

    Steps ``h = √ε·sign(x)·max(1, |x|)`` (sign +1 at 0), or the absolute ``abs_step`` where it
    moves ``x`` (as SLSQP asks for its constraints), flipped where ``x + h`` leaves the bounds
    and the reverse step fits, else shortened to the larger distance to a bound (as
    ``scipy.optimize._numdiff.approx_derivative`` does); the perturbed points are evaluated at
    once by ``fun_rows`` (k, npar) → (k, m). With ``f0=None`` the point itself is evaluated in
    the same call (first row). Returns (m, npar).
    """
    sign = (x0 >= 0).astype(float) * 2 - 1
    h = np.finfo(np.float64).eps ** 0.5 * sign * np.maximum(1.0, np.abs(x0))
    if abs_step is not None:
        h = np.where(((x0 + abs_step) - x0) == 0, h, abs_step)
    if not np.all((lb == -np.inf) & (ub == np.inf)):
        lower, upper = x0 - lb, ub - x0
        x = x0 + h
        violated = (x < lb) | (x > ub)
        fitting = np.abs(h) <= np.maximum(lower, upper)
        h = h.copy()
        h[violated & fitting] *= -1
        forward = (upper >= lower) & ~fitting
        h[forward] = upper[forward]
        backward = (upper < lower) & ~fitting
        h[backward] = -lower[backward]
    X = np.repeat(x0[None, :], x0.size, axis=0)
    idx = np.arange(x0.size)
    X[idx, idx] = x0 + h
    dx = (x0 + h) - x0
    if f0 is None:
        F = fun_rows(np.vstack([x0[None, :], X]))
        f0, F = F[0], F[1:]
    else:
        F = fun_rows(X)
    return ((F - f0[None, :]) / dx[:, None]).T


_SLSQP_EPS = float(np.sqrt(np.finfo(float).eps))  # scipy's SLSQP default ``eps``


def _slsqp_jacobian(fun_rows, x, bounds):
    """The constraint Jacobian SLSQP computes when it is given none, in one batched call.

    SLSQP differences a constraint by ``approx_derivative`` at ``x`` clipped to the bounds
    (``'2-point'``, absolute step √ε, the variables' bounds), calling it n + 1 times; here the
    point and its n perturbations are rows of one call of ``fun_rows`` (k, n) → (k, m): the
    same numbers. Returns (m, n), or (n,) for a single constraint (as ``approx_derivative``).
    """
    lb = np.array([b[0] for b in bounds], float)
    ub = np.array([b[1] for b in bounds], float)
    x = np.clip(np.asarray(x, float), lb, ub)
    J = _fd_jacobian(fun_rows, x, None, lb, ub, abs_step=_SLSQP_EPS)
    return J.ravel() if J.shape[0] == 1 else J


def rightmost_pole_gradient(matrices, x, rows=None):
    """Gradient of ``max over samples of max Re λ(A_j(x))`` at ``x``: the first-order sensitivity
    ``Re(wᴴ (∂A_j/∂x_i) v / (wᴴ v))`` of the rightmost eigenvalue over the samples, with its right
    and left eigenvectors ``v``, ``w`` (the polish's stability constraint).

    Parameters
    ----------
    matrices : callable
        ``matrices(x, samples)`` → (k, n, n) state matrices of the samples ``samples`` (all if
        None), or None where they do not exist. ∂A_j/∂x_i comes from forward differences of
        that one sample's matrix (√ε steps), which cost no eigenvalue problem; differencing the
        constraint itself costs one eigenvalue problem per sample and variable.
    x : (m,) array
    rows : callable, optional
        ``rows(X, j)`` → (len(X), n, n): sample ``j``'s matrix at every row of ``X`` in one call
        (the perturbed points); default: ``matrices`` once per row.

    Returns
    -------
    (m,) array or None
        None where the rightmost eigenvalue is not simple (its derivative does not exist) or a
        matrix does not exist; the caller differences the constraint then.
    """
    x = np.asarray(x, float)
    mats = matrices(x, None)
    if mats is None:
        return None
    j = int(np.argmax(np.linalg.eigvals(mats).real.max(axis=1)))
    lam, W, V = scipy.linalg.eig(mats[j], left=True, right=True)
    i = int(np.argmax(lam.real))
    v, w = V[:, i], W[:, i]
    wv = np.vdot(w, v)
    gap = np.min(np.abs(np.delete(lam, i) - lam[i])) if len(lam) > 1 else np.inf
    if abs(wv) < 1e-10 * np.linalg.norm(w) * np.linalg.norm(v) or gap < 1e-8 * max(1.0, abs(lam[i])):
        return None
    h = _SLSQP_EPS * np.maximum(1.0, np.abs(x))
    X = x[None, :] + np.diag(h)
    if rows is not None:
        mk = rows(X, j)
    else:
        got = [matrices(xk, [j]) for xk in X]
        mk = None if any(m is None for m in got) else np.stack([m[0] for m in got])
    if mk is None:
        return None
    dA_v = (mk - mats[j][None]) @ v  # (m, n)
    return np.real((dA_v @ np.conj(w)) / wv) / ((x + h) - x)


def _params_to_ss(p, n) -> ct.StateSpace:
    num = np.array([np.exp(p[0])])
    den = np.array([1.0])
    k = 1
    if n % 2:
        num = np.polymul(num, [1.0, np.exp(p[1])])
        den = np.polymul(den, [1.0, np.exp(p[2])])
        k = 3
    for _ in range(n // 2):
        wz, zz, wp, zp = np.exp(p[k : k + 4])
        num = np.polymul(num, [1.0, 2 * zz * wz, wz * wz])
        den = np.polymul(den, [1.0, 2 * zp * wp, wp * wp])
        k += 4
    if n == 0:
        return ct.ss([], [], [], [[float(num[0])]])
    sys = ct.ss(ct.tf(num, den))
    return ct.ss(sys.A, sys.B, sys.C, sys.D)


def _sb10yd_start(omega, d, n, k0):
    """Section parameters from SLICOT SB10YD's stable minimum-phase fit (a start for the LS fit)."""
    try:
        out = slycot.sb10yd(0, 1, len(omega), d, np.zeros_like(d), omega, n, 0.0)
        nn, A, B, C, D = out
        if nn != n:
            return None
        sys = ct.ss(A[:n, :n], B[:n], C[:, :n], D)
        z = -ct.ss2tf(sys).zeros()
        pl = -np.linalg.eigvals(sys.A)
        if len(z) != n or np.any(z.real <= 0) or np.any(pl.real <= 0):
            return None
    except Exception:
        return None

    def sections(r):
        r = sorted(r, key=lambda x: (abs(x.imag) > 1e-9, abs(x)))
        real = [x.real for x in r if abs(x.imag) <= 1e-9]
        cplx = [x for x in r if x.imag > 1e-9]
        first = None
        if n % 2:
            first = real.pop(0)
        secs = [(abs(c), c.real / abs(c)) for c in cplx]
        while len(real) >= 2:
            a, b = real.pop(0), real.pop(0)
            secs.append((np.sqrt(a * b), (a + b) / (2 * np.sqrt(a * b))))
        return first, secs

    fz, sz = sections(list(z))
    fp, sp = sections(list(pl))
    if len(sz) != n // 2 or len(sp) != n // 2:
        return None
    p = [k0]
    if n % 2:
        p += [np.log(fz), np.log(fp)]
    for (wz, zz), (wp, zp) in zip(sz, sp, strict=True):
        p += [np.log(wz), np.log(max(zz, 0.05)), np.log(wp), np.log(max(zp, 0.05))]
    return np.array(p)


def fit_dscale(omega, d, order: int, weight=None, *, random_starts: int = 4) -> ct.StateSpace:
    """Fit ``|D(jω)| ≈ d(ω)`` by a stable, minimum-phase, biproper SISO system of ``order``.

    Weighted least squares on the log magnitude (scipy ``least_squares``) over a product of
    first- and second-order sections ``k·(s+z)/(s+p)·Π(s²+2ζ_z ω_z s+ω_z²)/(s²+2ζ_p ω_p s+ω_p²)``
    with every parameter positive (so the fit is stable and minimum phase by construction),
    started from two sets of log-spaced sections, ``random_starts`` random ones (seeded by the
    order) and SLICOT SB10YD's fit; the best is kept.

    Parameters
    ----------
    omega : (nf,) array, rad/s, increasing
    d : (nf,) positive array
    order : int ≥ 0
    weight : (nf,) array, optional
        Non-negative weights (D-K uses ``(µ(ω)/µ_peak)⁴`` to fit hardest where µ is large).
    random_starts : int
        Random section starts besides the deterministic ones (D-K uses none: ``DKOptions``).

    Returns
    -------
    control.StateSpace
    """
    from scipy.optimize import least_squares

    omega = np.asarray(omega, float)
    d = np.asarray(d, float)
    if np.any(d <= 0) or not np.all(np.isfinite(d)):
        raise DesignError("D scalings must be positive and finite to fit")
    n = int(order)
    if n < 0:
        raise FcsitlError("D-scale order must be >= 0")
    wgt = np.ones_like(d) if weight is None else np.asarray(weight, float)
    sw = np.sqrt(np.maximum(wgt, 0) + 1e-6)
    ld = np.log(d)
    k0 = float(np.sum(wgt * ld) / np.sum(wgt)) if np.sum(wgt) > 0 else float(ld.mean())
    if n == 0:
        return ct.ss([], [], [], [[float(np.exp(k0))]])
    lw = np.log(omega)
    lo, hi = lw[0], lw[-1]  # keep every corner inside the data: flat (biproper) beyond it

    last: list = [None, None]  # the last point and residual (least_squares asks f, then J, at one x)

    def resid(p):
        r = sw * (_logmag_params(p, omega, n) - ld)
        last[0], last[1] = np.array(p, copy=True), r
        return r

    def resid_jac(p):
        # scipy's '2-point' Jacobian (same steps, same values), its columns evaluated at once
        f0 = last[1] if last[0] is not None and np.array_equal(last[0], p) else resid(p)
        return _fd_jacobian(lambda X: sw[None, :] * (_logmag_params(X, omega, n) - ld[None, :]), p, f0, lb, ub)

    npar = 1 + (2 if n % 2 else 0) + 4 * (n // 2)
    lb = np.full(npar, -np.inf)
    ub = np.full(npar, np.inf)
    k = 1
    if n % 2:
        lb[1:3], ub[1:3] = lo, hi
        k = 3
    for _ in range(n // 2):
        lb[k : k + 4] = [lo, np.log(0.05), lo, np.log(0.05)]
        ub[k : k + 4] = [hi, np.log(20.0), hi, np.log(20.0)]
        k += 4
    starts = []
    centers = np.linspace(lw[0], lw[-1], n + 2)[1:-1]
    for shift in (-0.3, 0.3):
        p = [k0]
        if n % 2:
            p += [centers[0] + shift, centers[0] - shift]
        for j in range(n // 2):
            c = centers[min(j + (n % 2), len(centers) - 1)]
            p += [c + shift, np.log(0.7), c - shift, np.log(0.7)]
        starts.append(np.clip(np.array(p), lb + 1e-9, ub - 1e-9))
    rng = np.random.default_rng(order)
    for _ in range(int(random_starts)):
        p = [k0]
        if n % 2:
            p += list(rng.uniform(lw[0], lw[-1], 2))
        for _j in range(n // 2):
            p += [
                rng.uniform(lw[0], lw[-1]),
                np.log(rng.uniform(0.2, 2.0)),
                rng.uniform(lw[0], lw[-1]),
                np.log(rng.uniform(0.2, 2.0)),
            ]
        starts.append(np.clip(np.array(p), lb + 1e-9, ub - 1e-9))
    p_sb = _sb10yd_start(omega, d, n, k0)
    if p_sb is not None:
        starts.append(np.clip(p_sb, lb + 1e-9, ub - 1e-9))
    best = None
    for p0 in starts:
        try:
            r = least_squares(resid, p0, jac=resid_jac, bounds=(lb, ub), method="trf", max_nfev=200 * npar, x_scale=1.0)
        except Exception:
            continue
        if best is None or r.cost < best.cost:
            best = r
    if best is None:
        raise DesignError(f"could not fit the D scaling at order {n}")
    return _params_to_ss(best.x, n)


def _inv(sys: ct.StateSpace) -> ct.StateSpace:
    A, B, C, D = (np.asarray(X, float) for X in (sys.A, sys.B, sys.C, sys.D))
    Di = np.linalg.inv(D)
    if A.size == 0:
        return ct.ss([], [], [], Di)
    return ct.ss(A - B @ Di @ C, B @ Di, -Di @ C, Di)


def scaled_plant(P: ct.StateSpace, Ds: Sequence[ct.StateSpace], blocks, nmeas: int = 1, ncon: int = 1) -> ct.StateSpace:
    """``diag(D_L(s), I) P diag(D_R(s)⁻¹, I)`` with ``D_i`` per block (``D_i I`` on the block's
    ``cols`` outputs of P and ``D_i⁻¹ I`` on its ``rows`` inputs)."""
    blocks = parse_blocks(blocks)
    left, right = [], []
    for b, D in zip(blocks, Ds, strict=True):
        left += [D] * b.cols
        right += [_inv(D)] * b.rows
    left += [ct.ss([], [], [], [[1.0]])] * nmeas
    right += [ct.ss([], [], [], [[1.0]])] * ncon
    L = ct.append(*left)
    R = ct.append(*right)
    S = ct.series(R, P, L)
    return ct.ss(S.A, S.B, S.C, S.D)


def _scaled_norm(Mf, blocks, dvals):
    """max_ω σ̄(D_L M D_R⁻¹) for per-block complex scalings dvals (nf, nblocks)."""
    dl = np.concatenate([np.repeat(dvals[:, [i]], b.cols, axis=1) for i, b in enumerate(blocks)], axis=1)
    dr = np.concatenate([np.repeat(dvals[:, [i]], b.rows, axis=1) for i, b in enumerate(blocks)], axis=1)
    S = dl[:, :, None] * Mf / dr[:, None, :]
    return np.linalg.norm(S, ord=2, axis=(1, 2))


def mu_grid(Mf: np.ndarray, blocks) -> tuple[np.ndarray, np.ndarray]:
    """AB13MD upper bound and its per-block D scalings at every frequency of a response.

    Parameters
    ----------
    Mf : (nf, p, m) complex array
        Frequency response of the closed loop.
    blocks : block structure
        See :mod:`fcsitl.analysis.mu`.

    Returns
    -------
    upper : (nf,) array
        µ upper bound per frequency.
    d : (nf, nblocks) array
        The D scaling of each block (the last block's is 1).
    """
    up, dd = [], []
    for k in range(Mf.shape[0]):
        r = mu_upper(Mf[k], blocks)
        up.append(r.value)
        dd.append(r.d)
    return np.array(up), np.array(dd)


@dataclass(frozen=True)
class DKOptions:
    """Options of :func:`dk_iteration` (every field has the documented default).

    Attributes
    ----------
    max_iter : int
        Maximum number of D-K iterations.
    tol : float
        Stop when the peak µ changes by less than ``tol`` (relative) from the previous iteration.
    mode : {'complex', 'mixed'}
        'complex': real blocks treated as complex (thesis ``dkit``); 'mixed': D scalings from the
        mixed µ upper bound (G not fitted) and the mixed µ as the peak.
    omega : array_like, optional
        Frequency grid [rad/s] for analysis and fitting (default 120 points, 1e-3 … 1e3).
    max_dorder : int
        Highest order of each fitted D scaling.
    fit_tol : float
        Accept the lowest fit order whose scaled bound peak is within ``fit_tol`` of the pointwise
        optimum.
    gamma_rel : float
        K step at ``(1 + gamma_rel)`` times the optimal γ.
    fit_power : float
        The D fits weight frequency ω by ``(µ(ω)/µ_peak)**fit_power``.
    fit_random_starts : int
        Random starts of each D fit besides the deterministic ones (log-spaced sections, SLICOT
        SB10YD's fit, and the previous iterate's fit of the same block and order). Default 0:
        the random ones took 72 % of the fits' time and changed the D-K result of neither axis
        (docs/benchmarks.md, "µ synthesis, third session").
    candidates : bool
        Automatic order choice by trial: besides the lowest per-block orders meeting ``fit_tol``,
        fit every block at each order 1 … ``max_dorder``, run the K step for each candidate and
        keep the one with the lowest peak µ (costs one K step per candidate).
    initial_controller : control.StateSpace, optional
        Start from this controller instead of the H∞ controller for D = I (iteration 1 then
        analyzes it; its "gamma" is the unscaled closed-loop norm).
    polish : bool
        After the D-K iterations, run :func:`mu_k_polish` on the best D-K controller (reduced to
        ``polish_order`` states) and return the polished controller **only if** its mixed-µ
        upper bound (real blocks real, AB13MD, peak refined) is below the D-K controller's.
        Needs real scalar blocks plus one complex performance block and a SISO controller.
    polish_order : int
        States of the polished controller.
    polish_rounds : int
        Trust-region rounds of the polish's optimization (a count, not a time, so that the
        result does not depend on the machine's load).
    polish_n_freq : int
        Frequencies of the polish's sampled RP level (``n_freq`` of :func:`mu_k_polish`); the
        judgement of the polished controller is the refined mixed-µ peak whatever this is.
    time_limit : float, optional
        Wall-clock budget [s] for the whole call: no new D-K iteration is started when the
        previous one's duration (plus 15 s reserved for ``polish``) would exceed it. Default
        none: then the result is the same on every machine; with a budget it depends on speed.
    """

    max_iter: int = 8
    tol: float = 0.001
    mode: str = "complex"
    omega: np.ndarray | None = None
    max_dorder: int = 4
    fit_tol: float = 0.01
    gamma_rel: float = 0.002
    fit_power: float = 4.0
    fit_random_starts: int = 0
    candidates: bool = True
    initial_controller: ct.StateSpace | None = None
    polish: bool = False
    polish_order: int = 6
    polish_rounds: int = 25
    polish_n_freq: int = 400
    time_limit: float | None = None


#: What ``fcsitl design --method mu`` runs on top of :class:`DKOptions`'s defaults (which are what
#: ``--thorough`` runs): three D-K iterations without the order candidates, then an 8-round
#: polish on 150 frequencies. Measured on two machines (docs/benchmarks.md, "µ synthesis:
#: the command's profile"): pitch order 6, RP µ 0.9863 / 0.9891, roll order 6, RP µ 0.9715 /
#: 0.9712, against the thorough 0.9752 / 0.9755 and 0.9680 / 0.9694 (thesis 0.975 / 0.966),
#: in a quarter to an eighth of the time.
QUICK = {"max_iter": 3, "candidates": False, "polish_rounds": 8, "polish_n_freq": 150}


def design_options(given: dict | None = None, *, thorough: bool = False) -> dict:
    """The :func:`dk_iteration` options of ``fcsitl design --method mu``.

    Parameters
    ----------
    given : dict, optional
        Options the user named (``--max-iter``, ``--mu-mode``, ``--no-polish``); they win.
    thorough : bool
        ``--thorough``: :class:`DKOptions`'s own defaults (8 D-K iterations with the order
        candidates, a 25-round polish on 400 frequencies) instead of :data:`QUICK`.

    Returns
    -------
    dict
        ``{"polish": True, **QUICK, **given}``; without :data:`QUICK` when ``thorough`` or when
        the polish is off (D-K alone needs its iterations: the three of :data:`QUICK` end at RP
        µ 1.26-1.27 on pitch, measured on two machines).
    """
    given = dict(given or {})
    base = {} if thorough or not given.get("polish", True) else QUICK
    return {"polish": True, **base, **given}


@dataclass(frozen=True)
class DKGrid:
    """The D-K frequency grid and its extension (a few points far below and above the grid, at
    which the fitted D scalings must not raise the scaled norm either)."""

    omega: np.ndarray  #: rad/s, the analysis and fitting grid
    omega_x: np.ndarray  #: rad/s, ``n_lo`` points below and ``n_hi`` points above ``omega``
    n_lo: int = 8
    n_hi: int = 8

    @classmethod
    def around(cls, omega, n_lo: int = 8, n_hi: int = 8) -> DKGrid:
        """The grid ``omega`` with ``n_lo`` / ``n_hi`` points over three decades beyond each end."""
        omega = np.asarray(omega, float)
        omega_x = np.concatenate(
            [
                np.geomspace(omega[0] * 1e-3, omega[0], n_lo, endpoint=False),
                np.geomspace(omega[-1] * 1e3, omega[-1], n_hi, endpoint=False)[::-1],
            ]
        )
        return cls(omega, omega_x, n_lo, n_hi)


@dataclass
class DKState:
    """One D-K iterate: the controller of a K step and the µ analysis of its loop."""

    K: ct.StateSpace  #: controller
    gamma: float  #: ‖F_l(P_scaled, K)‖∞ achieved by the K step
    Mf: np.ndarray  #: (nf, p, m) closed-loop response F_l(P, K) on the grid
    Mx: np.ndarray  #: the same on the extension grid
    up: np.ndarray  #: (nf,) µ upper bound (structure of the D step) on the grid
    dd: np.ndarray  #: (nf, nblocks) its D scalings
    peak: float  #: max of ``up``
    #: D fits of this iterate by (block, order): (fit, response on the grid, on the extension)
    #: or None when the fit failed; the candidate rules of one D step share them
    fits: dict = field(default_factory=dict)


def k_step(
    P: ct.StateSpace,
    Ds: Sequence[ct.StateSpace],
    blocks,
    nmeas: int,
    ncon: int,
    gamma_rel: float,
    K: ct.StateSpace | None = None,
) -> tuple[ct.StateSpace, float]:
    """The K step: H∞ synthesis on the D-scaled plant (or, with ``K`` given, its norm there).

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant.
    Ds : sequence of control.StateSpace
        Fitted D scaling per block (SISO, stable and minimum phase).
    blocks : block structure
    nmeas, ncon : int
        Measurements and controls of ``P``.
    gamma_rel : float
        Controller at ``(1 + gamma_rel)`` times the smallest passing γ (:func:`hinf_kstep`).
    K : control.StateSpace, optional
        A given controller (the first iterate of ``initial_controller``): not synthesized, only
        checked and measured.

    Returns
    -------
    (K, gamma) : (control.StateSpace, float)
        The controller and ``‖F_l(D P D⁻¹, K)‖∞``.

    Raises
    ------
    DesignError
        No γ passes, or the given ``K`` does not stabilize the scaled plant.
    """
    Ps = scaled_plant(P, Ds, blocks, nmeas, ncon)
    if K is None:
        return hinf_kstep(Ps, nmeas, ncon, gamma_rel)
    cl0 = Ps.lft(K, nu=ncon, ny=nmeas)
    if cl0.nstates and np.max(np.linalg.eigvals(cl0.A).real) >= 0:
        raise DesignError("the initial controller does not stabilize P")
    return K, float(ct.linfnorm(cl0)[0])


def analysis_step(
    P: ct.StateSpace,
    K: ct.StateSpace,
    gamma: float,
    nmeas: int,
    ncon: int,
    grid: DKGrid,
    dblocks,
    beat: DKState | None = None,
    ties: bool = False,
) -> DKState | None:
    """The µ step: pointwise µ upper bound and D scalings of ``F_l(P, K)`` on the grid.

    Returns None when ``K`` does not stabilize ``P``, or, with ``beat`` given, as soon as one
    frequency's bound reaches ``beat.peak`` (then this iterate's peak cannot be lower: D-K keeps
    the candidate with the lowest peak). The frequencies are visited in decreasing order of
    ``beat``'s bound, where a worse candidate usually shows first; the bound at each frequency
    does not depend on the order, so every iterate D-K keeps is the same as with a full sweep.
    With ``ties=True`` it gives up only above ``beat.peak`` (a candidate that wins a tie).
    """
    M = P.lft(K, nu=ncon, ny=nmeas)
    if M.nstates and np.max(np.linalg.eigvals(M.A).real) >= 0:
        return None
    M = ct.ss(M.A, M.B, M.C, M.D)
    Mf = frequency_response(M, grid.omega)
    if beat is None:
        up_c, dd = mu_grid(Mf, dblocks)
    else:
        up_c = np.empty(len(grid.omega))
        dd = np.empty((len(grid.omega), len(dblocks)))
        for k in np.argsort(-beat.up, kind="stable"):
            r = mu_upper(Mf[k], dblocks)
            if not (r.value <= beat.peak if ties else r.value < beat.peak):
                return None
            up_c[k], dd[k] = r.value, r.d
    return DKState(K, gamma, Mf, frequency_response(M, grid.omega_x), up_c, dd, float(up_c.max()))


def d_step(
    state: DKState, grid: DKGrid, blocks, opts: DKOptions, order_rule: int | None
) -> tuple[list[ct.StateSpace], list[int], float] | None:
    """The D step: fit every non-performance block's scaling ``d_i(ω)`` of ``state``.

    Parameters
    ----------
    state : DKState
        The iterate whose pointwise scalings are fitted.
    grid : DKGrid
    blocks : block structure
        The full structure; the fits are judged by the complex-µ scaled norm (real blocks taken
        as complex), on the grid and its extension.
    opts : DKOptions
        ``max_dorder``, ``fit_tol``, ``fit_power`` are used.
    order_rule : int or None
        None: per block the lowest order (≤ ``max_dorder``) whose scaled-norm peak is within
        ``fit_tol`` of the pointwise optimum; an int: that order for every block.

    Returns
    -------
    (Ds, orders, ratio) or None
        One SISO scaling per block (the performance block's is 1), their orders, and the
        predicted ratio of the scaled-norm peak to the pointwise optimum; None if a block
        could not be fitted.
    """
    cblocks = complexified(blocks)
    nb = len(blocks)
    n_lo, n_hi = grid.n_lo, grid.n_hi
    omega, omega_x = grid.omega, grid.omega_x
    Mf, Mx, up_c = state.Mf, state.Mx, state.up
    dd = state.dd / state.dd[:, [-1]]
    target = float(up_c.max())
    cur = dd.astype(complex)
    cur_x = np.vstack([np.repeat(dd[:1], n_lo, axis=0), np.repeat(dd[-1:], n_hi, axis=0)]).astype(complex)
    Ds_new, orders_new = [], []
    ratio_all = 1.0
    for i in range(nb - 1):
        chosen = None
        rng_n = range(0, opts.max_dorder + 1) if order_rule is None else [order_rule]
        for n in rng_n:
            if (i, n) not in state.fits:
                try:
                    Di = fit_dscale(
                        omega,
                        dd[:, i],
                        n,
                        weight=(up_c / target) ** opts.fit_power,
                        random_starts=opts.fit_random_starts,
                    )
                    state.fits[i, n] = (
                        Di,
                        frequency_response(Di, omega)[:, 0, 0],
                        frequency_response(Di, omega_x)[:, 0, 0],
                    )
                except DesignError:
                    state.fits[i, n] = None
            if state.fits[i, n] is None:
                continue
            Di, d_w, d_x = state.fits[i, n]
            trial = cur.copy()
            trial[:, i] = d_w
            trial_x = cur_x.copy()
            trial_x[:, i] = d_x
            ratio = max(_scaled_norm(Mf, cblocks, trial).max(), _scaled_norm(Mx, cblocks, trial_x).max()) / target
            if chosen is None or ratio < chosen[0] - 1e-9:
                chosen = (ratio, Di, n)
            if ratio <= 1 + opts.fit_tol:
                break
        if chosen is None:
            return None
        ratio_all, Di, n = chosen
        _, cur[:, i], cur_x[:, i] = state.fits[i, n]
        Ds_new.append(Di)
        orders_new.append(n)
    return Ds_new + [_ONE], orders_new + [0], ratio_all


_ONE = ct.ss([], [], [], [[1.0]])


def _mixed_grid_peak(Mf: np.ndarray, up_complex: np.ndarray, blocks) -> float:
    """Largest mixed-µ upper bound (AB13MD, real blocks real) of ``Mf`` over the grid.

    The frequencies are visited in decreasing order of ``up_complex`` (the complex-µ bound of the
    same matrices, real blocks taken as complex) and the sweep stops at the first frequency whose
    complex bound does not exceed the largest mixed bound found: there and at every frequency
    after it the mixed bound is at most the complex one, so the maximum is already found. The
    value is the maximum of the full sweep as long as AB13MD's mixed bound of a matrix does not
    exceed its complex bound (the mixed bound's D, G scalings include the complex bound's; at
    all 2040 frequencies of the pitch D-K's analyses it was lower by 1.9e-8 or more, and
    ``tests/test_musyn.py`` compares the two on a closed loop).

    Parameters
    ----------
    Mf : (nf, p, m) complex array
        Closed-loop response on the grid.
    up_complex : (nf,) array
        Its complex-µ upper bound at each frequency.
    blocks : block structure
        The mixed structure.

    Returns
    -------
    float
    """
    run = -np.inf
    for k in np.argsort(-up_complex, kind="stable"):
        if up_complex[k] <= run:
            break
        run = max(run, mu_upper(Mf[k], blocks).value)
    return float(run)


def dk_iteration(
    P: ct.StateSpace,
    nmeas: int = 1,
    ncon: int = 1,
    blocks=RP_BLOCKS,
    options: DKOptions | None = None,
    *,
    progress: Callable[[str], None] | None = None,
    **overrides,
):
    """µ-synthesis by D-K iteration.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs [Δ outputs..., exogenous..., u], outputs
        [Δ inputs..., errors..., y]; the uncertainty+performance channels are described by
        ``blocks`` (default: thesis RP structure, real δm, δc, δk and a 1×2 full block).
    nmeas, ncon : int
        Measurements (controller inputs) and controls (last outputs / inputs of P).
    blocks : block structure
        See :mod:`fcsitl.analysis.mu`. The last block is the performance block (its scaling is 1).
    options : DKOptions, optional
        Iteration, fitting and polish options (default ``DKOptions()``).
    progress : callable, optional
        Called with a one-line summary (str, :func:`format_row`) after each iteration; the
        iteration dicts themselves are in ``info['iterations']``.
    **overrides
        Fields of :class:`DKOptions` given by name (``dk_iteration(P, polish=True)``); they
        replace those of ``options``.

    Returns
    -------
    K : control.StateSpace
        The controller of the iteration with the smallest peak µ (or the polished one).
    info : dict
        ``iterations`` (list of ``{iteration, controller_order, dscale_order, gamma, peak_mu,
        peak_mu_mixed, peak_frequency_rad_s, fit_orders, candidates_tried}``; ``dscale_order``
        counts the states of D and D⁻¹ together, as the thesis's "Total D-Scale Order"),
        ``best_iteration``, ``mode``, ``omega``, ``stopped`` (reason), ``seconds``; with
        ``polish`` also ``polish`` and ``dk_controller``.
    """
    opts = options or DKOptions()
    if overrides:
        unknown = sorted(set(overrides) - {f.name for f in fields(DKOptions)})
        if unknown:
            raise FcsitlError(f"dk_iteration: unknown option(s) {', '.join(unknown)} (see DKOptions)")
        opts = replace(opts, **overrides)
    mode, polish = opts.mode, opts.polish
    if mode not in ("complex", "mixed"):
        raise FcsitlError(f"mode must be 'complex' or 'mixed', got {mode!r}")
    if opts.max_iter < 1:
        raise FcsitlError("max_iter must be at least 1")
    blocks = parse_blocks(blocks)
    if blocks[-1].kind == "real":
        raise FcsitlError("the last block must be the (complex) performance block")
    if polish and (nmeas != 1 or ncon != 1 or any(b.kind != "real" for b in blocks[:-1])):
        raise FcsitlError("polish needs a SISO controller and real scalar blocks plus one performance block")
    t_start = time.perf_counter()
    reserve = 15.0 if polish else 0.0
    omega = np.logspace(-3, 3, 120) if opts.omega is None else np.asarray(opts.omega, float)
    grid = DKGrid.around(omega)
    dblocks = complexified(blocks) if mode == "complex" else blocks
    nb = len(blocks)
    Ds = [_ONE] * nb
    orders = [0] * nb
    iters = []
    best = None
    stopped = "max_iter"
    prev_peak = None

    def next_state(Ds, K=None, beat=None):
        K, gam = k_step(P, Ds, blocks, nmeas, ncon, opts.gamma_rel, K)
        return analysis_step(P, K, gam, nmeas, ncon, grid, dblocks, beat)

    K0 = None if opts.initial_controller is None else ct.ss(opts.initial_controller)
    state = next_state(Ds, K0)
    if state is None:
        raise DesignError("D-K iteration 1: the H∞ controller does not stabilize P")
    n_candidates = 0
    t_iter = time.perf_counter()
    for it in range(1, opts.max_iter + 1):
        K, up_c, Mf = state.K, state.up, state.Mf
        peak_mixed = float(up_c.max()) if mode == "mixed" else _mixed_grid_peak(Mf, up_c, blocks)
        peak = state.peak
        row = {
            "iteration": it,
            "controller_order": int(K.nstates),
            "dscale_order": int(2 * sum(orders)),
            "gamma": float(state.gamma),
            "peak_mu": peak,
            "peak_mu_mixed": peak_mixed,
            "peak_frequency_rad_s": float(omega[int(up_c.argmax())]),
            "fit_orders": list(orders[:-1]),
            "candidates_tried": n_candidates,
        }
        iters.append(row)
        if progress is not None:
            progress(format_row(row, mode))
        if best is None or peak < best[0]:
            best = (peak, K, it)
        if prev_peak is not None and abs(prev_peak - peak) <= opts.tol * prev_peak:
            stopped = "tolerance"
            break
        if best[2] <= it - 2:
            stopped = "peak µ did not improve for two iterations"
            break
        prev_peak = peak
        if it == opts.max_iter:
            break
        now = time.perf_counter()
        if opts.time_limit is not None and (now - t_start) + (now - t_iter) + reserve > opts.time_limit:
            stopped = "time limit"
            break
        t_iter = now
        # D step: candidate fits (automatic per-block orders, and uniform orders 1..max_dorder);
        # each is tried through the next K step and the one with the lowest peak µ is kept
        rules = [None] + list(range(1, opts.max_dorder + 1)) if opts.candidates else [None]
        fitted = [fs for fs in (d_step(state, grid, blocks, opts, rule) for rule in rules) if fs is not None]
        if len({tuple(fs[1]) for fs in fitted}) < len(fitted):
            nxt, n_candidates = _choose_in_order(fitted, next_state)
        else:
            nxt, n_candidates = _choose_lowest_gamma_first(fitted, P, blocks, nmeas, ncon, opts, grid, dblocks)
        if nxt is None:
            stopped = "no D fit led to a stabilizing K step"
            break
        Ds, orders, state = nxt
    assert best is not None
    _, K, bi = best
    out: dict[str, Any] = {"iterations": iters, "best_iteration": bi, "mode": mode, "omega": omega, "stopped": stopped}
    if polish:
        K, out["polish"] = polish_and_judge(
            P,
            K,
            nmeas,
            ncon,
            blocks,
            omega,
            opts.polish_order,
            opts.polish_rounds,
            progress,
            opts.polish_n_freq,
            before_lower=iters[bi - 1]["peak_mu_mixed"],
        )
        out["dk_controller"] = out["polish"].pop("dk_controller")
    out["seconds"] = time.perf_counter() - t_start
    return K, out


def _choose_in_order(fitted, next_state):
    """The next iterate among the candidate D fits, tried in rule order: each through a K step
    and a µ step that gives up as soon as it cannot beat the best so far; a candidate whose fit
    orders equal the best's so far is not tried again. Returns ``((Ds, orders, state) or None,
    number tried)``."""
    nxt = None
    n_candidates = 0
    for Ds_c, orders_c, _ in fitted:
        if nxt is not None and orders_c == nxt[1]:
            continue
        try:
            st = next_state(Ds_c, beat=None if nxt is None else nxt[2])
        except DesignError:
            st = None
        n_candidates += 1
        if st is not None and (nxt is None or st.peak < nxt[2].peak):
            nxt = (Ds_c, orders_c, st)
    return nxt, n_candidates


def _choose_lowest_gamma_first(fitted, P, blocks, nmeas, ncon, opts, grid, dblocks):
    """:func:`_choose_in_order`'s choice when no two candidates have the same fit orders (then
    every candidate is tried): all K steps first, then the µ steps in increasing order of the
    K step's γ (an upper bound of the loop's complex µ on the grid, usually within 0.1 % of its
    peak), so that the likely winner gets the one full sweep and the others give up at their
    first frequency above its peak instead of each better one being swept in full. The choice
    is the same candidate: the lowest peak, the first in rule order among equal peaks (a
    candidate before the best in rule order gives up only above its peak, not at it); its
    iterate is the same (each frequency's bound does not depend on the order of the sweep)."""
    ks = []
    for idx, (Ds_c, _orders, _) in enumerate(fitted):
        try:
            K, gam = k_step(P, Ds_c, blocks, nmeas, ncon, opts.gamma_rel)
        except DesignError:
            continue
        ks.append((gam, idx, K))
    nxt = None
    for gam, idx, K in sorted(ks, key=lambda x: (x[0], x[1])):
        beat = None if nxt is None else nxt[2]
        st = analysis_step(P, K, gam, nmeas, ncon, grid, dblocks, beat, ties=beat is not None and idx < nxt[3])
        if st is not None and (nxt is None or (st.peak, idx) < (nxt[2].peak, nxt[3])):
            nxt = (fitted[idx][0], fitted[idx][1], st, idx)
    return (None if nxt is None else nxt[:3]), len(fitted)


def mixed_peak(P, K, nmeas, ncon, blocks, omega) -> tuple[float, float]:
    """Refined peak of the mixed-µ upper bound (AB13MD, real blocks real) of ``F_l(P, K)``.

    Parameters
    ----------
    P, K : control.StateSpace
        Generalized plant and controller.
    nmeas, ncon : int
        Measurements and controls of ``P``.
    blocks : block structure
    omega : (nf,) array, rad/s
        The D-K grid; the peak is searched on ``omega`` widened by a decade each side (200
        points) and refined to a relative frequency accuracy of 1e-5.

    Returns
    -------
    (peak, frequency_rad_s) : (float, float)
        ``(inf, nan)`` if the loop is unstable.
    """
    from ..analysis.mu import FrequencyResponder, upper_peak

    M = lft_abcd(
        tuple(np.asarray(X, float) for X in (P.A, P.B, P.C, P.D)),
        tuple(np.asarray(X, float) for X in (K.A, K.B, K.C, K.D)),
        nmeas,
        ncon,
    )
    if M[0].shape[0] and np.max(np.linalg.eigvals(M[0]).real) >= 0:
        return np.inf, np.nan
    w = np.geomspace(omega[0] / 10, omega[-1] * 10, 200)
    peak, w_pk, _ = upper_peak(FrequencyResponder(M), w, blocks, rtol=1e-5)
    return peak, w_pk


def polish_and_judge(P, K, nmeas, ncon, blocks, omega, order, max_rounds, progress, n_freq=400, *, before_lower=None):
    """:func:`mu_k_polish` of ``K``; the polished controller is kept only if its refined
    mixed-µ peak (:func:`mixed_peak`) is lower than ``K``'s.

    ``before_lower``, if given, is a lower bound of ``K``'s mixed-µ upper-bound peak (the D-K
    row's ``peak_mu_mixed``: the largest value on the D-K grid, which no refined peak is below).
    A polished peak below it is below ``K``'s refined peak as well, so ``K``'s own refined peak
    (200 AB13MD calls and the refinement) is then not computed; otherwise it is, and the choice
    is the same as without ``before_lower``.

    Returns
    -------
    (K_returned, info) : (control.StateSpace, dict)
        ``info``: the polish's own report plus ``mixed_peak_before`` (``None`` when not needed)
        and ``mixed_peak_before_lower`` (``before_lower``), ``mixed_peak_after`` (and their
        frequencies), ``accepted`` and ``dk_controller`` (``K``).
    """
    try:
        Kp, pinfo = mu_k_polish(
            P, K, nmeas, ncon, blocks, order=order, omega=omega, max_rounds=max_rounds, n_freq=n_freq
        )
        after, w_after = mixed_peak(P, Kp, nmeas, ncon, blocks, omega)
    except (FcsitlError, DesignError, np.linalg.LinAlgError, ValueError) as e:
        Kp, pinfo, after, w_after = None, {"error": str(e)}, np.inf, np.nan
    if before_lower is not None and after < before_lower:
        before, w_before = None, None
        accepted = True
    else:
        before, w_before = mixed_peak(P, K, nmeas, ncon, blocks, omega)
        accepted = bool(after < before)
    pinfo.update(
        {
            "mixed_peak_before": None if before is None else float(before),
            "mixed_peak_frequency_before_rad_s": None if w_before is None else float(w_before),
            "mixed_peak_before_lower": None if before_lower is None else float(before_lower),
            "mixed_peak_after": float(after),
            "mixed_peak_frequency_after_rad_s": float(w_after),
            "accepted": accepted,
            "dk_controller": K,
        }
    )
    if progress is not None:
        was = f"{before:.4g}" if before is not None else f"≥ {before_lower:.4g} (D-K grid)"
        progress(
            f"µ-K polish: order {pinfo.get('order')}, sampled RP level {pinfo.get('objective_start', float('nan')):.4g}"
            f" -> {pinfo.get('objective', float('nan')):.4g}; refined mixed-µ peak {was} -> {after:.4g}"
            f" ({'accepted' if accepted else 'rejected'})"
        )
    return (Kp if accepted else K), pinfo


# ----------------------------------------------------------------------------------------------
# µ-K polish: local optimization of a low-order controller's coefficients


def _tf_coeffs(K: ct.StateSpace):
    """Numerator and monic denominator of a SISO state-space controller."""
    tf = ct.tf(K)
    num = np.atleast_1d(np.asarray(tf.num[0][0], float))
    den = np.atleast_1d(np.asarray(tf.den[0][0], float))
    num = num / den[0]
    den = den / den[0]
    num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
    return num, den


def canonical_realization(num, den):
    """Controllable canonical realization of ``num/den`` (den monic, deg num ≤ deg den).

    Returns
    -------
    (A, B, C, D) : tuple of arrays
        ``A`` in companion form with ``-den[1:]`` in its first row, ``B = e_1``.
    """
    n = len(den) - 1
    numf = np.r_[np.zeros(n + 1 - len(num)), num]
    Dk = numf[0]
    c = numf[1:] - Dk * den[1:]
    A = np.zeros((n, n))
    if n:
        A[0, :] = -den[1:]
        A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    if n:
        B[0, 0] = 1.0
    return A, B, c[None, :], np.array([[Dk]])


def lft_abcd(P_abcd, K_abcd, nmeas, ncon):
    """Lower LFT ``F_l(P, K)`` in state space, on matrices (general ``D22``).

    Parameters
    ----------
    P_abcd, K_abcd : tuple of arrays
        ``(A, B, C, D)`` of the plant (last ``ncon`` inputs are controls, last ``nmeas``
        outputs measurements) and of the controller; controllers stacked on leading axes (all
        four matrices) give the closed loops stacked the same way.
    nmeas, ncon : int

    Returns
    -------
    (A, B, C, D) : tuple of arrays
        The closed loop (states: the plant's, then the controller's).
    """
    A, B, C, D = P_abcd
    Ak, Bk, Ck, Dk = (np.asarray(X, float) for X in K_abcd)
    nw = B.shape[1] - ncon
    nz = C.shape[0] - nmeas
    B1, B2 = B[:, :nw], B[:, nw:]
    C1, C2 = C[:nz], C[nz:]
    D11, D12, D21, D22 = D[:nz, :nw], D[:nz, nw:], D[nz:, :nw], D[nz:, nw:]
    E = np.linalg.inv(np.eye(nmeas) - D22 @ Dk)  # y = E (C2 x + D21 w + D22 Ck xk)
    Ay = E @ C2
    Ayk = E @ D22 @ Ck
    By = E @ D21
    Ux, Uxk, Uw = Dk @ Ay, Ck + Dk @ Ayk, Dk @ By
    batch = Dk.shape[:-2]  # controllers stacked on leading axes give closed loops stacked the same way

    def b(X):
        return np.broadcast_to(X, batch + X.shape[-2:])

    Acl = np.concatenate(
        [
            np.concatenate([b(A + B2 @ Ux), b(B2 @ Uxk)], axis=-1),
            np.concatenate([b(Bk @ Ay), b(Ak + Bk @ Ayk)], axis=-1),
        ],
        axis=-2,
    )
    Bcl = np.concatenate([b(B1 + B2 @ Uw), b(Bk @ By)], axis=-2)
    Ccl = np.concatenate([b(C1 + D12 @ Ux), b(D12 @ Uxk)], axis=-1)
    Dcl = D11 + D12 @ Uw
    return Acl, Bcl, Ccl, Dcl


def _rp_levels_and_gradient(x, s, p11, p12, p21, p22, num0, den0, inum, iden, dl):
    """The polish's sampled performance levels and their exact gradient (one evaluation).

    Parameters
    ----------
    x : (npar + 1,) array
        ``(p, t)``: the log factors of the controller's varied coefficients (numerator indices
        ``inum``, then denominator indices ``iden`` of ``num0``/``den0``, highest power first)
        and the level ``t`` that scales the sampled δ.
    s : (m,) complex array
        ``jω`` of each (sample, frequency) pair [rad/s].
    p11, p12, p21, p22 : arrays (m, nz, nw), (m, nz, 1), (m, 1, nw), (m,)
        The plant's frequency response at each pair's frequency.
    dl : (m, nr) array
        Each pair's real parameter sample δ (in the box), applied as ``δ / t``.

    Returns
    -------
    (levels, jac) : ((m,) array, (m, npar + 1) array)
        ``σ̄(F_u(F_l(P, K), diag(δ)/t))`` of the performance channel, and its derivative with
        respect to ``x``, from ``F(q, t)``'s derivatives in closed form (``q = K/(1 - P22 K)``
        enters ``M = P11 + q P12 P21`` linearly). The performance channel must be a vector (one
        row or one column: the thesis's 1×2 block).
    """
    p, t = x[:-1], x[-1]
    num, den = num0.copy(), den0.copy()
    num[inum] = num0[inum] * np.exp(p[: len(inum)])
    den[iden] = den0[iden] * np.exp(p[len(inum) :])
    nr = dl.shape[1]
    kn, kd = np.polyval(num, s), np.polyval(den, s)
    k = kn / kd
    g = 1.0 / (1.0 - p22 * k)
    q = k * g
    N = p12 * p21
    M = p11 + q[:, None, None] * N
    d = (dl / t)[:, None, :]
    M11, M12, M21, M22 = M[:, :nr, :nr], M[:, :nr, nr:], M[:, nr:, :nr], M[:, nr:, nr:]
    N11, N12, N21, N22 = N[:, :nr, :nr], N[:, :nr, nr:], N[:, nr:, :nr], N[:, nr:, nr:]
    A = np.eye(nr) - M11 * d  # I - M11 Δ
    X = np.linalg.solve(A, M12)
    M21D = M21 * d
    F = M22 + M21D @ X
    if 1 not in F.shape[-2:]:
        raise FcsitlError("the polish's gradient needs a vector performance channel")
    sig = np.sqrt(np.sum(np.abs(F) ** 2, axis=(-2, -1)))
    # dF/dq = N22 + N21 Δ X + M21 Δ A⁻¹ (N12 + N11 Δ X);  dF/dt = -(M21 Δ X + M21 Δ A⁻¹ M11 Δ X) / t
    Y = np.linalg.solve(A, N12 + (N11 * d) @ X)
    Fq = N22 + (N21 * d) @ X + M21D @ Y
    Z = np.linalg.solve(A, (M11 * d) @ X)
    Ft = -(M21D @ X + M21D @ Z) / t
    cF = np.conj(F)
    gq = np.sum(cF * Fq, axis=(-2, -1)) / sig
    gt = np.real(np.sum(cF * Ft, axis=(-2, -1))) / sig
    # dK/dp: a numerator coefficient c s^r enters as c s^r / den, a denominator one as -K c s^r / den
    cols = [num[i] * s ** (len(num) - 1 - i) / kd for i in inum]
    cols += [-k * den[i] * s ** (len(den) - 1 - i) / kd for i in iden]
    dk = np.stack(cols, axis=1) if cols else np.zeros((len(s), 0), complex)
    dsig_dp = np.real((gq * g * g)[:, None] * dk)
    return sig, np.hstack([dsig_dp, gt[:, None]])


def _stabilizing_reduction(P, K, order, nmeas, ncon):
    """The start of :func:`mu_k_polish`: ``K`` reduced to the fewest states from ``order`` up whose
    loop with ``P`` is stable, by balanced truncation or, if the truncated loop is unstable, by
    balanced residualization at the same order (the two differ in which states' dynamics they
    keep, and the D-K controller's order-6 truncation destabilizes the pitch loop on some
    machines while its residualization does not). Returns ``(K_reduced, method)``; ``(K,
    'none')`` if no reduction stabilizes."""
    from .reduce import reduce_controller

    for n in range(min(order, K.nstates), K.nstates):
        for method in ("truncate", "matchdc"):
            try:
                Kr = reduce_controller(K, n, method=method)
            except FcsitlError:
                continue
            cl = P.lft(Kr, nu=ncon, ny=nmeas)
            if not cl.nstates or np.max(np.linalg.eigvals(cl.A).real) < 0:
                return Kr, method
    return K, "none"


def mu_k_polish(
    P: ct.StateSpace,
    K: ct.StateSpace,
    nmeas: int = 1,
    ncon: int = 1,
    blocks=RP_BLOCKS,
    *,
    order: int = 6,
    omega=None,
    levels: Sequence[float] = (-1.0, 0.0, 1.0),
    max_rounds: int = 40,
    max_time: float | None = None,
    n_freq: int = 400,
    stab_margin: float = 1e-6,
):
    """Local "µ-K" optimization of a low-order controller, started from ``K``.

    ``K`` is reduced to ``order`` states (balanced truncation of its stable part,
    :func:`fcsitl.design.reduce.reduce_controller`; balanced residualization if the truncated
    loop is unstable; one state more only if neither stabilizes), written as ``num(s)/den(s)`` and every
    nonzero coefficient ``c_i`` is varied as ``c_i0·exp(p_i)``. The objective is the robust
    performance level over a sample of the real parameters: for every ``δ`` in
    ``product(levels)`` (the box's vertices, edge midpoints and centre by default) the perturbed
    loop ``F_u(F_l(P, K), diag(δ)/t)`` must be stable and its performance channel must satisfy
    ``σ̄ ≤ t`` at every frequency of a 400-point grid (``omega`` widened by a decade each side);
    ``t`` is minimized (SLSQP on the epigraph, constraints kept where σ̄ > 0.9·max, trust region
    on ``p`` that grows on success and halves on failure). Since the sampled ``δ`` lie in the
    box, ``t`` is a lower bound of the loop's real-parameter RP µ; the caller judges the result by
    the mixed-µ upper bound (:func:`dk_iteration` does).

    Supported structures: real scalar blocks followed by one full complex performance block; SISO
    controller (``nmeas = ncon = 1``).

    Returns
    -------
    (K_polished, info) : (control.StateSpace, dict)
        ``info``: ``order``, ``reduction`` (``'truncate'``, ``'matchdc'`` or ``'none'``), ``objective_start``, ``objective`` (sampled level t), ``rounds``,
        ``seconds``.
    """
    import itertools

    from scipy.optimize import minimize

    blocks = parse_blocks(blocks)
    if nmeas != 1 or ncon != 1:
        raise FcsitlError("mu_k_polish: SISO controllers only (nmeas = ncon = 1)")
    if any(b.kind != "real" for b in blocks[:-1]) or blocks[-1].kind == "real":
        raise FcsitlError("mu_k_polish: the structure must be real scalars followed by one complex performance block")
    t0 = time.perf_counter()
    nr = len(blocks) - 1
    omega = np.logspace(-3, 3, 120) if omega is None else np.asarray(omega, float)
    w = np.geomspace(omega[0] / 10, omega[-1] * 10, n_freq)
    s = 1j * w
    K = ct.ss(K)
    Kr, reduction = _stabilizing_reduction(P, K, order, nmeas, ncon)
    num0, den0 = _tf_coeffs(Kr)
    inum = np.flatnonzero(num0)
    iden = np.flatnonzero(den0[1:]) + 1
    P_abcd = tuple(np.asarray(X, float) for X in (P.A, P.B, P.C, P.D))
    Pf = frequency_response(P, w)  # (nf, nz+1, nw+1)
    nz, nw = Pf.shape[1] - nmeas, Pf.shape[2] - ncon
    P11, P12, P21, P22 = Pf[:, :nz, :nw], Pf[:, :nz, nw:], Pf[:, nz:, :nw], Pf[:, nz:, nw:]
    dl = np.array(list(itertools.product(np.asarray(levels, float), repeat=nr)))  # (ns, nr)
    vector_perf = 1 in (nz - nr, nw - nr)  # the exact gradient (_rp_levels_and_gradient) applies

    def unpack(p):
        num, den = num0.copy(), den0.copy()
        num[inum] = num0[inum] * np.exp(p[: len(inum)])
        den[iden] = den0[iden] * np.exp(p[len(inum) :])
        return num, den

    def sliced(idx):
        """The plant's frequency response at grid indices ``idx`` (cached per constraint set)."""
        sl = slice(None) if idx is None else idx
        return s[sl], P11[sl], P12[sl], P21[sl], P22[sl, 0, 0]

    def levels_at(p, t, pairs=None, cache=None):
        """σ̄ of the perturbed performance channel at (sample, frequency) pairs (all if None)."""
        num, den = unpack(p)
        ss_, p11, p12, p21, p22 = cache if cache is not None else sliced(None if pairs is None else pairs[:, 1])
        k = np.polyval(num, ss_) / np.polyval(den, ss_)
        M = (p11 + p12 * (k / (1.0 - p22 * k))[:, None, None] * p21)[None]
        Dl = (dl / t)[:, None, :] if pairs is None else (dl[pairs[:, 0]] / t)[None]
        M11, M12, M21, M22 = M[..., :nr, :nr], M[..., :nr, nr:], M[..., nr:, :nr], M[..., nr:, nr:]
        X = np.linalg.solve(np.eye(nr) - M11 * Dl[..., None, :], M12)  # (I - M11 Δ)^-1 M12
        F = M22 + (M21 * Dl[..., None, :]) @ X
        if 1 in F.shape[-2:]:
            return np.sqrt(np.sum(np.abs(F) ** 2, axis=(-2, -1)))
        return np.linalg.norm(F, ord=2, axis=(-2, -1))

    def close_samples(loop, d, t):
        """State matrices of ``loop`` (``lft_abcd``'s, stacked or not) closed with diag(d / t)
        (``d``: (k, nr) samples, ``t``: scalar or (k, 1)); None where ``I - Δ D11`` is singular."""
        Acl, Bcl, Ccl, Dcl = loop
        B1, C1, D11 = Bcl[..., :nr], Ccl[..., :nr, :], Dcl[..., :nr, :nr]
        Dd = np.zeros((len(d), nr, nr))
        Dd[:, np.arange(nr), np.arange(nr)] = d / t
        try:
            Xd = np.linalg.solve(np.eye(nr) - Dd @ D11, Dd)
        except np.linalg.LinAlgError:
            return None
        return Acl + B1 @ Xd @ C1

    def sampled_matrices(x, samples=None):
        """The closed-loop state matrices of the perturbed loops at ``x = (p, t)``, one per
        sampled δ (scaled by 1/t; ``samples``: their indices, all if None); None where a
        sample's ``I - Δ D11`` is singular."""
        loop = lft_abcd(P_abcd, canonical_realization(*unpack(x[:-1])), nmeas, ncon)
        return close_samples(loop, dl if samples is None else dl[samples], x[-1])

    def sample_rows(X, j):
        """Sample ``j``'s perturbed closed-loop state matrix at every row ``x = (p, t)`` of ``X``,
        the controllers stacked through one :func:`lft_abcd` (the perturbed points of
        :func:`rightmost_pole_gradient`); None where ``I - Δ D11`` is singular."""
        ks = [canonical_realization(*unpack(x[:-1])) for x in X]
        loop = lft_abcd(P_abcd, tuple(np.stack([k[i] for k in ks]) for i in range(4)), nmeas, ncon)
        return close_samples(loop, np.repeat(dl[j][None, :], len(X), axis=0), X[:, -1:])

    def worst_poles(X):
        """Largest real part of the closed-loop poles over the sampled δ (scaled by 1/t) for every
        row ``x = (p, t)`` of ``X``; inf where a sample's ``I - Δ D11`` is singular."""
        out = np.empty(len(X))
        mats, rows = [], []
        for j, x in enumerate(X):
            m = sampled_matrices(x)
            if m is None:
                out[j] = np.inf
                continue
            mats.append(m)
            rows.append(j)
        if rows:
            ev = np.linalg.eigvals(np.stack(mats))
            out[rows] = ev.real.max(axis=(1, 2))
        return out

    def worst_pole(p, t):
        return float(worst_poles(np.r_[p, t][None, :])[0])

    def objective(p, t):
        """max σ̄ over samples and grid with the samples scaled by 1/t (inf if a loop is unstable)."""
        if worst_pole(p, t) >= -stab_margin:
            return np.inf
        return float(levels_at(p, t).max())

    def fixed_point(p, t):
        """The sampled RP level: the root of objective(p, t) = t (objective is non-increasing in
        t: a larger t shrinks the sampled box). Secant steps on objective(p, t) - t from a first
        fixed-point step (the fixed-point steps alone converge linearly, ~15 evaluations to 1e-9;
        the secant in 3-5), then bisection if needed."""
        v = objective(p, t)
        t_prev = v_prev = None
        for _ in range(12):
            if not np.isfinite(v):
                break
            if abs(v - t) <= 1e-9 * t:
                return v
            g = v - t
            t_next = v  # a fixed-point step, unless the secant through the last two points has a root
            if t_prev is not None:
                g_prev = v_prev - t_prev
                if g != g_prev:
                    root = t - g * (t - t_prev) / (g - g_prev)
                    if root > 0:
                        t_next = root
            t_prev, v_prev = t, v
            t = t_next
            v = objective(p, t)
        lo, hi = t, t
        while not objective(p, hi) <= hi:
            hi *= 1.5
            if hi > 1e6:
                return np.inf
        while objective(p, lo) <= lo and lo > 1e-9:
            lo /= 1.5
        while hi - lo > 1e-9 * hi:
            mid = 0.5 * (lo + hi)
            if objective(p, mid) <= mid:
                hi = mid
            else:
                lo = mid
        return hi

    p = np.zeros(len(inum) + len(iden))
    t = fixed_point(p, 1.0)
    if not np.isfinite(t):
        return Kr, {
            "order": int(Kr.nstates),
            "reduction": reduction,
            "objective_start": float("inf"),
            "objective": float("inf"),
            "rounds": 0,
            "seconds": time.perf_counter() - t0,
        }
    t_start = t
    tr = 0.05
    rounds = 0
    for round_no in range(1, max_rounds + 1):
        rounds = round_no
        if (max_time is not None and time.perf_counter() - t0 > max_time) or tr < 1e-4:
            break
        lv = levels_at(p, t)
        pairs = np.argwhere(lv > 0.9 * lv.max())
        cache = sliced(pairs[:, 1])

        def cons(x, pairs=pairs, cache=cache):
            return x[-1] - levels_at(x[:-1], x[-1], pairs, cache).ravel()

        def scon(x):
            return -stab_margin - worst_pole(x[:-1], x[-1])

        bounds = [(pi - tr, pi + tr) for pi in p] + [(0.5 * t, 2.0 * t)]

        def cons_jac(x, pairs=pairs, cache=cache):
            ss_, p11, p12, p21, p22 = cache
            _, J = _rp_levels_and_gradient(x, ss_, p11, p12, p21, p22, num0, den0, inum, iden, dl[pairs[:, 0]])
            J = -J
            J[:, -1] += 1.0
            return J

        def scon_jac(x, bounds=bounds):
            g = rightmost_pole_gradient(sampled_matrices, x, sample_rows)
            if g is not None:
                return -g
            return _slsqp_jacobian(lambda X: (-stab_margin - worst_poles(X))[:, None], x, bounds)

        try:
            r = minimize(
                lambda x: x[-1],
                np.r_[p, t],
                method="SLSQP",
                constraints=[
                    # a matrix performance channel: SLSQP's own differences of the levels
                    {"type": "ineq", "fun": cons, "jac": cons_jac} if vector_perf else {"type": "ineq", "fun": cons},
                    {"type": "ineq", "fun": scon, "jac": scon_jac},
                ],
                bounds=bounds,
                options={"maxiter": 50},
            )
            pn = r.x[:-1]
            # the step improves iff the level's root is below c: with objective(pn, ·) - · decreasing
            # that is objective(pn, c) <= c, one evaluation (a failed step's root would take ~40)
            c = t * (1 - 1e-7)
            tn = fixed_point(pn, max(r.x[-1], 1e-3)) if objective(pn, c) <= c else np.inf
        except (ValueError, np.linalg.LinAlgError, RuntimeError):
            tn = np.inf
        if tn < t * (1 - 1e-7):
            p, t = pn, tn
            tr = min(tr * 1.5, 0.5)
        else:
            tr /= 2
    num, den = unpack(p)
    A, B, C, D = canonical_realization(num, den)
    Kp = ct.ss(A, B, C, D)
    if Kp.nstates and np.all(np.linalg.eigvals(A).real < 0):
        try:  # a balanced realization (the canonical one spans ~10 decades in its coefficients)
            Kb = ct.balred(Kp, Kp.nstates, method="truncate")
            Kp = ct.ss(Kb.A, Kb.B, Kb.C, Kb.D)
        except Exception:  # keep the canonical realization
            pass
    return Kp, {
        "order": int(Kp.nstates),
        "reduction": reduction,
        "objective_start": float(t_start),
        "objective": float(t),
        "rounds": rounds,
        "seconds": time.perf_counter() - t0,
    }


def format_row(row: dict, mode: str = "complex") -> str:
    """One iteration as a line: order, D-scale order, γ achieved, peak µ."""
    return (
        f"D-K iteration {row['iteration']}: controller order {row['controller_order']}, "
        f"total D-scale order {row['dscale_order']}, gamma achieved {row['gamma']:.4g}, "
        f"peak mu {row['peak_mu']:.4g} ({mode}; mixed-µ peak {row['peak_mu_mixed']:.4g} "
        f"at {row['peak_frequency_rad_s']:.3g} rad/s)"
    )


def format_iterations(iters: list[dict], mode: str | None = None) -> str:
    """Iteration summary like the thesis's Tables 7/8."""
    head = ["Iteration #", "Controller Order", "Total D-Scale Order", "Gamma Achieved", "Peak mu-Value"]
    cols = [
        [str(r["iteration"]) for r in iters],
        [str(r["controller_order"]) for r in iters],
        [str(r["dscale_order"]) for r in iters],
        [f"{r['gamma']:.4g}" for r in iters],
        [f"{r['peak_mu']:.4g}" for r in iters],
    ]
    w = max(len(h) for h in head)
    lines = []
    if mode:
        lines.append(
            f"D-K iteration summary (mode={mode}: "
            + ("real parameters treated as complex" if mode == "complex" else "mixed real/complex D scalings")
            + ")"
        )
    for h, c in zip(head, cols, strict=True):
        lines.append(h.ljust(w) + "  " + "  ".join(x.rjust(8) for x in c))
    return "\n".join(lines)
