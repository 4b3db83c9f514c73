"""µ lower bound from the sign vertices of the real parameters, vectorized over frequency: along
each vertex direction ``q`` the smallest ``α`` with ``α σ̄(F_u(M, α diag q)) ≥ 1`` (a log scan, then
Illinois steps), the complex block from the SVD of ``F_u``, each candidate ``Δ`` verified.
"""

from __future__ import annotations

import numpy as np

from .blocks import parse_blocks
from .lower import real_complex_indices


def _fu_gain_factory(M11, M12, M21, M22, q):
    """``g(α) = α σ̄(F_u(M, α diag q))`` for a stack of matrices, vectorized over α (…, nf).

    ``F_u = M22 + α M21 diag(q) (I − α M11 diag(q))⁻¹ M12`` through one eigendecomposition of
    ``M11 diag(q) = V Λ V⁻¹`` per frequency; ``g = inf`` from the first real positive 1/λ (the
    real loop alone is singular there). Returns None if some V is singular.
    """
    X = M11 * q[None, None, :]
    lam, V = np.linalg.eig(X)
    try:
        Vi = np.linalg.inv(V)
    except np.linalg.LinAlgError:
        return None
    L = np.einsum("fij,j,fjk->fik", M21, q, V)  # M21 diag(q) V
    R = Vi @ M12
    C = L[:, :, None, :] * np.swapaxes(R, 1, 2)[:, None, :, :]  # C[f,i,k,j] = L[f,i,j] R[f,j,k]
    realpos = (np.abs(lam.imag) <= 1e-12 * (1 + np.abs(lam))) & (lam.real > 0)
    a_sing = np.where(realpos, 1.0 / np.where(realpos, lam.real, 1.0), np.inf).min(axis=1)
    vector = 1 in M22.shape[1:]

    def gain(alpha):
        inv_den = 1.0 / (1.0 - alpha[..., None] * lam)  # (..., nf, nr)
        F = M22 + alpha[..., None, None] * np.einsum("fikj,...fj->...fik", C, inv_den)
        if vector:  # σ̄ of a row or column is its Euclidean norm (no SVD)
            nrm = np.sqrt(np.sum(F.real**2 + F.imag**2, axis=(-2, -1)))
        else:
            nrm = np.linalg.norm(F, ord=2, axis=(-2, -1))
        return np.where(alpha >= a_sing, np.inf, alpha * nrm)

    return gain


def _first_crossing(gain, a_lo, a_hi, n_scan, n_iter):
    """Smallest α of a log scan over ``[a_lo, a_hi]`` with ``gain(α) ≥ 1``, then refined inside
    its scan bracket by the Illinois method (regula falsi, bisection where the gain is not
    finite). Returns ``(alpha, hit)``: ``alpha`` the bracket's upper end (``gain(alpha) ≥ 1``),
    ``hit`` False where the scan found no crossing."""
    nf = a_lo.shape[0]
    t = np.linspace(0.0, 1.0, n_scan)[:, None]
    grid = a_lo[None, :] * (a_hi / a_lo)[None, :] ** t  # (n_scan, nf)
    g = gain(grid)
    hit = g >= 1.0
    anyhit = hit.any(axis=0)
    j = np.argmax(hit, axis=0)
    ar = np.arange(nf)
    hi = grid[j, ar]
    g_hi = g[j, ar]
    lo = np.where(j > 0, grid[np.maximum(j - 1, 0), ar], hi)
    g_lo = np.where(j > 0, g[np.maximum(j - 1, 0), ar], g_hi)
    # h = g - 1: h(lo) < 0 <= h(hi) on each open bracket
    h_lo, h_hi = g_lo - 1.0, g_hi - 1.0
    side = np.zeros(nf, dtype=int)
    active = anyhit & (j > 0)
    for _ in range(n_iter):
        if not active.any():
            break
        fin = np.isfinite(h_hi)
        w = np.where(fin, h_hi - h_lo, 1.0)
        mid = np.where(fin & (w > 0), hi - h_hi * (hi - lo) / np.where(w > 0, w, 1.0), 0.5 * (lo + hi))
        # keep the new point strictly inside the bracket
        mid = np.clip(mid, lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))
        h_mid = gain(mid[None, :])[0] - 1.0
        up = h_mid >= 0.0
        up_a, dn_a = active & up, active & ~up
        hi = np.where(up_a, mid, hi)
        h_hi = np.where(up_a, h_mid, h_hi)
        lo = np.where(dn_a, mid, lo)
        h_lo = np.where(dn_a, h_mid, h_lo)
        # Illinois: halve the retained end's value when the same end moves twice
        h_lo = np.where(up_a & (side == 1), 0.5 * h_lo, h_lo)
        h_hi = np.where(dn_a & (side == -1) & np.isfinite(h_hi), 0.5 * h_hi, h_hi)
        side = np.where(up_a, 1, np.where(dn_a, -1, side))
        active &= (hi - lo > 1e-13 * hi) & (h_hi > 1e-13)
    return hi, anyhit


