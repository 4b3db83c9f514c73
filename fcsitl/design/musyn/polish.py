"""The µ-K polish: local optimization of a low-order controller's coefficients on the
real-parameter robust-performance level sampled over the δ box, and its judgement by the refined
mixed-µ upper bound (:func:`polish_and_judge`).

Rooms of the polish: :class:`SampledRP` is the objective (pure functions of the varied
coefficients and the level), :func:`polish_step` one trust-region round, :func:`mu_k_polish`
the rounds, :func:`rp_levels_and_gradient` and :func:`rightmost_pole_gradient` the closed-form
derivatives SLSQP gets.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence

import control as ct
import numpy as np
import scipy.linalg

from ...analysis.mu import RP_BLOCKS, frequency_response, parse_blocks
from ...errors import DesignError, FcsitlError
from ..reduce import reduce_controller
from .lft import canonical_realization, lft_abcd, tf_coeffs
from .mugrid import mixed_peak
from .numdiff import SLSQP_EPS, slsqp_jacobian
from .report import format_polish

__all__ = [
    "rightmost_pole_gradient",
    "rp_levels_and_gradient",
    "SampledRP",
    "polish_step",
    "mu_k_polish",
    "polish_and_judge",
]


def rightmost_pole_gradient(matrices, x, rows=None, spectrum=None):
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
    spectrum : callable, optional
        ``spectrum(x)`` → ``(matrices(x, None), their eigenvalues)`` when the caller has them
        already (the constraint's value at the same ``x``); default: computed here.

    Returns
    -------
    (m,) array or None
        None where the rightmost eigenvalue is not simple (its derivative does not exist) or a
        matrix does not exist; the caller differences the constraint then.
    """
    x = np.asarray(x, float)
    mats, ev = spectrum(x) if spectrum is not None else (matrices(x, None), None)
    if mats is None:
        return None
    j = int(np.argmax((np.linalg.eigvals(mats) if ev is None else ev).real.max(axis=1)))
    lam, W, V = scipy.linalg.eig(mats[j], left=True, right=True)
    i = int(np.argmax(lam.real))
    v, w = V[:, i], W[:, i]
    wv = np.vdot(w, v)
    gap = np.min(np.abs(np.delete(lam, i) - lam[i])) if len(lam) > 1 else np.inf
    if abs(wv) < 1e-10 * np.linalg.norm(w) * np.linalg.norm(v) or gap < 1e-8 * max(1.0, abs(lam[i])):
        return None
    h = SLSQP_EPS * np.maximum(1.0, np.abs(x))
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


