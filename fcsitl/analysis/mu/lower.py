"""µ lower bounds at one frequency: Young & Doyle's power iteration for mixed µ (batched over
matrices and starts), the real-parameter polish (a worst-case-gain search), and the check that
a candidate ``Δ`` makes ``I - M Δ`` singular.
"""

from __future__ import annotations

import numpy as np

from ...errors import FcsitlError
from .blocks import RP_BLOCKS, block_layout, check_shape, pad_square, parse_blocks
from .rank_one import mu_real_rank_one


def det_check(M, Delta) -> float:
    """``|det(I - M Δ)|``: zero (to rounding) when Δ destabilizes."""
    M = np.asarray(M, dtype=complex)
    Delta = np.asarray(Delta, dtype=complex)
    return float(abs(np.linalg.det(np.eye(M.shape[0]) - M @ Delta)))


def real_complex_indices(blocks, real_i, ci):
    """Row/column indices of M for the real scalar blocks ``real_i`` and the complex block ``ci``
    (M is Σcols × Σrows: block i's rows of M are its Δ columns and vice versa)."""
    rows = np.cumsum([0] + [b.cols for b in blocks])
    cols = np.cumsum([0] + [b.rows for b in blocks])
    rr = np.array([rows[i] for i in real_i])
    rc = np.array([cols[i] for i in real_i])
    cr = np.arange(rows[ci], rows[ci + 1])
    cc = np.arange(cols[ci], cols[ci + 1])
    return rr, rc, cr, cc


def _real_plus_complex_delta(M11, M12, M21, M22, a, q, blocks):
    """Δ = diag(a q, Δc) for real scalars a·q and the complex performance block that makes
    I − M Δ singular: Δc = v uᴴ / σ̄ from the SVD of F_u(M, diag(a q)) (rank one, norm 1/σ̄)."""
    Dr = a * np.diag(q)
    F = M22 + M21 @ Dr @ np.linalg.solve(np.eye(Dr.shape[0]) - M11 @ Dr, M12)
    U, sv, Vh = np.linalg.svd(F)
    Dc = (Vh.conj().T[:, :1] @ U[:, :1].conj().T) / sv[0]
    parts, k = [], 0
    for b in blocks:
        if b.kind == "real":
            parts.append(np.array([[a * q[k]]]))
            k += 1
        else:
            parts.append(Dc.reshape(b.rows, b.cols))
    return _assemble(blocks, parts)


def _assemble(blocks, parts) -> np.ndarray:
    """Block-diagonal Δ (Σrows × Σcols) from per-block matrices."""
    nr = sum(b.rows for b in blocks)
    nc = sum(b.cols for b in blocks)
    D = np.zeros((nr, nc), dtype=complex)
    r = c = 0
    for b, P in zip(blocks, parts, strict=True):
        D[r : r + b.rows, c : c + b.cols] = P
        r += b.rows
        c += b.cols
    return D


def _delta_from_q(Mf, blocks, Q, lay):
    """For each unit-ball structured Q (padded, (nf, n, n)), Δ = Q/λ with λ the largest real
    eigenvalue of Z Q (for all-complex structures the largest-modulus one, absorbed by rotating
    the complex blocks). Returns lower (nf,) (0 where no real eigenvalue) and Δ (nf, Σr, Σc)."""
    Z = pad_square(Mf, lay)
    ev = np.linalg.eigvals(Z @ Q)
    nf = Mf.shape[0]
    has_real = any(b.kind == "real" for b in blocks)
    amax = np.max(np.abs(ev), axis=1)
    if has_real:
        isreal = np.abs(ev.imag) <= np.maximum(1e-9 * amax, 1e-13)[:, None]
        mag = np.where(isreal, np.abs(ev.real), -1.0)
        k = np.argmax(mag, axis=1)
        lam = ev.real[np.arange(nf), k]
        ok = mag[np.arange(nf), k] > 0
        rot = np.where(ok, 1.0 / np.where(ok, lam, 1.0), 0.0)
    else:
        k = np.argmax(np.abs(ev), axis=1)
        lamc = ev[np.arange(nf), k]
        ok = np.abs(lamc) > 0
        rot = np.where(ok, 1.0 / np.where(ok, lamc, 1.0), 0.0)
        lam = np.abs(lamc)
    Qs = Q * rot[:, None, None]
    nr = sum(b.rows for b in blocks)
    nc = sum(b.cols for b in blocks)
    D = np.zeros((nf, nr, nc), dtype=complex)
    r = c = 0
    for i, b in enumerate(blocks):
        p = lay.pad_start[i]
        D[:, r : r + b.rows, c : c + b.cols] = Qs[:, p : p + b.rows, p : p + b.cols]
        r += b.rows
        c += b.cols
    return np.where(ok, np.abs(lam), 0.0), D


