"""The coupled loop's three stability limits (largest rotor coupling, smallest servo bandwidth,
largest gyro latency): a scan for the first unstable point along the ray, then bisection on the
closed-loop poles of the exactly discretized loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from firmware_model.axes import ARRAY_ORDER

from ...airframe import Airframe
from ...errors import FcsitlError
from ...models.rotor import RotorParams, rotor_matrices
from .discrete import DPlant, discrete_plant
from .loop import close_pair, spectral_radius
from .path import PathConfig, continuous_path


@dataclass(frozen=True)
class Setup:
    """What :func:`build_loop` needs: airframe, rotor, plant path, controllers, mode."""

    airframe: Airframe
    rotor: RotorParams
    cfg: PathConfig
    laws: list
    mode: str = "rate"
    #: structural poles at z = 1 of the nominal loop, left out of the stability test
    marginal: int = 0

    @property
    def attitude(self) -> bool:
        return self.mode == "attitude" or any(lw.needs_attitude for lw in self.laws)


def build_plant(s: Setup, *, rotor_abc=None, lft=None) -> DPlant:
    cont = continuous_path(
        rotor_matrices(s.rotor) if rotor_abc is None else rotor_abc, s.cfg, attitude=s.attitude, lft=lft
    )
    return discrete_plant(cont, s.laws[0].dt, s.cfg)


def loop_radius(s: Setup, **kw) -> float:
    """Spectral radius of the closed loop of a setup (< 1: stable)."""
    return spectral_radius(close_pair(build_plant(s, **kw), s.laws, s.mode).A, s.marginal)


def stability_limit(
    stable, lo: float, hi: float, *, n_scan: int = 200, rtol: float = 1e-6, grow: float = 2.0, hi_max: float = 1e4
) -> dict:
    """The first parameter value along ``[lo, ...)`` at which ``stable(x)`` turns False.

    ``stable(lo)`` must hold. The upper end grows by ``grow`` from ``hi`` until an unstable
    value is found (or ``hi_max`` is passed: no limit); the interval is then scanned at
    ``n_scan`` points for the first unstable one and bisected to relative width ``rtol``.

    Returns
    -------
    dict
        ``limit`` (the last stable value, within ``rtol``; ``inf`` if none found),
        ``first_unstable``, ``evaluations``.
    """
    count = 0

    def st(x):
        nonlocal count
        count += 1
        return stable(x)

    if not st(lo):
        raise FcsitlError(f"the loop is unstable already at the start of the search ({lo:g})")
    h = hi
    while st(h):
        if h >= hi_max:
            return {"limit": math.inf, "first_unstable": None, "evaluations": count, "searched_to": float(hi_max)}
        h = min(h * grow if h > 0 else 1.0, hi_max)
    grid = np.linspace(lo, h, n_scan + 1)
    a, b = lo, h
    for x in grid[1:]:
        if not st(x):
            b = x
            break
        a = x
    while b - a > rtol * max(abs(b), 1e-12):
        mid = 0.5 * (a + b)
        if st(mid):
            a = mid
        else:
            b = mid
    return {"limit": float(a), "first_unstable": float(b), "evaluations": count, "searched_to": float(h)}


def coupling_limit(s: Setup, *, sign: float = 1.0, **kw) -> dict:
    """Largest scaling ``k`` of the typical coupling (``A_b, B_a = sign k typical``) keeping the
    pair stable (other coupling terms as in ``s.rotor``)."""
    typ = s.airframe.plant.rotor.typical_coupling
    if not (typ["A_b"] or typ["B_a"]):
        raise FcsitlError("the airframe has no [plant.rotor.typical_coupling] to scale (A_b = B_a = 0)")

    def stable(k):
        r = s.rotor.with_coupling(A_b=sign * k * typ["A_b"], B_a=sign * k * typ["B_a"])
        return loop_radius(replace(s, rotor=r)) < 1.0

    res = stability_limit(stable, 0.0, kw.pop("hi", 1.0), **kw)
    res["A_b"] = sign * res["limit"] * typ["A_b"] if math.isfinite(res["limit"]) else None
    res["B_a"] = sign * res["limit"] * typ["B_a"] if math.isfinite(res["limit"]) else None
    return res


def servo_limit(s: Setup, **kw) -> dict:
    """Smallest servo-frequency scaling keeping the pair stable (searched on ``1/scale``)."""
    if s.cfg.servo == "ideal":
        raise FcsitlError("an ideal servo has no bandwidth to scale")

    def stable(inv):
        return loop_radius(replace(s, cfg=replace(s.cfg, servo_scale=1.0 / inv))) < 1.0

    res = stability_limit(stable, 1.0, kw.pop("hi", 2.0), **kw)
    lim = res["limit"]
    scale = 1.0 / lim if math.isfinite(lim) else 0.0
    out = {"scale": scale, "evaluations": res["evaluations"], "searched_to_scale": 1.0 / res["searched_to"]}
    if s.cfg.servo == "first_order":
        out["bandwidth_rad_s"] = {a: s.cfg.bandwidth_rad_s[i] * scale for i, a in enumerate(ARRAY_ORDER)}
    else:
        out["natural_frequency_rad_s"] = {a: float(s.cfg.wn_rad_s[i] or 0.0) * scale for i, a in enumerate(ARRAY_ORDER)}
    return out


#: the latency search's end [s] (200 loop periods at 400 Hz: 400 delay states); beyond it "inf"
LATENCY_MAX_S = 0.5


def latency_limit(s: Setup, **kw) -> dict:
    """Largest gyro latency [s] keeping the pair stable (on top of the configured path);
    ``inf`` when the loop is still stable at :data:`LATENCY_MAX_S`."""

    def stable(tau):
        return loop_radius(replace(s, cfg=replace(s.cfg, latency_s=tau))) < 1.0

    # each loop period of latency adds two delay states: the search stops at LATENCY_MAX_S
    kw.setdefault("hi_max", LATENCY_MAX_S)
    res = stability_limit(stable, s.cfg.latency_s, kw.pop("hi", max(s.laws[0].dt, 2 * s.cfg.latency_s)), **kw)
    fs = s.airframe.plant.sensor.sample_rate_hz
    lim = res["limit"]
    return {
        "latency_s": lim,
        "gyro_samples": lim * fs if math.isfinite(lim) else math.inf,
        "loop_periods": lim / s.laws[0].dt if math.isfinite(lim) else math.inf,
        "evaluations": res["evaluations"],
        "searched_to_s": res["searched_to"],
    }