def rp_levels_and_gradient(x, s, p11, p12, p21, p22, num0, den0, inum, iden, dl, *, N=None, spow=None):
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
    N, spow : arrays, optional
        ``p12 * p21`` and ``s ** r`` (row ``r``, up to the controller's order) when the caller
        keeps them for a fixed set of pairs (the same numbers as computed here).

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
    if N is None:
        N = p12 * p21
    M = p11 + q[:, None, None] * N
    d = (dl / t)[:, None, :]
    M11, M12, M21, M22 = M[:, :nr, :nr], M[:, :nr, nr:], M[:, nr:, :nr], M[:, nr:, nr:]
    N11, N12, N21, N22 = N[:, :nr, :nr], N[:, :nr, nr:], N[:, nr:, :nr], N[:, nr:, nr:]
    M11D = M11 * d
    A = np.eye(nr) - M11D  # I - M11 Δ
    X = np.linalg.solve(A, M12)
    M21D = M21 * d
    F = M22 + M21D @ X
    if 1 not in F.shape[-2:]:
        raise FcsitlError("the polish's gradient needs a vector performance channel")
    sig = np.sqrt(np.sum(np.abs(F) ** 2, axis=(-2, -1)))
    # dF/dq = N22 + N21 Δ X + M21 Δ A⁻¹ (N12 + N11 Δ X);  dF/dt = -(M21 Δ X + M21 Δ A⁻¹ M11 Δ X) / t
    # Y and Z in one solve (LAPACK solves each column as it would alone: the same numbers, tested)
    YZ = np.linalg.solve(A, np.concatenate([N12 + (N11 * d) @ X, M11D @ X], axis=-1))
    ny = N12.shape[-1]
    Y, Z = YZ[..., :ny], YZ[..., ny:]
    Fq = N22 + (N21 * d) @ X + M21D @ Y
    Ft = -(M21D @ X + M21D @ Z) / t
    cF = np.conj(F)
    gq = np.sum(cF * Fq, axis=(-2, -1)) / sig
    gt = np.real(np.sum(cF * Ft, axis=(-2, -1))) / sig
    # dK/dp: a numerator coefficient c s^r enters as c s^r / den, a denominator one as -K c s^r / den
    if spow is None:
        spow = [s**r for r in range(max(len(num), len(den)))]
    cols = [num[i] * spow[len(num) - 1 - i] / kd for i in inum]
    cols += [-k * den[i] * spow[len(den) - 1 - i] / kd for i in iden]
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


class SampledRP:
    """The polish's objective: the real-parameter RP level of ``F_l(P, K)`` sampled over the δ box.

    ``K = num(s)/den(s)`` with every nonzero coefficient of the start ``num0/den0`` varied as
    ``c_i0·exp(p_i)``; a point of the optimization is ``x = (p, t)``, ``t`` the level that scales
    the sampled δ by ``1/t``. Everything here is a pure function of ``(p, t)`` on the plant's
    frequency response on ``w`` (computed once) and its state-space matrices.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant (real scalar blocks, one performance block, SISO controller).
    num0, den0 : arrays
        The start controller's numerator and monic denominator (highest power first).
    nmeas, ncon : int
    nr : int
        Number of real scalar blocks (the first ``nr`` inputs / outputs of ``P``).
    w : (nf,) array, rad/s
        The sampled level's frequencies.
    levels : sequence of float
        Each real parameter's sample values (the box ``product(levels)``).
    stab_margin : float
        A sampled loop counts as stable when its rightmost pole is below ``-stab_margin``.
    """

    def __init__(self, P, num0, den0, nmeas, ncon, nr, w, levels, stab_margin):
        self.num0, self.den0 = num0, den0
        self.inum = np.flatnonzero(num0)
        self.iden = np.flatnonzero(den0[1:]) + 1
        self.nmeas, self.ncon, self.nr = nmeas, ncon, nr
        self.stab_margin = stab_margin
        self.s = 1j * w
        self.P_abcd = tuple(np.asarray(X, float) for X in (P.A, P.B, P.C, P.D))
        Pf = frequency_response(P, w)  # (nf, nz+1, nw+1)
        nz, nw = Pf.shape[1] - nmeas, Pf.shape[2] - ncon
        self.P11, self.P12, self.P21, self.P22 = Pf[:, :nz, :nw], Pf[:, :nz, nw:], Pf[:, nz:, :nw], Pf[:, nz:, nw:]
        self.dl = np.array(list(itertools.product(np.asarray(levels, float), repeat=nr)))  # (ns, nr)
        self.vector_perf = 1 in (nz - nr, nw - nr)  # the exact gradient (rp_levels_and_gradient) applies

    @property
    def npar(self) -> int:
        return len(self.inum) + len(self.iden)

    def unpack(self, p):
        """The controller's numerator and denominator at ``p``."""
        num, den = self.num0.copy(), self.den0.copy()
        num[self.inum] = self.num0[self.inum] * np.exp(p[: len(self.inum)])
        den[self.iden] = self.den0[self.iden] * np.exp(p[len(self.inum) :])
        return num, den

    def sliced(self, idx):
        """The plant's frequency response at grid indices ``idx`` (cached per constraint set)."""
        sl = slice(None) if idx is None else idx
        return self.s[sl], self.P11[sl], self.P12[sl], self.P21[sl], self.P22[sl, 0, 0]

    def levels_at(self, p, t, pairs=None, cache=None):
        """σ̄ of the perturbed performance channel at (sample, frequency) pairs (all if None)."""
        nr, dl = self.nr, self.dl
        num, den = self.unpack(p)
        ss_, p11, p12, p21, p22 = cache if cache is not None else self.sliced(None if pairs is None else pairs[:, 1])
        k = np.polyval(num, ss_) / np.polyval(den, ss_)
        M = (p11 + p12 * (k / (1.0 - p22 * k))[:, None, None] * p21)[None]
        Dl = (dl / t)[:, None, :] if pairs is None else (dl[pairs[:, 0]] / t)[None]
        M11, M12, M21, M22 = M[..., :nr, :nr], M[..., :nr, nr:], M[..., nr:, :nr], M[..., nr:, nr:]
        X = np.linalg.solve(np.eye(nr) - M11 * Dl[..., None, :], M12)  # (I - M11 Δ)^-1 M12
        F = M22 + (M21 * Dl[..., None, :]) @ X
        if 1 in F.shape[-2:]:
            return np.sqrt(np.sum(np.abs(F) ** 2, axis=(-2, -1)))
        return np.linalg.norm(F, ord=2, axis=(-2, -1))

    def pair_constants(self, cache):
        """What :meth:`levels_jacobian` needs of a fixed set of pairs besides ``x``: ``p12 p21``
        and the powers of ``s`` (computed once per polish round)."""
        ss_, _, p12, p21, _ = cache
        return {"N": p12 * p21, "spow": [ss_**r for r in range(max(len(self.num0), len(self.den0)))]}

    def levels_jacobian(self, x, pairs, cache, constants=None):
        """The derivative of :meth:`levels_at` at ``pairs`` with respect to ``x = (p, t)``."""
        ss_, p11, p12, p21, p22 = cache
        dl = self.dl[pairs[:, 0]]
        args = (x, ss_, p11, p12, p21, p22, self.num0, self.den0, self.inum, self.iden, dl)
        return rp_levels_and_gradient(*args, **(constants or {}))[1]

    def close_samples(self, loop, d, t):
        """State matrices of ``loop`` (``lft_abcd``'s, stacked or not) closed with diag(d / t)
        (``d``: (k, nr) samples, ``t``: scalar or (k, 1)); None where ``I - Δ D11`` is singular."""
        nr = self.nr
        Acl, Bcl, Ccl, Dcl = loop
        B1, C1, D11 = Bcl[..., :nr], Ccl[..., :nr, :], Dcl[..., :nr, :nr]
        Dd = np.zeros((len(d), nr, nr))
        Dd[:, np.arange(nr), np.arange(nr)] = d / t
        try:
            Xd = np.linalg.solve(np.eye(nr) - Dd @ D11, Dd)
        except np.linalg.LinAlgError:
            return None
        return Acl + B1 @ Xd @ C1

    def sampled_matrices(self, x, samples=None):
        """The closed-loop state matrices of the perturbed loops at ``x = (p, t)``, one per
        sampled δ (scaled by 1/t; ``samples``: their indices, all if None); None where a
        sample's ``I - Δ D11`` is singular."""
        loop = lft_abcd(self.P_abcd, canonical_realization(*self.unpack(x[:-1])), self.nmeas, self.ncon)
        return self.close_samples(loop, self.dl if samples is None else self.dl[samples], x[-1])

    def sample_rows(self, X, j):
        """Sample ``j``'s perturbed closed-loop state matrix at every row ``x = (p, t)`` of ``X``,
        the controllers stacked through one :func:`lft_abcd` (the perturbed points of
        :func:`rightmost_pole_gradient`); None where ``I - Δ D11`` is singular."""
        ks = [canonical_realization(*self.unpack(x[:-1])) for x in X]
        loop = lft_abcd(self.P_abcd, tuple(np.stack([k[i] for k in ks]) for i in range(4)), self.nmeas, self.ncon)
        return self.close_samples(loop, np.repeat(self.dl[j][None, :], len(X), axis=0), X[:, -1:])

    def worst_poles(self, X):
        """Largest real part of the closed-loop poles over the sampled δ (scaled by 1/t) for every
        row ``x = (p, t)`` of ``X``; inf where a sample's ``I - Δ D11`` is singular."""
        out = np.empty(len(X))
        mats, rows = [], []
        for j, x in enumerate(X):
            m = self.sampled_matrices(x)
            if m is None:
                out[j] = np.inf
                continue
            mats.append(m)
            rows.append(j)
        ev = None
        if rows:
            ev = np.linalg.eigvals(np.stack(mats))
            out[rows] = ev.real.max(axis=(1, 2))
        if len(X) == 1:  # the constraint's value at one point: its gradient at the same point reuses it
            self._spectrum = (np.array(X[0], copy=True), mats[0] if rows else None, None if ev is None else ev[0])
        return out

    def spectrum(self, x):
        """``(sampled_matrices(x), their eigenvalues)``, from the last single-point
        :meth:`worst_poles` when it was at ``x`` (SLSQP asks for a constraint's value, then its
        gradient, at one point)."""
        last = getattr(self, "_spectrum", None)
        if last is not None and np.array_equal(last[0], x):
            return last[1], last[2]
        return self.sampled_matrices(x), None

    def worst_pole(self, p, t):
        return float(self.worst_poles(np.r_[p, t][None, :])[0])

    def objective(self, p, t):
        """max σ̄ over samples and grid with the samples scaled by 1/t (inf if a loop is unstable)."""
        if self.worst_pole(p, t) >= -self.stab_margin:
            return np.inf
        return float(self.levels_at(p, t).max())

    def fixed_point(self, p, t):
        """The sampled RP level: the root of objective(p, t) = t (objective is non-increasing in
        t: a larger t shrinks the sampled box). Secant steps on objective(p, t) - t from a first
        fixed-point step (the fixed-point steps alone converge linearly, ~15 evaluations to 1e-9;
        the secant in 3-5), then bisection if needed."""
        v = self.objective(p, t)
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
            v = self.objective(p, t)
        return self.bisect_level(p, t)

    def bisect_level(self, p, t):
        """The root of objective(p, ·) = · by bisection around ``t`` (inf if none up to 1e6)."""
        lo, hi = t, t
        while not self.objective(p, hi) <= hi:
            hi *= 1.5
            if hi > 1e6:
                return np.inf
        while self.objective(p, lo) <= lo and lo > 1e-9:
            lo /= 1.5
        while hi - lo > 1e-9 * hi:
            mid = 0.5 * (lo + hi)
            if self.objective(p, mid) <= mid:
                hi = mid
            else:
                lo = mid
        return hi


def polish_step(prob: SampledRP, p, t, tr):
    """One trust-region round of the polish: SLSQP on the epigraph ``min t`` s.t. ``σ̄ ≤ t`` at the
    (sample, frequency) pairs whose level is above 0.9 of the maximum and the sampled loops
    stable, with ``p`` within ``tr`` of the current point and ``t`` within a factor 2.

    Returns
    -------
    (pn, tn) : (array, float)
        The step's point and its sampled level (inf when the step does not improve on ``t`` or
        the optimizer failed).
    """
    from scipy.optimize import minimize

    stab_margin = prob.stab_margin
    lv = prob.levels_at(p, t)
    pairs = np.argwhere(lv > 0.9 * lv.max())
    cache = prob.sliced(pairs[:, 1])
    constants = prob.pair_constants(cache)

    def cons(x):
        return x[-1] - prob.levels_at(x[:-1], x[-1], pairs, cache).ravel()

    def scon(x):
        return -stab_margin - prob.worst_pole(x[:-1], x[-1])

    bounds = [(pi - tr, pi + tr) for pi in p] + [(0.5 * t, 2.0 * t)]
    unit = np.zeros(len(p) + 1)
    unit[-1] = 1.0

    def cons_jac(x):
        J = -prob.levels_jacobian(x, pairs, cache, constants)
        J[:, -1] += 1.0
        return J

    def scon_jac(x):
        g = rightmost_pole_gradient(prob.sampled_matrices, x, prob.sample_rows, prob.spectrum)
        if g is not None:
            return -g
        return slsqp_jacobian(lambda X: (-stab_margin - prob.worst_poles(X))[:, None], x, bounds)

    pn = p
    try:
        r = minimize(
            lambda x: x[-1],
            np.r_[p, t],
            method="SLSQP",
            jac=lambda x: unit,  # what SLSQP's differences of x[-1] give, to the bit
            constraints=[
                # a matrix performance channel: SLSQP's own differences of the levels
                {"type": "ineq", "fun": cons, "jac": cons_jac} if prob.vector_perf else {"type": "ineq", "fun": cons},
                {"type": "ineq", "fun": scon, "jac": scon_jac},
            ],
            bounds=bounds,
            options={"maxiter": 50},
        )
        pn = r.x[:-1]
        # the step improves iff the level's root is below c: with objective(pn, ·) - · decreasing
        # that is objective(pn, c) <= c, one evaluation (a failed step's root would take ~40)
        c = t * (1 - 1e-7)
        tn = prob.fixed_point(pn, max(r.x[-1], 1e-3)) if prob.objective(pn, c) <= c else np.inf
    except (ValueError, np.linalg.LinAlgError, RuntimeError):
        tn = np.inf
    return pn, tn


def _balanced(num, den) -> ct.StateSpace:
    """``num/den`` as a state-space controller, balanced when it is stable (the canonical
    realization spans ~10 decades in its coefficients)."""
    A, B, C, D = canonical_realization(num, den)
    Kp = ct.ss(A, B, C, D)
    if Kp.nstates and np.all(np.linalg.eigvals(A).real < 0):
        try:
            Kb = ct.balred(Kp, Kp.nstates, method="truncate")
            Kp = ct.ss(Kb.A, Kb.B, Kb.C, Kb.D)
        except Exception:  # keep the canonical realization
            pass
    return Kp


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
    performance level over a sample of the real parameters (:class:`SampledRP`): for every ``δ`` in
    ``product(levels)`` (the box's vertices, edge midpoints and centre by default) the perturbed
    loop ``F_u(F_l(P, K), diag(δ)/t)`` must be stable and its performance channel must satisfy
    ``σ̄ ≤ t`` at every frequency of a 400-point grid (``omega`` widened by a decade each side);
    ``t`` is minimized (:func:`polish_step`: SLSQP on the epigraph, constraints kept where σ̄ > 0.9·max, trust region
    on ``p`` that grows on success and halves on failure). Since the sampled ``δ`` lie in the
    box, ``t`` is a lower bound of the loop's real-parameter RP µ; the caller judges the result by
    the mixed-µ upper bound (:func:`dk_iteration` does).

    Supported structures: any number of real scalar blocks followed by one full complex
    performance block; SISO controller (``nmeas = ncon = 1``).

    Returns
    -------
    (K_polished, info) : (control.StateSpace, dict)
        ``info``: ``order``, ``reduction`` (``'truncate'``, ``'matchdc'`` or ``'none'``), ``objective_start``, ``objective`` (sampled level t), ``rounds``,
        ``seconds``.
    """
    blocks = parse_blocks(blocks)
    if nmeas != 1 or ncon != 1:
        raise FcsitlError("mu_k_polish: SISO controllers only (nmeas = ncon = 1)")
    if any(b.kind != "real" for b in blocks[:-1]) or blocks[-1].kind == "real":
        raise FcsitlError("mu_k_polish: the structure must be real scalars followed by one complex performance block")
    t0 = time.perf_counter()
    omega = np.logspace(-3, 3, 120) if omega is None else np.asarray(omega, float)
    w = np.geomspace(omega[0] / 10, omega[-1] * 10, n_freq)
    Kr, reduction = _stabilizing_reduction(P, ct.ss(K), order, nmeas, ncon)
    num0, den0 = tf_coeffs(Kr)
    prob = SampledRP(P, num0, den0, nmeas, ncon, len(blocks) - 1, w, levels, stab_margin)
    p = np.zeros(prob.npar)
    t = prob.fixed_point(p, 1.0)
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
        pn, tn = polish_step(prob, p, t, tr)
        if tn < t * (1 - 1e-7):
            p, t = pn, tn
            tr = min(tr * 1.5, 0.5)
        else:
            tr /= 2
    Kp = _balanced(*prob.unpack(p))
    return Kp, {
        "order": int(Kp.nstates),
        "reduction": reduction,
        "objective_start": float(t_start),
        "objective": float(t),
        "rounds": rounds,
        "seconds": time.perf_counter() - t0,
    }


def polish_and_judge(P, K, nmeas, ncon, blocks, omega, order, max_rounds, progress, n_freq=400, *, before_lower=None):
    """:func:`mu_k_polish` of ``K``; the polished controller is kept only if its refined
    mixed-µ peak (:func:`~.mugrid.mixed_peak`) is lower than ``K``'s.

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
        progress(format_polish(pinfo))
    return (Kp if accepted else K), pinfo
