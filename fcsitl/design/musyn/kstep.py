"""The K step of D-K iteration: H∞ synthesis on the D-scaled plant (dkpy's ``controller_synthesis``).

:func:`hinf_kstep` bisects γ on SLICOT SB10FD with the achieved norm checked; :func:`scaled_plant`
builds ``diag(D_L(s), I) P diag(D_R(s)⁻¹, I)``; :func:`k_step` is the step D-K calls.
"""

from __future__ import annotations

from collections.abc import Sequence

import control as ct
import numpy as np
import slycot

from ...analysis.mu import parse_blocks
from ...errors import DesignError
from .lft import lft_abcd, linfnorm_abcd

__all__ = ["hinf_kstep", "scaled_plant", "k_step"]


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
    nrm = linfnorm_abcd(Acl, Bcl, Ccl, Dcl)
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
