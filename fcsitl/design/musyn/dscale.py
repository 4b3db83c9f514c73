"""The D step of D-K iteration: fitting the pointwise D scalings by stable, minimum-phase rational
functions (dkpy's ``d_scale_fit``).

:func:`fit_dscale` fits one scaling ``d(ω)`` at one order; :func:`d_step` fits every block's
scaling of an iterate under one order rule (automatic per-block orders, or one order for all)
and predicts the scaled bound.
"""

from __future__ import annotations

import control as ct
import numpy as np
import slycot

from ...analysis.mu import complexified, frequency_response
from ...errors import DesignError, FcsitlError
from .numdiff import fd_jacobian
from .options import UNIT_SCALING, DKGrid, DKOptions, DKState

__all__ = ["logmag_params", "fit_dscale", "d_step"]


def logmag_params(p, w, n):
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


def _section_bounds(n: int, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the section parameters: corners within ``[lo, hi]`` (log rad/s), damping ratios
    within 0.05 … 20, the gain free."""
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
    return lb, ub


def _starts(omega, d, n: int, k0: float, lb, ub, order: int, random_starts: int) -> list[np.ndarray]:
    """The fit's starts: two sets of log-spaced sections, ``random_starts`` random ones (seeded by
    ``order``) and SLICOT SB10YD's fit when it has the order; each clipped inside the bounds."""
    lw = np.log(omega)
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
    return starts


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
        r = sw * (logmag_params(p, omega, n) - ld)
        last[0], last[1] = np.array(p, copy=True), r
        return r

    def resid_jac(p):
        # scipy's '2-point' Jacobian (same steps, same values), its columns evaluated at once
        f0 = last[1] if last[0] is not None and np.array_equal(last[0], p) else resid(p)
        return fd_jacobian(lambda X: sw[None, :] * (logmag_params(X, omega, n) - ld[None, :]), p, f0, lb, ub)

    lb, ub = _section_bounds(n, lo, hi)
    npar = len(lb)
    starts = _starts(omega, d, n, k0, lb, ub, order, random_starts)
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


def _scaled_norm(Mf, blocks, dvals):
    """max_ω σ̄(D_L M D_R⁻¹) for per-block complex scalings dvals (nf, nblocks)."""
    dl = np.concatenate([np.repeat(dvals[:, [i]], b.cols, axis=1) for i, b in enumerate(blocks)], axis=1)
    dr = np.concatenate([np.repeat(dvals[:, [i]], b.rows, axis=1) for i, b in enumerate(blocks)], axis=1)
    S = dl[:, :, None] * Mf / dr[:, None, :]
    return np.linalg.norm(S, ord=2, axis=(1, 2))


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
    return Ds_new + [UNIT_SCALING], orders_new + [0], ratio_all