def _power_iteration(Z, blocks, lay, b0, w0, maxit=150, tol=1e-9):
    """Young & Doyle's power iteration, vectorized over a stack of padded matrices Z (nf, n, n).

    Fixed point: ``Z b = β a``, ``Zᴴ z = β w`` with, per block, ``b_i = Q_i a_i`` and
    ``z_i = Q_iᴴ w_i`` where Q_i is the unit-ball block that aligns ``a_i`` with ``w_i``:
    full blocks ``Q_i = w_i a_iᴴ/(|w_i||a_i|)``, complex scalars the phase of ``a_iᴴ w_i``, real
    scalars ``q_i = sat(Re(w_iᴴ a_i)/|a_i|²)`` (Young & Doyle's real-part rule, which lets real
    blocks take interior values). Returns the block-diagonal Q (nf, n, n) after convergence.
    """
    nf, n, _ = Z.shape
    ZH = np.conj(np.swapaxes(Z, 1, 2))
    b = b0 / np.linalg.norm(b0, axis=1, keepdims=True)
    w = w0 / np.linalg.norm(w0, axis=1, keepdims=True)
    sl = [slice(p, p + s) for p, s in zip(lay.pad_start, lay.pad_size, strict=True)]
    kinds = [blk.kind for blk in blocks]
    nb = len(blocks)
    qs = np.ones((nf, nb), dtype=complex)
    beta_old = np.zeros(nf)
    tiny = 1e-300

    def align(a, w, out_left):
        # out_left=True: z = Q^H w ; False: b = Q a
        out = np.empty_like(a)
        for i, s in enumerate(sl):
            ai, wi = a[:, s], w[:, s]
            na = np.linalg.norm(ai, axis=1)
            nw = np.linalg.norm(wi, axis=1)
            if kinds[i] == "full":
                if out_left:
                    out[:, s] = (nw / np.maximum(na, tiny))[:, None] * ai
                else:
                    out[:, s] = (na / np.maximum(nw, tiny))[:, None] * wi
            elif kinds[i] == "complex":
                c = np.sum(np.conj(ai) * wi, axis=1)
                ph = np.where(np.abs(c) > 0, c / np.maximum(np.abs(c), tiny), 1.0)
                qs[:, i] = ph
                out[:, s] = (np.conj(ph)[:, None] * wi) if out_left else (ph[:, None] * ai)
            else:
                q = np.real(np.sum(np.conj(wi) * ai, axis=1)) / np.maximum(na * na, tiny)
                q = np.clip(q, -1.0, 1.0)
                qs[:, i] = q
                out[:, s] = (q[:, None] * wi) if out_left else (q[:, None] * ai)
        return out

    for _ in range(maxit):
        a = np.einsum("kij,kj->ki", Z, b)
        beta = np.linalg.norm(a, axis=1)
        a /= np.maximum(beta, tiny)[:, None]
        z = align(a, w, True)
        w = np.einsum("kij,kj->ki", ZH, z)
        w /= np.maximum(np.linalg.norm(w, axis=1), tiny)[:, None]
        bn = align(a, w, False)
        b = bn / np.maximum(np.linalg.norm(bn, axis=1), tiny)[:, None]
        if np.all(np.abs(beta - beta_old) <= tol * np.maximum(beta, tiny)):
            break
        beta_old = beta
    Q = np.zeros((nf, n, n), dtype=complex)
    for i, s in enumerate(sl):
        if kinds[i] == "full":
            ai, wi = a[:, s], w[:, s]
            na = np.linalg.norm(ai, axis=1)
            nw = np.linalg.norm(wi, axis=1)
            Q[:, s, s] = np.einsum("ki,kj->kij", wi, np.conj(ai)) / np.maximum(na * nw, tiny)[:, None, None]
        elif kinds[i] == "complex":
            Q[:, s, s] = qs[:, i][:, None, None]
        else:
            Q[:, s, s] = np.real(qs[:, i])[:, None, None]
    return Q


