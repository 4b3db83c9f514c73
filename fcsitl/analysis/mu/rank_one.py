"""Real µ of a rank-one matrix in closed form (a linear program over the box), exact for the thesis's
robust-stability ``M11`` (the three parameters enter through one channel).
"""

from __future__ import annotations

import numpy as np

from .blocks import RS_BLOCKS


def mu_real_rank_one(M, blocks=RS_BLOCKS, *, check_rank: bool = True, rank_tol: float = 1e-6):
    """Exact µ for a rank-one M with real scalar blocks only.

    With ``M = a bᵀ`` (rank one) and ``z_i = M_ii = a_i b_i``,
    ``det(I - M diag δ) = 1 - Σ δ_i z_i``, so µ is the LP value
    ``max{Σ δ_i Re z_i : Σ δ_i Im z_i = 0, |δ_i| ≤ 1} = min_x Σ |Re z_i + x Im z_i|``
    (Young's rank-one formula); for real z it is ``Σ |z_i|``. Solved exactly by vertex
    enumeration of the LP.

    Returns
    -------
    (mu, Delta) or None
        None when M is not numerically rank one (``σ₂ > rank_tol σ₁``) or a block is not real.
    """
    M = np.asarray(M, dtype=complex)
    if not all(b.kind == "real" for b in blocks):
        return None
    if check_rank and M.shape[0] > 1:
        s = np.linalg.svd(M, compute_uv=False)
        if s[0] == 0 or s[1] > rank_tol * s[0]:
            return None
    z = np.diag(M)
    mu, delta = rank_one_lp(z[None, :])
    if mu[0] <= 0:
        return 0.0, None
    return float(mu[0]), np.diag(delta[0] / mu[0]).astype(complex)


def rank_one_lp(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorized exact real µ of rank-one matrices from their diagonals z (nf × nr).

    Solves ``max Σ δ_i Re z_i  s.t.  Σ δ_i Im z_i = 0, |δ_i| ≤ 1`` exactly by enumerating the
    vertices of the feasible polytope: every sign pattern with all coordinates at ±1 that meets
    the equality (to rounding), and every pattern with one free coordinate fixed by it. Returns
    µ (nf,) and the maximizing δ (nf × nr) with Σ δ z = µ (real, ≥ 0).
    """
    z = np.atleast_2d(np.asarray(z, dtype=complex))
    nf, nr = z.shape
    c, a = z.real, z.imag
    scale = np.sum(np.abs(z), axis=1) + 1e-300
    signs = np.array([[1.0 if (k >> j) & 1 else -1.0 for j in range(nr)] for k in range(2**nr)])
    # all coordinates at the bounds
    val = signs @ c.T  # (2^nr, nf)
    feas = np.abs(signs @ a.T) <= 1e-12 * scale[None, :]
    best = np.where(feas, val, -np.inf).max(axis=0)
    kbest = np.where(feas, val, -np.inf).argmax(axis=0)
    best_delta = signs[kbest].copy()
    best = np.where(np.isfinite(best), best, 0.0)
    best_delta[~feas.any(axis=0)] = 0.0
    # one free coordinate j, the others at the bounds
    for j in range(nr):
        others = [i for i in range(nr) if i != j]
        aj = a[:, j]
        ok_a = np.abs(aj) > 1e-14 * scale
        for k in range(2 ** (nr - 1)):
            sg = np.array([1.0 if (k >> t) & 1 else -1.0 for t in range(nr - 1)])
            rest_a = a[:, others] @ sg
            dj = np.where(ok_a, -rest_a / np.where(ok_a, aj, 1.0), 0.0)
            feas_j = ok_a & (np.abs(dj) <= 1.0 + 1e-12)
            dj = np.clip(dj, -1.0, 1.0)
            v = c[:, others] @ sg + c[:, j] * dj
            better = feas_j & (v > best)
            if np.any(better):
                best = np.where(better, v, best)
                full = np.zeros((nf, nr))
                full[:, others] = sg
                full[:, j] = dj
                best_delta[better] = full[better]
    best = np.maximum(best, 0.0)
    best_delta[best <= 0] = 0.0
    return best, best_delta


def all_rank_one(Mf, tol: float = 1e-6) -> bool:
    """True if every matrix of the stack ``Mf`` (nf, p, m) is numerically rank one
    (``σ₂ ≤ tol·σ₁``; a one-row stack always is)."""
    if Mf.shape[1] == 1:
        return True
    s = np.linalg.svd(Mf, compute_uv=False)
    return bool(np.all(s[:, 1] <= tol * np.maximum(s[:, 0], 1e-300)))
