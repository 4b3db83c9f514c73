"""Realization and interconnection on matrices: the lower LFT, the L∞ norm, a SISO controller's
transfer-function coefficients and their canonical realization (no python-control objects in the
loops that call them thousands of times)."""

from __future__ import annotations

import control as ct
import numpy as np
import slycot

__all__ = ["linfnorm_abcd", "tf_coeffs", "canonical_realization", "lft_abcd"]


def linfnorm_abcd(A, B, C, D, tol: float = 1e-10) -> float:
    """L∞ norm of a continuous system on matrices (SLICOT AB13DD, called as
    :func:`control.linfnorm` calls it)."""
    if A.shape[0] == 0:
        return float(np.linalg.svd(D, compute_uv=False)[0])
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    jobd = "Z" if not np.any(D) else "D"
    return float(slycot.ab13dd("C", "I", "S", jobd, n, m, p, A, np.eye(n), B, C, D, tol)[0])


def tf_coeffs(K: ct.StateSpace):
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
