"""Realizations of LTI systems: balanced realization with a deterministic sign convention."""

from __future__ import annotations

import control as ct
import numpy as np
import scipy.linalg as la


def balanced_realization(sys: ct.StateSpace) -> tuple[ct.StateSpace, np.ndarray]:
    """Balanced realization of a stable, minimal continuous system (MATLAB ``balreal``).

    The sign of each balanced state is fixed so that the first nonzero entry of each column
    of ``C`` is negative, as MATLAB's ``sysbal`` printed the thesis's weights (3.7.1). Returns the system
    and its Hankel singular values.
    """
    sys = ct.ss(sys)
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if n == 0:
        return sys, np.zeros(0)
    if np.any(np.linalg.eigvals(A).real >= 0):
        raise ValueError("balanced_realization needs a stable system")
    Wc = la.solve_continuous_lyapunov(A, -B @ B.T)
    Wo = la.solve_continuous_lyapunov(A.T, -C.T @ C)
    R = la.cholesky((Wc + Wc.T) / 2, lower=True)
    U, s2, _ = la.svd(R.T @ Wo @ R)
    T = R @ U @ np.diag(s2**-0.25)
    Ti = la.solve(T, np.eye(n))
    Ab, Bb, Cb = Ti @ A @ T, Ti @ B, C @ T
    for i in range(n):
        nz = np.flatnonzero(np.abs(Cb[:, i]) > 1e-14)
        if nz.size and Cb[nz[0], i] > 0:
            Ab[i, :] *= -1
            Ab[:, i] *= -1
            Bb[i, :] *= -1
            Cb[:, i] *= -1
    return ct.ss(Ab, Bb, Cb, D), np.sqrt(s2)
