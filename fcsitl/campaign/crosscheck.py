"""Cross-check of the campaign with µ: the first unstable flight along the robstab direction.

``fcsitl analyze`` (:func:`fcsitl.analysis.robstab.robstab`) gives a controller's robust-stability
margin ``k`` (the smallest scaling of the (δm, δc, δk) box that destabilizes the continuous loop)
and the destabilizing perturbation ``δ*`` on that box's surface. The campaign flies the design
model (ideal servo, no delay, no noise; a small doublet, 20 s) at ``s δ* / k`` for scales ``s``
and brackets the first scale whose flight is unstable (its error grows:
``growth_rate_1_s > 0``, or it diverges) by :func:`.search.stability_boundary`. The two must
agree: the flown loop is the sampled one (zero-order hold at the loop rate, the discrete
controller), which at 400 Hz moves the boundary by well under 1 %.
"""

from __future__ import annotations

import numpy as np

from firmware_model.axes import ARRAY_ORDER

from ..requirements import MetricAccumulator, scenario_windows  # noqa: F401 - the metric flown
from ..scenario import parse_scenario
from .flights import FlightBuilder
from .params import Param, Target

DURATION_S = 20.0
DOUBLET_RAD_S = 0.02


def bisection_scenario(axis: str, servo: str = "ideal", substeps: int = 8):
    """Rate mode, a small doublet on ``axis`` at 0.5 s, 20 s long, no noise, no delay."""
    return parse_scenario(
        {
            "scenario": {
                "name": f"mu-crosscheck-{axis}",
                "description": "small doublet, long tail: the growth of the error tells stability",
                "duration_s": DURATION_S,
                "mode": "rate",
            },
            "plant": {"servo": servo, "delay_s": 0.0, "substeps": substeps},
            "events": [{"time_s": 0.5, "axis": axis, "kind": "doublet", "amplitude": DOUBLET_RAD_S, "width_s": 0.25}],
        },
        f"mu-crosscheck:{axis}",
    )


def robstab_margin(coeffs, af) -> dict:
    """robstab of the coefficient file's continuous controller (DI: the attitude + rate loop)."""
    from ..analysis.robstab import robstab, robstab_di
    from ..design.coefffile import continuous_controller

    K = continuous_controller(coeffs)
    axis = af.axis(coeffs.axis)
    if K.ninputs != 3:
        return robstab(axis, K)
    import warnings

    with warnings.catch_warnings():
        # python-control notes the DI interconnection's unused zero input on stderr, once per
        # axis, in the middle of the campaign's status lines; it is by construction
        warnings.filterwarnings("ignore", message="Unused input", category=UserWarning)
        return robstab_di(axis, K)


def mu_crosscheck(coeffs, af, *, rate_hz: float | None = None, rounds: int = 4, per_round: int = 16) -> dict:
    """robstab margin vs the campaign's first unstable flight along its direction.

    Returns
    -------
    dict
        ``axis``, ``robstab_margin``, ``direction`` (δ* / margin), ``campaign_boundary`` (the scale
        of the first unstable flight, bracket midpoint), ``bracket``, ``ratio`` (boundary / margin),
        ``linear_boundary``, ``linear_bracket``, ``linear_ratio`` (the same for the spectral radius of
        the exactly discretized loop, :mod:`fcsitl.stability`: the method exact for the sampled
        loop), ``flights``.
    """
    from .sim import fly

    rate = float(rate_hz or af.loop_rate_hz)
    axis = coeffs.axis
    rs = robstab_margin(coeffs, af)
    m = float(rs["margin"])
    d = np.asarray(rs["worst_delta"], float) / m
    scn = bisection_scenario(axis)
    ax = af.axis(axis)
    # the largest scale whose perturbed m, c, k stay positive
    p = np.array([ax.pm, ax.pc, ax.pk])
    with np.errstate(divide="ignore"):
        cap = np.min(np.where(p * d < 0, -1.0 / (p * d), np.inf))
    hi = min(1.5 * m, 0.999 * cap)
    params = [
        Param(f"delta.{axis}.{c}", -10.0, 10.0, (Target("delta", (axis, i)),), "-")
        for i, c in enumerate(("dm", "dc", "dk"))
    ]
    fb = FlightBuilder(af, scn, params, rate)
    ctrl = {axis: coeffs}
    windows = scenario_windows(scn)
    assert windows[axis].step is not None

    def unstable(S: np.ndarray) -> np.ndarray:
        V = S[:, None] * d[None, :]
        res = fly(ctrl, fb.batch(V, np.zeros(S.size, np.int64)), rate)
        mt = res.metrics[axis]
        g = mt["growth_rate_1_s"]
        return ~(g < 0.0) | ~np.isfinite(mt["peak_rate_rad_s"])

    from .search import stability_boundary

    b = stability_boundary(unstable, 0.5 * m, hi, per_round=per_round, rounds=rounds)
    s = b["scale"]
    from ..stability import LoopSpec, axis_radii

    row = ARRAY_ORDER.index(axis)

    def linear_unstable(S: np.ndarray) -> np.ndarray:  # the exact sampled loop: spectral radius >= 1
        inp = fb.batch(S[:, None] * d[None, :], np.zeros(S.size, np.int64))
        return axis_radii(inp.plant, LoopSpec(ctrl), 1.0 / rate)[row] >= 1.0

    lb = stability_boundary(linear_unstable, 0.5 * m, hi, per_round=per_round, rounds=rounds + 1)
    return {
        "axis": axis,
        "robstab_margin": m,
        "robstab_peak_frequency_rad_s": float(rs["peak_frequency_rad_s"]),
        "worst_delta": [float(x) for x in rs["worst_delta"]],
        "direction": d.tolist(),
        "campaign_boundary": s,
        "bracket": b["bracket"],
        "ratio": (s / m) if s is not None else None,
        "linear_boundary": lb["scale"],
        "linear_bracket": lb["bracket"],
        "linear_ratio": (lb["scale"] / m) if lb["scale"] is not None else None,
        "flights": b["flights"],
        "scenario": "rate doublet 0.02 rad/s, 20 s, ideal servo, no delay, no noise (the design model, sampled)",
        "note": b.get("note"),
    }


__all__ = ["bisection_scenario", "mu_crosscheck", "robstab_margin"]
