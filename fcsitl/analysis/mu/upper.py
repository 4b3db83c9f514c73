"""µ upper bound: SLICOT ``AB13MD`` (mixed real/complex D-G scaling) through slycot, on one matrix or
a stack, and the bound of a matrix under given D scalings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import slycot

from ...errors import FcsitlError
from .blocks import RP_BLOCKS, block_layout, check_shape, pad_square, parse_blocks


@dataclass(frozen=True)
class MuUpper:
    """Upper bound and its scalings.

    ``d`` holds one positive scaling per block (normalized so the last block has 1); with
    ``Dl = diag(d_i I_{cols_i})`` (on M's rows) and ``Dr = diag(d_i I_{rows_i})`` (on M's
    columns), ``σ̄(Dl M Dr⁻¹) ≤ value`` when every block is complex. ``g`` holds the G scaling
    per real block (zeros elsewhere), as in AB13MD:
    ``Mᴴ D² M + j(G M - Mᴴ G) - value² D² ⪯ 0`` on the padded matrix.
    """

    value: float
    d: np.ndarray
    g: np.ndarray
    dl: np.ndarray
    dr: np.ndarray


def mu_upper(M, blocks=RP_BLOCKS) -> MuUpper:
    """µ upper bound of a constant complex matrix with D (and G) scalings (SLICOT AB13MD).

    Parameters
    ----------
    M : (Σcols, Σrows) array_like, complex
        The matrix (e.g. a closed-loop frequency response at one frequency).
    blocks : sequence of Block or MATLAB-style rows
        The structure of Δ (see module docstring).

    Returns
    -------
    MuUpper

    Notes
    -----
    AB13MD's warm start (its ``x`` argument) is not used: with slycot 0.7.1 a warm-started call
    on our RP matrices did not return (observed, 2026-12-12), so every call starts cold.
    """
    blocks = parse_blocks(blocks)
    M = np.asarray(M, dtype=complex)
    if M.ndim != 2:
        raise FcsitlError("mu_upper takes one matrix; use mu_sweep for a frequency response")
    check_shape(M, blocks)
    if not np.all(np.isfinite(M)):
        return MuUpper(np.inf, np.ones(len(blocks)), np.zeros(len(blocks)), np.ones(M.shape[0]), np.ones(M.shape[1]))
    lay = block_layout(blocks)
    Z = pad_square(M, lay)
    if lay.n == 1 and lay.itype[0] == 1:
        # AB13MD returns 0 for one real scalar; µ is |z| if z is real, else 0
        z = Z[0, 0]
        val = abs(z.real) if abs(z.imag) <= 1e-12 * max(abs(z), 1e-300) else 0.0
        return MuUpper(val, np.ones(1), np.zeros(1), np.ones(1), np.ones(1))
    try:
        mu, d, g, _ = slycot.ab13md(Z, lay.nblock, lay.itype)
    except Exception as e:  # SlycotArithmeticError and friends
        raise FcsitlError(
            f"AB13MD failed on this matrix ({e}); check M for Inf/NaN or a degenerate structure"
        ) from None
    dblk = np.array([d[p] for p in lay.pad_start])
    gblk = np.array([g[p] if blocks[i].kind == "real" else 0.0 for i, p in enumerate(lay.pad_start)])
    dblk = dblk / dblk[-1]
    gblk = gblk / (np.array([d[p] for p in lay.pad_start])[-1] ** 2)
    dl = np.concatenate([np.full(b.cols, dblk[i]) for i, b in enumerate(blocks)])
    dr = np.concatenate([np.full(b.rows, dblk[i]) for i, b in enumerate(blocks)])
    return MuUpper(float(mu), dblk, gblk, dl, dr)


def scaled_upper_bound(Mf, blocks, up: MuUpper) -> np.ndarray:
    """µ upper bounds of a stack of matrices certified by one fixed set of D, G scalings.

    With the padded ``Z`` of each matrix, ``Y = D Z D⁻¹`` and ``G' = G D⁻²`` (the scalings of
    ``up``, e.g. AB13MD's at a neighbouring frequency), ``β² = λ_max(Yᴴ Y + j(G' Y − Yᴴ G'))``
    is the smallest β with ``Zᴴ D² Z + j(G Z − Zᴴ G) − β² D² ⪯ 0``, so ``µ(M) ≤ β`` (Fan, Tits
    & Doyle). At the matrix the scalings were computed for, β equals ``up.value``; elsewhere it
    is an upper bound of µ and (AB13MD being optimal over D, G to its tolerance) of AB13MD's
    value there. One Hermitian eigenvalue problem per matrix, vectorized.

    Parameters
    ----------
    Mf : (nf, Σcols, Σrows) complex array
    blocks : block structure
    up : MuUpper
        The scalings (``d`` per block, ``g`` per real block).

    Returns
    -------
    (nf,) array
    """
    blocks = parse_blocks(blocks)
    Mf = np.asarray(Mf, dtype=complex)
    check_shape(Mf, blocks)
    lay = block_layout(blocks)
    Z = pad_square(Mf, lay)
    dpad = np.concatenate([np.full(s, up.d[i]) for i, s in enumerate(lay.pad_size)])
    gpad = np.concatenate(
        [np.full(s, up.g[i] if blocks[i].kind == "real" else 0.0) for i, s in enumerate(lay.pad_size)]
    )
    Y = dpad[None, :, None] * Z / dpad[None, None, :]
    YH = np.conj(np.swapaxes(Y, 1, 2))
    gp = (gpad / dpad**2)[None, :, None]
    H = YH @ Y + 1j * (gp * Y - YH * np.swapaxes(gp, 1, 2))
    lam = np.linalg.eigvalsh(0.5 * (H + np.conj(np.swapaxes(H, 1, 2))))[:, -1]
    return np.sqrt(np.maximum(lam, 0.0))
