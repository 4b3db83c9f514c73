""" "As flown": a controller's step and disturbance metrics on the plant the SITL flies (pure).

The design analysis (:mod:`fcsitl.analysis.nominal`) judges the continuous controller on the
linear design model. The SITL flies something else: the discrete controller of the coefficient
file in the firmware's control chain (saturation, anti-windup) against the plant simulator's
nonlinear plant (servo lag and slew limit, deflection limits, transport delay, sample and hold).
:func:`as_flown` flies one scenario in the campaign's batch simulator with N = 1
(:func:`fcsitl.campaign.sim.fly`, proven equal to a two-process ``fcsitl sitl`` flight to 1e-9 by
``tests/test_batch_sitl.py``) and returns the axis's flight metrics, the definitions of
:mod:`fcsitl.requirements` (the ones the SITL verdict and the campaigns report).

To say *why* the two differ, the scenario is flown twice more, each variant removing one thing
the design model leaves out:

* ``ideal_servo``: the same flight with an ideal servo (deflection = clipped command: no lag, no
  slew limit): what remains of the difference is the deflection limits and the discrete loop;
* ``linear_range``: ideal servo and every event at :data:`LINEAR_RANGE_SCALE` of its amplitude,
  no gyro noise or bias, so that nothing saturates: the discrete controller and the hold alone
  (overshoot and settling are relative to the step, so they compare directly; the peak command
  is reported scaled back to the scenario's amplitude, the command the loop *asks* for).

:func:`linear_columns` gives the design model's figures in the same definitions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from firmware_model.coeffs import Coefficients

from .airframe import Airframe
from .campaign.flights import FlightBuilder
from .campaign.sim import fly
from .plant.core import COLUMNS
from .requirements import DISTURBANCE_METRICS, RECOVERY_BAND, SETTLE_BAND, STEP_METRICS
from .scenario import Scenario

#: amplitude of every event in the linear-range variant, relative to the scenario's
LINEAR_RANGE_SCALE = 0.01
#: metrics reported for each flight (the names of :data:`fcsitl.requirements.METRICS`)
REPORTED = (*STEP_METRICS, *DISTURBANCE_METRICS, "peak_actuator", "saturation_s", "peak_rate_rad_s")


def _fly_one(controllers: Mapping[str, Coefficients], airframe: Airframe, scenario: Scenario, seed: int):
    rate = float(airframe.loop_rate_hz)
    inputs = FlightBuilder(airframe, scenario, [], rate).batch(np.zeros((1, 0)), [seed])
    return fly(dict(controllers), inputs, rate, record=[0])


def _metrics(res, axis: str) -> dict[str, float]:
    return {k: float(res.metrics[axis][k][0]) for k in REPORTED}


def stability_of(res, scenario: Scenario, axis: str) -> dict:
    """The flight's stability verdict on ``axis`` (:func:`fcsitl.requirements.stability_check`
    with the shipped bounds): the linearized loop's spectral radius and growth rate beside the
    measured growth, the reasons it fails (none: stable) and which of loop and flight say so."""
    from .requirements import DEFAULT_BOUNDS, scenario_windows, stability_check

    m = res.metrics[axis]
    ch = stability_check(m, DEFAULT_BOUNDS["stability"][0], scenario_windows(scenario)[axis])
    keys = ("spectral_radius", "linear_growth_rate_1_s", "growth_rate_1_s", "tail_amplitude", "tail_limited_fraction")
    return {
        **{k: float(m[k][0]) for k in keys},
        "passed": bool(ch["passed"][0]),
        "reasons": [k for k, hit in ch["reasons"].items() if hit[0]],
        "seen_by": str(ch["seen_by"][0]),
        "growth_resolution_1_s": float(ch["resolution_1_s"]),
    }


def plant_description(airframe: Airframe, scenario: Scenario, axis: str) -> dict:
    """What the flown plant adds to the design model, for one axis (SI units)."""
    ax = airframe.axis(axis)
    ideal = scenario.servo == "ideal"
    return {
        "servo": scenario.servo,
        "servo_bandwidth_rad_s": None if ideal else ax.servo_bandwidth,
        "slew_limit_per_s": None if ideal else ax.u_rate_limit,
        "deflection_limits": [ax.u_min, ax.u_max],
        "delay_s": scenario.delay_s,
        "loop_rate_hz": airframe.loop_rate_hz,
        "gyro_noise_std_rad_s": scenario.gyro_std_rad_s,
        "perturbation": dataclasses.asdict(scenario.perturbation[axis]),
    }


def scenario_events(scenario: Scenario, axis: str) -> dict:
    """The axis's first step and first disturbance step of the scenario (what the metrics measure)."""
    steps = [e for e in scenario.events if e.axis == axis and e.kind in ("step", "doublet") and e.amplitude]
    dists = [e for e in scenario.events if e.axis == axis and e.kind == "disturbance_step" and e.amplitude]
    return {
        "step": {"time_s": steps[0].time_s, "amplitude": steps[0].amplitude, "kind": steps[0].kind} if steps else None,
        "disturbance": {"time_s": dists[0].time_s, "amplitude": dists[0].amplitude} if dists else None,
    }