def _real_plus_complex_delta_batch(M11, M12, M21, M22, alpha, q, blocks):
    """:func:`_real_plus_complex_delta` for a stack: Δ (nf, Σrows, Σcols) with the real
    scalars ``alpha q`` and the rank-one complex block from the SVD of ``F_u``."""
    nf = alpha.shape[0]
    nr = q.shape[0]
    dq = alpha[:, None] * q[None, :]  # (nf, nr)
    eye = np.eye(nr)[None]
    X = np.linalg.solve(eye - M11 * dq[:, None, :], M12)
    F = M22 + (M21 * dq[:, None, :]) @ X
    U, sv, Vh = np.linalg.svd(F)
    Dc = np.conj(Vh[:, 0, :])[:, :, None] * np.conj(U[:, :, 0])[:, None, :] / sv[:, 0][:, None, None]
    nrow = sum(b.rows for b in blocks)
    ncol = sum(b.cols for b in blocks)
    D = np.zeros((nf, nrow, ncol), dtype=complex)
    r = c = k = 0
    for b in blocks:
        if b.kind == "real":
            D[:, r, c] = dq[:, k]
            k += 1
        else:
            D[:, r : r + b.rows, c : c + b.cols] = Dc
        r += b.rows
        c += b.cols
    return D


def _structured_norm_inv_batch(D, blocks) -> np.ndarray:
    """:func:`_structured_norm_inv` for a stack of Δ (nf, Σrows, Σcols)."""
    m = np.zeros(D.shape[0])
    r = c = 0
    for b in blocks:
        blk = D[:, r : r + b.rows, c : c + b.cols]
        if b.rows == 1 or b.cols == 1:
            nb = np.sqrt(np.sum(blk.real**2 + blk.imag**2, axis=(1, 2)))
        else:
            nb = np.linalg.norm(blk, ord=2, axis=(1, 2))
        m = np.maximum(m, nb)
        r += b.rows
        c += b.cols
    return np.where(m > 0, 1.0 / np.where(m > 0, m, 1.0), 0.0)


def _valid_batch(Mf, D, tol) -> np.ndarray:
    """:func:`_valid` for stacks: ``|det(I − M Δ)| ≤ tol (1 + σ̄(M) σ̄(Δ))^n`` per matrix."""
    n = Mf.shape[1]
    det = np.abs(np.linalg.det(np.eye(n)[None] - Mf @ D))
    scale = (1.0 + np.linalg.norm(Mf, ord=2, axis=(1, 2)) * np.linalg.norm(D, ord=2, axis=(1, 2))) ** n
    return det <= tol * scale


