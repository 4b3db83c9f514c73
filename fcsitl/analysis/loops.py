"""Closed loops of a rate controller around a plant (pure LTI algebra).

Convention of every controller in fcsitl: ``u = K e`` with ``e = r − y`` (negative feedback);
``y = G u + d`` (output disturbance d, as in the generalized plant where e_p = Wp (x + d)).
"""

from __future__ import annotations

import control as ct
import numpy as np


def rate_loop_abcd(G, K) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Matrices of :func:`rate_loop` (states: G's, then K's), without python-control objects.

    With ``u = Ck xk + Dk e``, ``e = r − y``, ``y = C x + D u + d``:
    ``u = E (Ck xk + Dk (r − C x − d))`` with ``E = (I + Dk D)⁻¹``.
    """
    A, B, C, D = (np.atleast_2d(np.asarray(X, float)) for X in (G.A, G.B, G.C, G.D))
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(X, float)) for X in (K.A, K.B, K.C, K.D))
    n, nk = A.shape[0] if A.size else 0, Ak.shape[0] if Ak.size else 0
    A, B, C = A.reshape(n, n), B.reshape(n, D.shape[1]), C.reshape(D.shape[0], n)
    Ak, Bk, Ck = Ak.reshape(nk, nk), Bk.reshape(nk, Dk.shape[1]), Ck.reshape(Dk.shape[0], nk)
    E = np.linalg.inv(np.eye(Dk.shape[0]) + Dk @ D)
    # u = Ux x + Uk xk + Ur r + Ud d
    Ux, Uk, Ur = -E @ Dk @ C, E @ Ck, E @ Dk
    Ud = -Ur
    # y = C x + D u + d ; e = r − y
    Yx, Yk, Yr, Yd = C + D @ Ux, D @ Uk, D @ Ur, D @ Ud + 1.0
    Acl = np.block([[A + B @ Ux, B @ Uk], [-Bk @ Yx, Ak - Bk @ Yk]])
    Bcl = np.block([[B @ Ur, B @ Ud], [Bk @ (1.0 - Yr), -Bk @ Yd]])
    Ccl = np.block([[Yx, Yk], [Ux, Uk]])
    Dcl = np.block([[Yr, Yd], [Ur, Ud]])
    return Acl, Bcl, Ccl, Dcl


def two_dof_loop_abcd(G, K) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`rate_loop_abcd` for a two-input controller ``u = K [r; y]`` (inputs ``[rate_cmd, rate]``).

    With ``u = Ck xk + Dr r + Dy y`` and ``y = C x + D u + d``:
    ``u = E (Ck xk + Dr r + Dy C x + Dy d)`` with ``E = (I − Dy D)⁻¹``. Inputs ``[r, d]``,
    outputs ``[y, u]``; states: G's, then K's. ``K = [K1, −K1]`` gives the loop of the one-input
    ``K1`` (to rounding).
    """
    A, B, C, D = (np.atleast_2d(np.asarray(X, float)) for X in (G.A, G.B, G.C, G.D))
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(X, float)) for X in (K.A, K.B, K.C, K.D))
    n, nk = A.shape[0] if A.size else 0, Ak.shape[0] if Ak.size else 0
    A, B, C = A.reshape(n, n), B.reshape(n, 1), C.reshape(1, n)
    Ak, Bk, Ck, Dk = Ak.reshape(nk, nk), Bk.reshape(nk, 2), Ck.reshape(1, nk), Dk.reshape(1, 2)
    Dr, Dy = Dk[:, :1], Dk[:, 1:]
    Br, By = Bk[:, :1], Bk[:, 1:]
    E = np.linalg.inv(np.eye(1) - Dy @ D)
    # u = Ux x + Uk xk + Ur r + Ud d ; y = Yx x + Yk xk + Yr r + Yd d
    Ux, Uk, Ur, Ud = E @ Dy @ C, E @ Ck, E @ Dr, E @ Dy
    Yx, Yk, Yr, Yd = C + D @ Ux, D @ Uk, D @ Ur, D @ Ud + 1.0
    Acl = np.block([[A + B @ Ux, B @ Uk], [By @ Yx, Ak + By @ Yk]])
    Bcl = np.block([[B @ Ur, B @ Ud], [Br + By @ Yr, By @ Yd]])
    Ccl = np.block([[Yx, Yk], [Ux, Uk]])
    Dcl = np.block([[Yr, Yd], [Ur, Ud]])
    return Acl, Bcl, Ccl, Dcl


def feedback_part(K) -> ct.StateSpace:
    """The error-feedback law ``K_fb`` (``u = K_fb (r − y)`` at ``r = 0``) of a rate controller.

    ``K`` itself for a one-input controller (``[rate_error]``); ``−K_y`` (the measurement
    column, negated) for a two-input one (``[rate_cmd, rate]``, :data:`firmware_model.coeffs.FORMS`
    ``two_dof``). Stability, sensitivity, the disturbance channel and the µ analysis (whose
    generalized plant has no reference input) depend only on this part; the reference path
    ``K_r`` shapes the response to commands.
    """
    K = ct.ss(K)
    if K.ninputs == 1:
        return K
    if K.ninputs != 2 or K.noutputs != 1:
        raise ValueError(f"a rate controller has 1 input [rate_error] or 2 [rate_cmd, rate]; got {K.ninputs}")
    Bk = np.asarray(K.B, float).reshape(K.nstates, 2)
    Dk = np.asarray(K.D, float).reshape(1, 2)
    return ct.ss(K.A, -Bk[:, 1:], K.C, -Dk[:, 1:], K.dt)


def rate_loop(G, K) -> ct.StateSpace:
    """Closed loop with inputs ``[r, d]`` and outputs ``[y, u]``: y = T r + S d, u = KS (r − d).

    SISO ``G`` (control → rate) and ``K`` (rate error → control), or a two-input ``K``
    (``[rate_cmd, rate]`` → control, :func:`two_dof_loop_abcd`); states: G's, then K's.
    """
    G, K = ct.ss(G), ct.ss(K)
    if G.ninputs != 1 or G.noutputs != 1 or K.ninputs not in (1, 2) or K.noutputs != 1:
        raise ValueError("rate_loop: G must be SISO and K have one output and 1 or 2 inputs")
    if K.ninputs == 2:
        return ct.ss(*two_dof_loop_abcd(G, K))
    return ct.ss(*rate_loop_abcd(G, K))


def is_stable(sys) -> bool:
    sys = ct.ss(sys)
    return sys.nstates == 0 or bool(np.max(np.linalg.eigvals(sys.A).real) < 0)


def sensitivity(G, K) -> ct.StateSpace:
    """S = 1/(1 + G K)."""
    return ct.ss(rate_loop(G, K)[0, 1])
