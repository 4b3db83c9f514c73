"""The coupled-loop analysis of a controller pair (:func:`analyze_pair`, a JSON-ready result), its
rate-step responses, and every method's pair side by side for the thesis comparison. Text and
figures of the result: :mod:`.report`, :mod:`.figures`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from firmware_model.axes import ARRAY_ORDER

from ...airframe import Airframe
from ...defaults import airframe_defaults, coupling_missing
from ...models.rotor import rotor_params
from .limits import Setup, build_plant, coupling_limit, latency_limit, servo_limit
from .loop import close_pair, load_pair, marginal_poles, spectral_radius
from .margins import disk_margins
from .mu_loop import mu_coupled
from .path import path_config


def step_responses(s: Setup, *, duration_s: float = 4.0, amplitude: float = 0.2) -> dict:
    """Linear closed-loop responses to a rate-command step on each axis (rate mode).

    Returns ``{t, <axis>: {rate: (n, 2), u: (n, 2)}}`` (array order columns) for a step of
    ``amplitude`` [rad/s] on that axis at ``t = 0``.
    """
    loop = close_pair(build_plant(s), s.laws, "rate")
    dt = loop.dt
    n = int(round(duration_s / dt)) + 1
    out: dict = {"t": np.arange(n) * dt}
    for i, name in enumerate(ARRAY_ORDER):
        X = np.zeros(loop.A.shape[0])
        v = np.zeros(loop.B.shape[1])
        rate = np.zeros((n, 2))
        u = np.zeros((n, 2))
        ac = np.zeros(2)
        rs, us = loop.outputs["rate"], loop.outputs["u"]
        for k in range(n):
            v[loop.inputs["r"]] = 0.0
            v[loop.inputs["r"].start + i] = amplitude
            v[loop.inputs["ac"]] = ac
            y = loop.C @ X + loop.D @ v
            rate[k], u[k] = y[rs], y[us]
            X = loop.A @ X + loop.B @ v
            ac = ac + dt * v[loop.inputs["r"]]
        out[name] = {"rate": rate, "u": u}
    return out


def analyze_pair(
    airframe: Airframe,
    files,
    *,
    coupling_scale: float | None = None,
    servo: str | None = None,
    latency_samples: float | None = None,
    delay_s: float = 0.0,
    mode: str = "rate",
    mu: bool = True,
    vertex_search: bool = True,
    steps: bool = False,
    progress=None,
) -> dict:
    """The coupled-loop analysis of a controller pair (see the module docstring).

    Parameters
    ----------
    airframe : Airframe
    files : two coefficient files (one per axis) or loaded ``Coefficients``.
    coupling_scale : float, optional
        Fly ``A_b, B_a = coupling_scale x typical`` instead of the file's coupling.
    servo, latency_samples, delay_s : plant-path overrides (see :func:`path_config`).
    mode : ``"rate"`` or ``"attitude"`` (the firmware's outer loop closed).
    mu, vertex_search : run the µ analysis (and its exact vertex lower bound).
    steps : also compute rate-step responses with the coupling as flown, at the typical
        coupling and at 0.95 x the coupling limit (``curves["steps"]``).
    progress : callable(str), optional

    Returns
    -------
    dict
        JSON-ready (curves under ``curves``).
    """
    with _single_thread():
        return _analyze_pair(
            airframe, files, coupling_scale, servo, latency_samples, delay_s, mode, mu, vertex_search, steps, progress
        )


def _single_thread():
    """Limit BLAS to one thread: the matrices here are small, and threaded BLAS on a busy
    machine makes each ``expm`` 100x slower (measured)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(1)


def _analyze_pair(
    airframe, files, coupling_scale, servo, latency_samples, delay_s, mode, mu, vertex_search, steps, progress
):
    say = progress or (lambda _m: None)
    laws = load_pair(files)
    rot = rotor_params(airframe, coupling_scale=coupling_scale)
    cfg = path_config(airframe, servo=servo, latency_samples=latency_samples, delay_s=delay_s)
    s = Setup(airframe, rot, cfg, laws, mode)
    rate_hz = 1.0 / laws[0].dt
    say("closing the coupled loop")
    plant = build_plant(s)
    A_cl = close_pair(plant, laws, mode).A
    s = replace(s, marginal=marginal_poles(A_cl))
    rho = spectral_radius(A_cl, s.marginal)
    res: dict = {
        "controllers": {lw.axis: {"method": lw.method, "file": lw.source, "order": int(lw.A.shape[0])} for lw in laws},
        "loop_rate_hz": rate_hz,
        "mode": mode,
        "plant": {
            "rotor": {k: float(v) if not isinstance(v, bool) else v for k, v in rot.__dict__.items()},
            "servo": cfg.servo,
            "servo_bandwidth_rad_s": dict(zip(ARRAY_ORDER, cfg.bandwidth_rad_s, strict=True)),
            "servo_natural_frequency_rad_s": dict(zip(ARRAY_ORDER, cfg.wn_rad_s, strict=True)),
            "antialias_hz": cfg.antialias_hz,
            "gyro_latency_s": cfg.latency_s,
            "transport_delay_s": cfg.delay_s,
            "typical_coupling": dict(airframe.plant.rotor.typical_coupling),
            "typical_coupling_source": airframe.plant.rotor.typical_source,
        },
        "defaults": airframe_defaults(airframe),
        "stable": bool(rho < 1.0),
        "spectral_radius": rho,
        "marginal_poles_at_1": s.marginal,
        "curves": {},
    }
    if rho >= 1.0:
        return res
    say("disk margins")
    dm = disk_margins(plant, laws, mode=mode)
    res["curves"]["disk"] = {"omega": dm.pop("omega"), **dm.pop("alpha_curves")}
    res["disk_margins"] = dm
    say("coupling, servo and latency limits (bisection on closed-loop poles)")
    limits: dict = {}
    missing = coupling_missing(airframe)
    if missing is None:
        # (the opposite sign gives the same limit when the laws are decoupled: p -> -p mirrors it)
        limits["coupling_scale"] = coupling_limit(s, sign=1.0)
    else:
        limits["coupling_scale"] = {"limit": None, "not_computed": missing}
    if cfg.servo != "ideal":
        limits["servo"] = servo_limit(s)
    limits["gyro_latency"] = latency_limit(s)
    res["limits"] = limits
    if mu:
        say("µ of the coupled loop")
        m = mu_coupled(s, vertex_search=vertex_search)
        if missing is not None:
            m["coupling_not_uncertain"] = missing
        res["curves"]["mu"] = {"omega": m.pop("omega"), "upper": m.pop("upper_curve")}
        res["mu"] = m
    if steps:
        say("step responses")
        fam = {"as flown": s}
        if missing is None:
            typ = airframe.plant.rotor.typical_coupling
            fam["typical coupling"] = replace(s, rotor=s.rotor.with_coupling(**typ))
            lim = limits["coupling_scale"]["limit"]
            if math.isfinite(lim):
                k = 0.95 * lim
                fam[f"0.95 x limit ({k:.3g} x typical)"] = replace(
                    s, rotor=s.rotor.with_coupling(A_b=k * typ["A_b"], B_a=k * typ["B_a"])
                )
        res["curves"]["steps"] = {label: step_responses(su) for label, su in fam.items()}
    return res


# ----------------------------------------------------------------------------------------------
# the thesis comparison's section: every method's tolerance of the rotor plant


def method_comparison(airframe: Airframe, pairs: dict, *, progress=None) -> dict:
    """Tolerated coupling, servo bandwidth and gyro latency of each method's pair, side by side.

    Parameters
    ----------
    airframe : Airframe
    pairs : dict
        method -> the two coefficient files or loaded ``Coefficients`` (one per axis).
    progress : callable(str), optional

    Returns
    -------
    dict
        method -> :func:`analyze_pair` result (no µ; with the step responses for the figures).
    """
    say = progress or (lambda _m: None)
    out = {}
    for method, files in pairs.items():
        say(f"[{method} pair] coupled rotor plant: margins and limits")
        out[method] = analyze_pair(airframe, files, mu=False, steps=True)
    return out
