"""Nominal performance and transient analysis of one axis's controller (pure functions).

* ``np_peak``: ‖[Wp S; Wu K S]‖∞ from the generalized plant (thesis 3.10.1), with its frequency.
* step responses for the nominal plant and the thesis's perturbed family (wn ±30 %, ζ ±25 %),
* rejection of a 0.1 output-disturbance step,
* the sensitivity against 1/Wp over frequency (data for the figures).

DI controllers (inputs attitude_cmd, attitude, rate) are analyzed on their attitude loop:
the thesis's 0.2 s settling / 5 % overshoot, and the degradation with wn +10 %, ζ +5 %.
"""

from __future__ import annotations

import itertools

import control as ct
import numpy as np

from ..airframe import Axis
from ..models.di import di_closed_loop, with_desired_rate
from ..models.generalized import IN_D, OUT_EP, OUT_EU, close_loop, generalized_plant
from ..models.uncertain import nominal_plant, plant_from_percent
from .loops import feedback_part, is_stable, rate_loop
from .metrics import disturbance_metrics, iae, step_metrics
from .mu import FrequencyResponder
from .timeresp import step_responses

#: the thesis's transient checks (3.10.3): percentage changes of wn and zeta
FAMILY_WN_PCT = (-30.0, 0.0, 30.0)
FAMILY_ZETA_PCT = (-25.0, 0.0, 25.0)
DI_PERTURBATION = (10.0, 5.0)  # thesis figures 8/9: +10 % on wn, +5 % on zeta
DISTURBANCE = 0.1  # thesis: disturbance step of 0.1


def np_peak(axis: Axis, K: ct.StateSpace) -> dict:
    """Nominal performance ‖[Wp S; Wu K S]‖∞ and where it peaks."""
    M = close_loop(generalized_plant(axis), feedback_part(K))
    Np = M[[OUT_EP, OUT_EU], [IN_D]]
    if not is_stable(M):
        return {"peak": float("inf"), "peak_frequency_rad_s": None, "stable": False}
    peak, w = ct.linfnorm(Np)
    return {"peak": float(peak), "peak_frequency_rad_s": float(w), "stable": True}


def _time(duration: float, n: int = 4001):
    return np.linspace(0.0, duration, n)


def rate_step_family(axis: Axis, K, duration: float = 5.0) -> list[dict]:
    """Rate step responses for every (wn %, zeta %) of the thesis's perturbed family."""
    t = _time(duration)
    cases = list(itertools.product(FAMILY_WN_PCT, FAMILY_ZETA_PCT))
    loops = [rate_loop(plant_from_percent(axis, wn_pct, z_pct), K) for wn_pct, z_pct in cases]
    out = []
    for (wn_pct, z_pct), cl, r in zip(cases, loops, step_responses(loops, t, 1.0, 0), strict=True):
        stable = is_stable(cl)
        y, u = r[:, 0], r[:, 1]
        m = step_metrics(t, y) if stable else {}
        out.append({"wn_pct": wn_pct, "zeta_pct": z_pct, "stable": stable, "t": t, "y": y, "u": u, **m})
    return out


