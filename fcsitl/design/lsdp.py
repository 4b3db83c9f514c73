"""H∞ loop-shaping design (Glover–McFarlane), like MATLAB's ``ncfsyn``.

Given a plant ``G`` and shaping weights, the shaped plant is ``Gs = W2 G W1`` (for SISO
the order of the factors does not matter). The normalized coprime-factor robust
stabilization problem of ``Gs`` has the optimal value ``γmin = sqrt(1 + ρ(X Z))`` with X and Z
the stabilizing solutions of the control and filter Riccati equations; the stability margin
is ``emax = 1/γ``. A suboptimal controller at ``γ = factor · γmin`` (factor > 1, MATLAB's
default 1.1) has the standard closed form (McFarlane & Glover 1990; Skogestad &
Postlethwaite eq. 9.82).

Sign convention, stated once: ``K∞`` (``LsdpResult.K_inf``) is a **positive**-feedback
controller for ``Gs`` (``u = K∞ y``), as ncfsyn returns it; the final controller
``LsdpResult.K = −W1 K∞ W2`` acts on the tracking error ``e = r − y`` (negative feedback),
which is the convention of every controller in a coefficient file.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as la

from ..errors import DesignError


@dataclass
class LsdpResult:
    K: ct.StateSpace  #: final error-feedback controller −W1 K∞ W2
    K_inf: ct.StateSpace  #: positive-feedback controller of the shaped plant
    Gs: ct.StateSpace  #: shaped plant W2 G W1
    gamma_min: float
    gamma: float
    emax: float  #: 1/γmin: the optimal normalized-coprime-factor stability margin
    margin: float  #: 1/γ of the synthesized (suboptimal) controller
    factor: float


def ncf_riccati(Gs: ct.StateSpace):
    """X (control) and Z (filter) Riccati solutions of the normalized coprime factorization."""
    A, B, C, D = (np.asarray(M, float) for M in (Gs.A, Gs.B, Gs.C, Gs.D))
    S = np.eye(B.shape[1]) + D.T @ D
    R = np.eye(C.shape[0]) + D @ D.T
    Si, Ri = la.inv(S), la.inv(R)
    Ar = A - B @ Si @ D.T @ C
    try:
        Z = la.solve_continuous_are(Ar.T, C.T, B @ Si @ B.T, R)
        X = la.solve_continuous_are(Ar, B, C.T @ Ri @ C, S)
    except (la.LinAlgError, ValueError) as e:
        raise DesignError(
            f"shaped plant has no normalized coprime factorization ({e}); check that W1 and W2 "
            "leave no unstable hidden modes and no imaginary-axis poles"
        ) from None
    return X, Z


def ncfsyn(G: ct.StateSpace, W1=None, W2=None, factor: float = 1.1) -> LsdpResult:
    """Glover–McFarlane loop-shaping synthesis.

    Parameters
    ----------
    G : LTI
        Plant, SISO.
    W1, W2 : LTI, optional
        Pre- and post-compensator (default 1).
    factor : float
        γ = factor · γmin; must be > 1 (the optimal controller, factor = 1, has a singular
        descriptor form and is not returned).

    Returns
    -------
    LsdpResult
    """
    if not factor > 1.0:
        raise DesignError(f"factor must be > 1 (suboptimal synthesis), got {factor}; MATLAB's default is 1.1")
    W1 = ct.ss([], [], [], [[1.0]]) if W1 is None else ct.ss(W1)
    W2 = ct.ss([], [], [], [[1.0]]) if W2 is None else ct.ss(W2)
    Gs = ct.minreal(ct.ss(W2 * ct.ss(G) * W1), verbose=False)
    A, B, C, D = (np.asarray(M, float) for M in (Gs.A, Gs.B, Gs.C, Gs.D))
    n = A.shape[0]
    X, Z = ncf_riccati(Gs)
    gmin = float(np.sqrt(1.0 + np.max(np.abs(np.linalg.eigvals(X @ Z)))))
    g = factor * gmin
    S = np.eye(B.shape[1]) + D.T @ D
    F = -la.solve(S, D.T @ C + B.T @ X)
    Lm = (1 - g**2) * np.eye(n) + X @ Z
    LTi = la.inv(Lm.T)
    Ak = A + B @ F + g**2 * LTi @ Z @ C.T @ (C + D @ F)
    Bk = g**2 * LTi @ Z @ C.T
    Ck = B.T @ X
    Dk = -D.T
    K_inf = ct.ss(Ak, Bk, Ck, Dk)
    cl = ct.feedback(Gs, K_inf, sign=+1)
    if np.max(cl.poles().real) >= 0:
        raise DesignError("loop-shaping controller does not stabilize the shaped plant (numerical trouble)")
    K = ct.minreal(ct.ss(-1 * (W1 * K_inf * W2)), verbose=False)
    return LsdpResult(K=K, K_inf=K_inf, Gs=Gs, gamma_min=gmin, gamma=g, emax=1 / gmin, margin=1 / g, factor=factor)