def _polish_real(M, blocks, lower, Delta, n_random=2, rng=None):
    """Worst-case-gain polish for 'real scalars + one complex block' structures.

    For real parameters ``α q`` (``|q| ≤ 1``) the loop is singular for some complex block of
    norm α iff ``α σ̄(F_u(M, α diag q)) ≥ 1`` (µ of one full block is σ̄) or the real loop
    itself is singular. For each direction q we find the first such α (scan, then Brent),
    maximize 1/α over q (Nelder-Mead from the sign vertices, the incoming Δ and random starts)
    and rebuild Δ from the SVD of ``F_u``. The caller verifies ``det(I - M Δ) = 0``.
    """
    from scipy.optimize import brentq, minimize

    real_i = [i for i, b in enumerate(blocks) if b.kind == "real"]
    cplx_i = [i for i, b in enumerate(blocks) if b.kind != "real"]
    if len(cplx_i) != 1 or not real_i or len(real_i) > 6:
        return lower, Delta
    rr, rc, cr, cc = real_complex_indices(blocks, real_i, cplx_i[0])
    M11, M12 = M[np.ix_(rr, rc)], M[np.ix_(rr, cc)]
    M21, M22 = M[np.ix_(cr, rc)], M[np.ix_(cr, cc)]
    nr = len(real_i)
    # α* lies in [1/σ̄(M), 1/σ̄(M22)]: µ ≤ σ̄(M), and q = 0 reaches α = 1/σ̄(M22)
    a_lo = 1.0 / max(np.linalg.norm(M, 2), 1e-300)
    s22 = np.linalg.norm(M22, 2)
    a_hi = 1.0 / s22 * (1 + 1e-9) if s22 > 0 else (1.0 / lower if lower > 0 else a_lo * 1e3)

    def gains(alphas, q):
        """α σ̄(F_u(M, α diag q)) for the 1-D array ``alphas`` (one eigendecomposition per q)."""
        Qd = np.diag(q)
        lam, V = np.linalg.eig(M11 @ Qd)
        try:
            Vi = np.linalg.inv(V)
        except np.linalg.LinAlgError:
            Vi = np.linalg.pinv(V)
        C = (M21 @ Qd @ V)[:, None, :] * (Vi @ M12).T[None, :, :]  # C[i,k,j] = L[i,j] R[j,k]
        vector = 1 in M22.shape
        realpos = (np.abs(lam.imag) <= 1e-12 * (1 + np.abs(lam))) & (lam.real > 0)
        a_s = 1.0 / lam.real[realpos].max() if np.any(realpos) else np.inf

        def g(al):
            F = M22[None] + al[:, None, None] * np.einsum("ikj,aj->aik", C, 1.0 / (1.0 - al[:, None] * lam[None, :]))
            if vector:
                nrm = np.sqrt(np.sum(F.real**2 + F.imag**2, axis=(1, 2)))
            else:
                nrm = np.linalg.norm(F, ord=2, axis=(1, 2))
            # singular real loop inside the step: a real eigenvalue 1/α crossed
            return np.where(al >= a_s, np.inf, al * nrm)

        return g if alphas is None else g(alphas)

    def alpha_star(q):
        al = np.geomspace(a_lo, a_hi, 48)
        gq = gains(None, q)
        g = gq(al)
        idx = np.flatnonzero(g >= 1.0)
        if idx.size == 0:
            return np.inf
        j = idx[0]
        if j == 0:
            return al[0]
        lo = al[j - 1]
        hi = al[j]
        if not np.isfinite(g[j]):
            return hi  # singular real loop (rare); conservative
        try:
            return brentq(lambda a: gq(np.array([a]))[0] - 1.0, max(lo, 1e-300), hi, xtol=1e-12 * hi, rtol=1e-12)
        except ValueError:
            return hi

    rng = rng or np.random.default_rng(0)
    starts = []
    if Delta is not None:
        dq = np.array([Delta[c, r].real for r, c in zip(rr, rc, strict=True)])
        if np.max(np.abs(dq)) > 0:
            starts.append(dq / np.max(np.abs(dq)))
    if nr <= 4:
        for k in range(2**nr):
            starts.append(np.array([1.0 if (k >> j) & 1 else -1.0 for j in range(nr)]))
    for _ in range(n_random):
        starts.append(rng.uniform(-1, 1, nr))

    def obj(p):
        return alpha_star(np.clip(p, -1.0, 1.0))

    scored = sorted(((obj(s), i, s) for i, s in enumerate(starts)), key=lambda t: t[0])
    best_a, best_q = scored[0][0], scored[0][2]
    for val, _, s in scored[:2]:
        if not np.isfinite(val):
            continue
        res = minimize(obj, s, method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12 * val, "maxfev": 200 * nr})
        if res.fun < best_a:
            best_a, best_q = float(res.fun), np.clip(res.x, -1, 1)
    if not np.isfinite(best_a):
        return lower, Delta
    D = _real_plus_complex_delta(M11, M12, M21, M22, best_a, best_q, blocks)
    return _structured_norm_inv(D, blocks), D