def analyze_rate_controller(axis: Axis, K, duration: float = 5.0) -> dict:
    """Everything issue-level users ask of a rate controller, as one dict (arrays included)."""
    K = ct.ss(K)
    G = nominal_plant(axis)
    cl = rate_loop(G, K)
    t = _time(duration)
    step = step_responses([cl], t, 1.0, 0)[0].T  # rows [y, u]
    dist = step_responses([cl], t, DISTURBANCE, 1)[0].T
    fam = rate_step_family(axis, K, duration)
    w = np.logspace(-3, 4, 600)
    S_mag = np.abs(FrequencyResponder(cl)(w)[:, 0, 1])
    inv_wp = 1.0 / np.abs(axis.wp.tf()(1j * w)).ravel()
    stable_family = [f for f in fam if f["stable"]]
    worst_os = max((f["overshoot_pct"] for f in stable_family), default=float("nan"))
    worst_ts = max((f["settling_time_s"] for f in stable_family), default=float("nan"))
    return {
        "kind": "rate",
        "stable": is_stable(cl),
        "np_peak": np_peak(axis, K),
        "step": step_metrics(t, step[0]),
        "step_iae": iae(t, 1.0 - step[0]),
        "step_peak_actuator": float(np.max(np.abs(step[1]))),
        "disturbance": {"size": DISTURBANCE, **disturbance_metrics(t, dist[0], DISTURBANCE)},
        "family": {
            "wn_pct": list(FAMILY_WN_PCT),
            "zeta_pct": list(FAMILY_ZETA_PCT),
            "all_stable": all(f["stable"] for f in fam),
            "worst_overshoot_pct": worst_os,
            "worst_settling_time_s": worst_ts,
        },
        "curves": {
            "t": t,
            "step_y": step[0],
            "step_u": step[1],
            "dist_y": dist[0],
            "family": fam,
            "w": w,
            "S": S_mag,
            "inv_wp": inv_wp,
        },
    }


def analyze_di(axis: Axis, K, duration: float = 1.0) -> dict:
    """Attitude-step analysis of the DI controller ``K``, nominal and perturbed (thesis figs 4–9).

    Parameters
    ----------
    axis : the airframe axis (its nominal and perturbed plants).
    K : the DI controller analyzed, inputs ``[attitude_cmd, attitude, rate]`` (for example
        :func:`fcsitl.design.di.di_controller`, or the controller of a coefficient file).
    duration : length of the attitude step response [s].
    """
    t = _time(duration)
    runs: dict[str, dict] = {}
    for label, (wn_pct, z_pct) in {"nominal": (0.0, 0.0), "perturbed": DI_PERTURBATION}.items():
        G = plant_from_percent(axis, wn_pct, z_pct)
        cl = di_closed_loop(K, G)
        r = ct.forced_response(with_desired_rate(axis, cl)[:, 0], t, np.ones_like(t))
        att, rate, rate_des, u = r.outputs
        runs[label] = {
            "wn_pct": wn_pct,
            "zeta_pct": z_pct,
            "attitude": step_metrics(t, att),
            "rate_tracking_error_max": float(np.max(np.abs(rate - rate_des))),
            "peak_actuator": float(np.max(np.abs(u))),
            "max_pole_real": float(np.max(cl.poles().real)),
            "curves": {"t": t, "attitude": att, "rate": rate, "rate_des": rate_des, "u": u},
        }
    # a constant 0.1 rad/s disturbance on the measured rate: the inversion integrates it (the
    # loop's pole at s = 0), so the attitude drifts instead of recovering
    td = np.linspace(0.0, 20.0, 4001)
    cl = di_closed_loop(K, nominal_plant(axis))
    rd = ct.forced_response(cl[:, 1], td, DISTURBANCE * np.ones_like(td))
    att_d = rd.outputs[0]
    drift = float((att_d[-1] - att_d[-401]) / (td[-1] - td[-401]))
    return {
        "kind": "di",
        "disturbance_drift": {
            "size": DISTURBANCE,
            "attitude_drift_rad_s": drift,
            "attitude_after_20_s": float(att_d[-1]),
        },
        "step": {k: runs["nominal"]["attitude"][k] for k in ("overshoot_pct", "settling_time_s", "rise_time_s")},
        "nominal": runs["nominal"],
        "perturbed": runs["perturbed"],
        "np_peak": None,
    }


def strip_curves(result: dict) -> dict:
    """A copy without the array-valued ``curves`` entries (for JSON output)."""
    if isinstance(result, dict):
        return {k: strip_curves(v) for k, v in result.items() if k != "curves"}
    if isinstance(result, list):
        return [strip_curves(v) for v in result]
    return result
