"""Flight figures from a recorded time series (pure; the definitions live in :mod:`fcsitl.requirements`).

Per axis: step overshoot and settling time, IAE, peak actuator use and time at the actuator
limit, disturbance recovery. Definitions (also in docs/sitl.md):

* The step is the axis's first setpoint event (step or doublet) of amplitude ``A`` at ``t0``;
  its window runs to the axis's next event (or the end of the flight).
* ``overshoot_pct``: ``100 * max(0, max_w(sign(A) (y - r0)) / |A| - 1)``, ``r0`` the setpoint before.
* ``settling_time_s``: time from ``t0`` after which ``|y - r| <= 2 % |A|`` for the rest of the
  window (None if it never settles inside the window).
* ``iae``: ``sum |r - y| dt`` over the whole flight [rad or rad s^-1 times s].
* ``peak_actuator``: ``max |u|`` [normalized]; ``saturation_s``: time with ``u`` at a deflection
  limit (within 1e-6) [s]; beside it ``slew_limited_s``: time the servo moved at its slew limit
  (loop periods in which the deflection changed by at least ``SLEW_FRACTION`` of the limit times
  the period; a period limited for only part of it is not counted) [s], None for an ideal servo.
* ``disturbance``: for the axis's first ``disturbance_step`` of size ``D`` at ``td``: the peak
  deviation ``max |y - r|`` after it and ``recovery_s``, the time after which
  ``|y - r| <= 10 % |D|`` for the rest of its window.

``y`` is the true body rate (``x + d``, what the output disturbance acts on) in rate mode and
the attitude angle in attitude mode.
"""

from __future__ import annotations

import math

from ..requirements import LIMIT_TOL, RECOVERY_BAND, SETTLE_BAND, MetricAccumulator, scenario_windows
from ..scenario import AXES, Scenario

SLEW_FRACTION = 0.999  #: a loop period counts as slew-limited when |Δ deflection| >= this x limit x period

__all__ = [
    "LIMIT_TOL",
    "SLEW_FRACTION",
    "slew_limited_s",
    "RECOVERY_BAND",
    "SETTLE_BAND",
    "axis_figures",
    "axis_metrics",
    "clean",
    "flight_figures",
]


def _col(cols, data, name):
    return data[:, cols.index(name)]


def _none_if_inf(x: float) -> float | None:
    return None if math.isinf(x) else x


def axis_metrics(
    cols, data, scn: Scenario, axis: str, u_min: float, u_max: float, dt: float, slew_per_s: float | None = None
) -> MetricAccumulator:
    """The :class:`~fcsitl.requirements.MetricAccumulator` of one axis fed with the whole flight
    (its ``result()`` has every metric as an array of one flight). ``slew_per_s``: the servo's
    slew limit, to count the tail's slew-limited periods from the recorded deflections."""
    t = _col(cols, data, "t_s")
    t = t - t[0] if len(t) else t
    sp = _col(cols, data, f"sp_{axis}")
    y = _col(cols, data, f"rate_{axis}" if scn.mode == "rate" else axis)
    u = _col(cols, data, f"u_{axis}")
    acc = MetricAccumulator(scenario_windows(scn)[axis], scn.duration_s, dt, u_min, u_max, 1, slew_per_s)
    defl = _col(cols, data, f"defl_{axis}") if f"defl_{axis}" in cols and slew_per_s is not None else None
    acc.update(t, sp, y, u, _col(cols, data, f"rate_{axis}"), _col(cols, data, axis), defl)
    return acc


def slew_limited_s(deflection, dt: float, slew_per_s: float | None) -> float | None:
    """Time the servo moved at its slew limit [s] (see the module docstring); None for no limit."""
    import numpy as np

    if slew_per_s is None or not math.isfinite(slew_per_s) or len(deflection) < 2:
        return None
    moved = np.abs(np.diff(np.asarray(deflection, float)))
    return float(np.count_nonzero(moved >= SLEW_FRACTION * slew_per_s * dt)) * dt


def axis_figures(
    cols, data, scn: Scenario, axis: str, u_min: float, u_max: float, dt: float, slew_per_s: float | None = None
) -> dict:
    """Figures of one axis (see the module docstring), computed by :mod:`fcsitl.requirements`;
    ``slew_per_s`` the servo's slew limit [normalized/s] (None: an ideal servo, not reported)."""
    acc = axis_metrics(cols, data, scn, axis, u_min, u_max, dt)
    win = acc.w
    u = _col(cols, data, f"u_{axis}")
    m = {k: float(v[0]) for k, v in acc.result().items()}
    fig: dict = {
        "iae": m["iae"],
        "peak_actuator": m["peak_actuator"] if len(u) else 0.0,
        "saturation_s": m["saturation_s"],
        "slew_limited_s": slew_limited_s(_col(cols, data, f"defl_{axis}"), dt, slew_per_s),
        "step": None,
        "disturbance": None,
    }
    if win.step is not None and acc.step_seen:
        kind, t0, A, t1 = win.step
        fig["step"] = {
            "kind": kind,
            "time_s": t0,
            "amplitude": A,
            "window_s": [t0, t1],
            "overshoot_pct": m["overshoot_pct"] if kind == "step" else None,
            "settling_time_s": _none_if_inf(m["settling_time_s"]) if kind == "step" else None,
            "settling_band": SETTLE_BAND,
            "final_error": m["final_error"],
        }
    if win.dist is not None and acc.dist_seen:
        t0, D, _ = win.dist
        fig["disturbance"] = {
            "time_s": t0,
            "amplitude": D,
            "peak_deviation": m["peak_deviation"],
            "recovery_s": _none_if_inf(m["recovery_s"]),
            "recovery_band": RECOVERY_BAND,
        }
    return fig


def flight_figures(cols, data, scn: Scenario, limits: dict, rate_hz: float, slew: dict | None = None) -> dict:
    """Per-axis figures for both axes. ``limits``: axis -> (u_min, u_max); ``slew``: axis -> the
    servo's slew limit [normalized/s] (None or absent: an ideal servo)."""
    dt = 1.0 / rate_hz
    slew = slew or {}
    return {ax: axis_figures(cols, data, scn, ax, limits[ax][0], limits[ax][1], dt, slew.get(ax)) for ax in AXES}


def clean(obj):
    """Replace non-finite floats by None so the result is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    return obj