def power_lower_batch(Mf, blocks, n_starts: int = 1, seed: int = 0, tol: float = 1e-8):
    """Power-iteration µ lower bound, vectorized over a stack of matrices.

    Young & Doyle's power iteration from the singular vectors of each matrix and ``n_starts``
    random starts; each candidate Δ is verified (``det(I − M Δ) ≈ 0``, see :func:`mu_lower`).

    Parameters
    ----------
    Mf : (nf, Σcols, Σrows) complex array
        Matrices (e.g. a frequency response).
    blocks : sequence of Block
        Parsed structure (:func:`parse_blocks`).
    n_starts : int
        Random starts besides the deterministic one.
    seed : int
        Seed of the random starts.
    tol : float
        Acceptance tolerance of the determinant check.

    Returns
    -------
    lower : (nf,) array
        ``1/σ̄(Δ)`` per matrix (0 where no verified Δ was found).
    Delta : (nf, Σrows, Σcols) complex array
        The verified structured perturbations.
    """
    blocks = parse_blocks(blocks)
    lay = block_layout(blocks)
    nf = Mf.shape[0]
    Z = pad_square(Mf, lay)
    n = lay.n
    rng = np.random.default_rng(seed)
    U, s, Vh = np.linalg.svd(Z)
    starts = [(np.conj(Vh[:, 0, :]), U[:, :, 0])]
    for _ in range(n_starts):
        starts.append(
            (
                rng.normal(size=(nf, n)) + 1j * rng.normal(size=(nf, n)),
                rng.normal(size=(nf, n)) + 1j * rng.normal(size=(nf, n)),
            )
        )
    best = np.zeros(nf)
    bestD = np.zeros((nf, sum(b.rows for b in blocks), sum(b.cols for b in blocks)), dtype=complex)
    for b0, w0 in starts:
        Q = _power_iteration(Z, blocks, lay, b0, w0)
        lam, D = _delta_from_q(Mf, blocks, Q, lay)
        for k in np.flatnonzero(lam > best):
            if _valid(Mf[k], D[k], tol):
                best[k], bestD[k] = _structured_norm_inv(D[k], blocks), D[k]
    return best, bestD


def mu_lower(
    M, blocks=RP_BLOCKS, *, n_starts: int = 4, seed: int = 0, polish: bool = False, tol: float = 1e-8
) -> tuple[float, np.ndarray | None]:
    """µ lower bound by power iteration, with the perturbation that achieves it.

    Parameters
    ----------
    M : array_like, complex
        The matrix.
    blocks : block structure
    n_starts : int
        Random restarts besides the deterministic start (singular vectors of M).
    seed : int
        Seed of the restarts (the result is deterministic).
    polish : bool
        Also run the worst-case-gain search over the real parameters (structures of real
        scalars and one complex block; ~0.05-0.2 s). Power iteration alone often fails on real
        parameters (real µ is discontinuous; Young & Doyle report the same).
    tol : float
        A candidate Δ is accepted only if ``|det(I - M Δ)| ≤ tol·(1 + ‖M‖‖Δ‖)^n``.

    Returns
    -------
    lower : float
        ``1/σ̄(Δ)`` (0 if no destabilizing Δ was found).
    Delta : ndarray or None
        Structured Δ (Σrows × Σcols) with ``det(I - M Δ) ≈ 0``.
    """
    blocks = parse_blocks(blocks)
    M = np.asarray(M, dtype=complex)
    if M.ndim != 2:
        raise FcsitlError("mu_lower takes one matrix; use mu_sweep for a frequency response")
    check_shape(M, blocks)
    if np.linalg.norm(M) == 0 or not np.all(np.isfinite(M)):
        return 0.0, None
    best, bestD = 0.0, None
    if all(b.kind == "real" for b in blocks):
        ex = mu_real_rank_one(M, blocks, check_rank=True)
        if ex is not None and ex[1] is not None and _valid(M, ex[1], tol):
            best, bestD = ex
    lo, D = power_lower_batch(M[None], blocks, n_starts=n_starts, seed=seed, tol=tol)
    if lo[0] > best:
        best, bestD = float(lo[0]), D[0]
    if polish:
        lo2, D2 = _polish_real(M, blocks, best, bestD, rng=np.random.default_rng(seed))
        if D2 is not None and lo2 > best * (1 + 1e-12) and _valid(M, D2, tol):
            best, bestD = lo2, D2
    return float(best), bestD


def _structured_norm_inv(D, blocks) -> float:
    """1 / max block norm of Δ (σ̄ of block-diagonal Δ)."""
    r = c = 0
    m = 0.0
    for b in blocks:
        m = max(m, float(np.linalg.norm(D[r : r + b.rows, c : c + b.cols], 2)))
        r += b.rows
        c += b.cols
    return 1.0 / m if m > 0 else 0.0


def _valid(M, D, tol) -> bool:
    n = M.shape[0]
    scale = (1.0 + np.linalg.norm(M, 2) * np.linalg.norm(D, 2)) ** n
    return det_check(M, D) <= tol * scale
