"""Forward-difference Jacobians with scipy's own steps, the perturbed points evaluated in one batch.

The D fits (:mod:`.dscale`) and the polish's stability constraint (:mod:`.polish`) hand these to
scipy instead of letting scipy difference one column at a time: the same numbers (tested against
``scipy.optimize._numdiff.approx_derivative``), one vectorized call.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fd_jacobian", "SLSQP_EPS", "slsqp_jacobian"]


def fd_jacobian(fun_rows, x0, f0, lb, ub, abs_step=None):
    """Forward-difference Jacobian with scipy's ``'2-point'`` steps and bound handling.

    Steps ``h = √ε·sign(x)·max(1, |x|)`` (sign +1 at 0), or the absolute ``abs_step`` where it
    moves ``x`` (as SLSQP asks for its constraints), flipped where ``x + h`` leaves the bounds
    and the reverse step fits, else shortened to the larger distance to a bound (as
    ``scipy.optimize._numdiff.approx_derivative`` does); the perturbed points are evaluated at
    once by ``fun_rows`` (k, npar) → (k, m). With ``f0=None`` the point itself is evaluated in
    the same call (first row). Returns (m, npar).
    """
    sign = (x0 >= 0).astype(float) * 2 - 1
    h = np.finfo(np.float64).eps ** 0.5 * sign * np.maximum(1.0, np.abs(x0))
    if abs_step is not None:
        h = np.where(((x0 + abs_step) - x0) == 0, h, abs_step)
    if not np.all((lb == -np.inf) & (ub == np.inf)):
        lower, upper = x0 - lb, ub - x0
        x = x0 + h
        violated = (x < lb) | (x > ub)
        fitting = np.abs(h) <= np.maximum(lower, upper)
        h = h.copy()
        h[violated & fitting] *= -1
        forward = (upper >= lower) & ~fitting
        h[forward] = upper[forward]
        backward = (upper < lower) & ~fitting
        h[backward] = -lower[backward]
    X = np.repeat(x0[None, :], x0.size, axis=0)
    idx = np.arange(x0.size)
    X[idx, idx] = x0 + h
    dx = (x0 + h) - x0
    if f0 is None:
        F = fun_rows(np.vstack([x0[None, :], X]))
        f0, F = F[0], F[1:]
    else:
        F = fun_rows(X)
    return ((F - f0[None, :]) / dx[:, None]).T


SLSQP_EPS = float(np.sqrt(np.finfo(float).eps))  # scipy's SLSQP default ``eps``


def slsqp_jacobian(fun_rows, x, bounds):
    """The constraint Jacobian SLSQP computes when it is given none, in one batched call.

    SLSQP differences a constraint by ``approx_derivative`` at ``x`` clipped to the bounds
    (``'2-point'``, absolute step √ε, the variables' bounds), calling it n + 1 times; here the
    point and its n perturbations are rows of one call of ``fun_rows`` (k, n) → (k, m): the
    same numbers. Returns (m, n), or (n,) for a single constraint (as ``approx_derivative``).
    """
    lb = np.array([b[0] for b in bounds], float)
    ub = np.array([b[1] for b in bounds], float)
    x = np.clip(np.asarray(x, float), lb, ub)
    J = fd_jacobian(fun_rows, x, None, lb, ub, abs_step=SLSQP_EPS)
    return J.ravel() if J.shape[0] == 1 else J