def as_flown(
    axis: str,
    controllers: Mapping[str, Coefficients],
    airframe: Airframe,
    scenario: Scenario,
    *,
    seed: int = 0,
    ideal_servo_variant: bool = True,
    linear_range_variant: bool = True,
) -> dict:
    """Fly ``scenario`` with ``controllers`` (axis -> coefficient file) and report ``axis``.

    Returns
    -------
    dict
        ``scenario`` (name, mode, the axis's step and disturbance), ``plant``
        (:func:`plant_description`), ``metrics`` (as flown, :data:`REPORTED`), ``stability``
        (:func:`stability_of`: the linearized loop's spectral radius and the verdict), ``ideal_servo``
        (the same flight with an ideal servo, when asked and the scenario's servo is not ideal
        already), ``linear_range`` (the module docstring; with ``amplitude_scale`` and
        ``peak_actuator_at_full_amplitude``), ``definitions`` (the bands) and ``curves`` (t, setpoint, rate, command,
        deflection of the axis, for a figure).
    """
    res = _fly_one(controllers, airframe, scenario, seed)
    rows = res.records[0]
    col = {c: i for i, c in enumerate(COLUMNS)}
    out: dict = {
        "scenario": {
            "name": scenario.name,
            "source": scenario.source,
            "mode": scenario.mode,
            "duration_s": scenario.duration_s,
            **scenario_events(scenario, axis),
        },
        "plant": plant_description(airframe, scenario, axis),
        "metrics": _metrics(res, axis),
        "stability": stability_of(res, scenario, axis),
        "definitions": {
            "settling_band": SETTLE_BAND,
            "recovery_band": RECOVERY_BAND,
            "note": "fcsitl.requirements: the SITL verdict's and the campaigns' definitions",
        },
        "curves": {
            "t": rows[:, col["t_s"]],
            "setpoint": rows[:, col[f"sp_{axis}"]],
            "y": rows[:, col[f"rate_{axis}"] if scenario.mode == "rate" else col[axis]],
            "u": rows[:, col[f"u_{axis}"]],
            "deflection": rows[:, col[f"defl_{axis}"]],
        },
    }
    if ideal_servo_variant and scenario.servo != "ideal":
        ideal = _fly_one(controllers, airframe, dataclasses.replace(scenario, servo="ideal"), seed)
        out["ideal_servo"] = _metrics(ideal, axis)
    if linear_range_variant:
        k = LINEAR_RANGE_SCALE
        small = dataclasses.replace(
            scenario,
            servo="ideal",
            gyro_std_rad_s=0.0,
            gyro_bias_rad_s={a: 0.0 for a in scenario.gyro_bias_rad_s},
            events=tuple(dataclasses.replace(e, amplitude=e.amplitude * k) for e in scenario.events),
        )
        lr = _metrics(_fly_one(controllers, airframe, small, seed), axis)
        out["linear_range"] = {
            **lr,
            "amplitude_scale": k,
            "peak_actuator_at_full_amplitude": lr["peak_actuator"] / k,
        }
    return out


def linear_columns(linear: dict, scenario: Scenario, axis: str) -> dict:
    """The design model's figures of a rate-controller analysis, in the flight metrics' definitions.

    ``linear`` is :func:`fcsitl.analysis.nominal.analyze_rate_controller`'s result (with curves).
    The overshoot and the 2 % settling time are amplitude-free and defined alike; the disturbance
    figures are re-measured on the linear 0.1 disturbance response with the flight's 10 % recovery
    band, the peak scaled to the scenario's disturbance size, and the peak command of the unit
    step scaled to the scenario's step (the model is linear).
    """
    from .analysis.metrics import disturbance_metrics

    ev_step = scenario_events(scenario, axis)["step"]
    out: dict[str, float | None] = {
        "overshoot_pct": linear["step"]["overshoot_pct"],
        "settling_time_s": linear["step"]["settling_time_s"],
        "peak_deviation": None,
        "recovery_s": None,
        # the command of the unit step response, scaled to the scenario's step (rate mode)
        "peak_actuator_at_full_amplitude": (
            linear["step_peak_actuator"] * abs(ev_step["amplitude"])
            if ev_step is not None and scenario.mode == "rate" and "step_peak_actuator" in linear
            else None
        ),
    }
    ev = scenario_events(scenario, axis)["disturbance"]
    c = linear.get("curves")
    if ev is not None and c is not None:
        size = linear["disturbance"]["size"]
        d = disturbance_metrics(c["t"], c["dist_y"], size, threshold=RECOVERY_BAND)
        out["peak_deviation"] = abs(d["peak"]) * abs(ev["amplitude"]) / abs(size)
        out["recovery_s"] = d["recovery_time_s"]
    return out