def vertex_lower_batch(Mf, blocks, n_scan: int = 40, n_bisect: int = 40, tol: float = 1e-8):
    """Lower bound from the sign vertices of the real parameters, vectorized over frequency.

    For structures of real scalars (at most 4) plus one complex block: for each vertex
    ``q ∈ {±1}^nr`` and each frequency, the smallest α with ``α σ̄(F_u(M, α diag q)) ≥ 1`` (a
    log scan of ``n_scan`` points over ``[1/σ̄(M), 1/σ̄(M22)]``, then at most ``n_bisect``
    Illinois steps inside the scan bracket, to a relative width of 1e-13); the complex block
    comes from the SVD of ``F_u``. Per frequency the vertices are tried from the smallest α up
    until one Δ verifies (``det(I − M Δ) ≈ 0``); frequencies where none verifies get 0.

    Parameters
    ----------
    Mf : (nf, Σcols, Σrows) complex array
        Matrices (e.g. a frequency response).
    blocks : block structure
    n_scan : int
        Points of the log scan for the first crossing.
    n_bisect : int
        Maximum root-finding steps inside the bracket.
    tol : float
        Acceptance tolerance of the determinant check (see :func:`mu_lower`).

    Returns
    -------
    lower : (nf,) array
        ``1/σ̄(Δ)`` (0 where no Δ verified or the structure is not supported).
    Delta : (nf, Σrows, Σcols) complex array
    """
    blocks = parse_blocks(blocks)
    Mf = np.asarray(Mf, dtype=complex)
    nf = Mf.shape[0]
    real_i = [i for i, b in enumerate(blocks) if b.kind == "real"]
    cplx_i = [i for i, b in enumerate(blocks) if b.kind != "real"]
    nrow = sum(b.rows for b in blocks)
    ncol = sum(b.cols for b in blocks)
    best = np.zeros(nf)
    bestD = np.zeros((nf, nrow, ncol), dtype=complex)
    if len(cplx_i) != 1 or not real_i or len(real_i) > 4:
        return best, bestD
    rr, rc, cr, cc = real_complex_indices(blocks, real_i, cplx_i[0])
    M11 = Mf[:, rr][:, :, rc]
    M12 = Mf[:, rr][:, :, cc]
    M21 = Mf[:, cr][:, :, rc]
    M22 = Mf[:, cr][:, :, cc]
    nr = len(real_i)
    a_lo = 1.0 / np.maximum(np.linalg.norm(Mf, ord=2, axis=(1, 2)), 1e-300)
    s22 = np.linalg.norm(M22, ord=2, axis=(1, 2))
    a_hi = np.where(s22 > 0, 1.0 / np.maximum(s22, 1e-300), a_lo * 1e3)
    verts = [np.array([1.0 if (k >> j) & 1 else -1.0 for j in range(nr)]) for k in range(2**nr)]
    alphas = np.full((len(verts), nf), np.inf)
    for iv, q in enumerate(verts):
        gain = _fu_gain_factory(M11, M12, M21, M22, q)
        if gain is None:
            continue
        alpha, hit = _first_crossing(gain, a_lo, a_hi, n_scan, n_bisect)
        ok = hit & np.isfinite(gain(alpha[None, :])[0])
        alphas[iv] = np.where(ok, alpha, np.inf)
    # per frequency, vertices from the smallest α up; the first verified Δ is the bound
    order = np.argsort(alphas, axis=0, kind="stable")
    todo = np.ones(nf, dtype=bool)
    for rank in range(len(verts)):
        iv_f = order[rank]
        a_f = alphas[iv_f, np.arange(nf)]
        sel = np.flatnonzero(todo & np.isfinite(a_f))
        if sel.size == 0:
            break
        for iv in np.unique(iv_f[sel]):
            s = sel[iv_f[sel] == iv]
            try:
                D = _real_plus_complex_delta_batch(M11[s], M12[s], M21[s], M22[s], a_f[s], verts[iv], blocks)
            except np.linalg.LinAlgError:
                continue
            good = _valid_batch(Mf[s], D, tol) & np.all(np.isfinite(D), axis=(1, 2))
            g = s[good]
            best[g] = _structured_norm_inv_batch(D[good], blocks)
            bestD[g] = D[good]
            todo[g] = False
    return best, bestD
