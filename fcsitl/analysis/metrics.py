"""Time-domain metrics of step responses (pure functions on arrays).

Overshoot and settling are measured against the commanded step size, not the response's own
final value, so a loop with a steady-state error is not flattered.
"""

from __future__ import annotations

import numpy as np


def step_metrics(t, y, target: float = 1.0, threshold: float = 0.02, t0: float = 0.0) -> dict:
    """Overshoot, 2 % settling time and 10–90 % rise time of a step response.

    Parameters
    ----------
    t, y : array_like
        Time [s] and response (same unit as ``target``).
    target : float
        Commanded step size (nonzero); the response is normalized by it.
    threshold : float
        Settling band, fraction of ``target`` (0.02: the 2 % band).
    t0 : float
        Time of the step [s]; times are reported relative to it.

    Returns
    -------
    dict
        ``overshoot_pct`` (≥ 0), ``settling_time_s`` (``inf`` if it never settles within
        the record), ``rise_time_s`` (``nan`` if it never reaches 90 %), ``final_value``
        (last sample), ``peak``, ``steady_state_error`` (target minus last sample).
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if target == 0:
        raise ValueError("target (step size) must be nonzero")
    sel = t >= t0
    t, y = t[sel] - t0, y[sel]
    yn = y / target
    overshoot = max(0.0, float(np.max(yn)) - 1.0) * 100.0
    outside = np.flatnonzero(np.abs(yn - 1.0) > threshold)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == yn.size - 1:
        settling = float("inf")
    else:
        settling = float(t[outside[-1] + 1])
    i10 = np.flatnonzero(yn >= 0.1)
    i90 = np.flatnonzero(yn >= 0.9)
    rise = float(t[i90[0]] - t[i10[0]]) if i90.size and i10.size else float("nan")
    return {
        "overshoot_pct": overshoot,
        "settling_time_s": settling,
        "rise_time_s": rise,
        "final_value": float(y[-1]),
        "peak": float(np.max(y) if target > 0 else np.min(y)),
        "steady_state_error": float(target - y[-1]),
    }


def disturbance_metrics(t, y, size: float, threshold: float = 0.02, t0: float = 0.0) -> dict:
    """Rejection of an output-disturbance step of ``size`` applied at ``t0``.

    Returns the peak deviation, the recovery time (back within ``threshold`` · size of zero
    and staying there; ``inf`` if never) and the residual at the end of the record.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    sel = t >= t0
    t, y = t[sel] - t0, y[sel]
    dev = np.abs(y) / abs(size)
    outside = np.flatnonzero(dev > threshold)
    if outside.size == 0:
        rec = 0.0
    elif outside[-1] == y.size - 1:
        rec = float("inf")
    else:
        rec = float(t[outside[-1] + 1])
    return {"peak": float(y[np.argmax(np.abs(y))]), "recovery_time_s": rec, "residual": float(y[-1])}


def iae(t, e) -> float:
    """Integral of the absolute error ∫|e| dt (trapezoidal) [unit·s]."""
    return float(np.trapezoid(np.abs(np.asarray(e, float)), np.asarray(t, float)))
