"""The tunable space of a method and the controller pair a point of it makes (pure).

PID: each ``[tune.pid]`` gain is tuned on each axis (variables ``pitch.K``, ``roll.K``, ...),
mapped from the unit box: logarithmically when its lower bound is > 0 (gains span decades),
linearly otherwise. The start is the design rule's gains (:func:`fcsitl.design.pid.tune`, on the
flown or the design plant) clipped into the bounds; every other gain stays at the rule's value.
The document of a point is built as :func:`fcsitl.design.pid.design_pid` builds it (the law's
exact linearization, no discretization), with the tuned gains recorded in ``design``.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

import firmware_model.coeffs as schema
from firmware_model.axes import AXES
from firmware_model.control.pid import linearization
from firmware_model.lawspec import law_section, parse_law

from ..airframe import Airframe
from ..design.coefffile import TWO_DOF_INPUTS, build_document
from ..design.discretize import Discretized
from ..design.pid import STYLES, inverse_tustin, loop_radius, sampled_plant
from ..design.pid import tune as rule_tune
from .spec import TuneError, TuneSpec


@dataclass(frozen=True)
class Space:
    """The tuned variables: ``names`` ("axis.gain"), bounds ``lo``, ``hi`` and ``log`` scaling."""

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    log: np.ndarray

    @property
    def n(self) -> int:
        return len(self.names)

    def values(self, u: np.ndarray) -> np.ndarray:
        """Unit-box point -> variable values."""
        u = np.clip(np.asarray(u, float), 0.0, 1.0)
        with np.errstate(divide="ignore"):
            lg = np.exp(
                np.log(np.where(self.log, self.lo, 1.0)) * (1 - u) + np.log(np.where(self.log, self.hi, 1.0)) * u
            )
        return np.where(self.log, lg, self.lo + (self.hi - self.lo) * u)

    def unit(self, x: np.ndarray) -> np.ndarray:
        """Variable values -> unit-box point (clipped into the box)."""
        x = np.clip(np.asarray(x, float), self.lo, self.hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            lg = (np.log(np.where(self.log, x, 1.0)) - np.log(np.where(self.log, self.lo, 1.0))) / (
                np.log(np.where(self.log, self.hi, 2.0)) - np.log(np.where(self.log, self.lo, 1.0))
            )
        return np.clip(np.where(self.log, lg, (x - self.lo) / (self.hi - self.lo)), 0.0, 1.0)

    def as_dict(self) -> dict:
        return {
            n: {"lo": float(a), "hi": float(b), "scale": "log" if g else "linear"}
            for n, a, b, g in zip(self.names, self.lo, self.hi, self.log, strict=True)
        }


@dataclass
class PidProblem:
    """What a PID point needs: the airframe, the style, the plants the rule tunes on, the rule's gains."""

    af: Airframe
    style: str
    specs: dict  #: axis -> FlownSpec or None (design plant)
    base: dict  #: axis -> the rule's gains (generic keys)
    space: Space

    @property
    def kind(self) -> str:
        return STYLES[self.style]

    def gains(self, x: np.ndarray) -> dict[str, dict[str, float]]:
        """axis -> gains at the variable values ``x``."""
        out = {a: dict(self.base[a]) for a in AXES}
        for name, v in zip(self.space.names, x, strict=True):
            a, k = name.split(".", 1)
            out[a][k] = float(v)
        return out

    def start(self) -> np.ndarray:
        """The rule's gains as variable values (clipped into the bounds)."""
        x = np.array([self.base[n.split(".")[0]][n.split(".", 1)[1]] for n in self.space.names], float)
        return np.clip(x, self.space.lo, self.space.hi)

    def documents(self, x: np.ndarray) -> dict[str, dict]:
        """axis -> finalized coefficient document at ``x``."""
        return {a: pid_document(self.af, a, self.style, g, self.specs[a]) for a, g in self.gains(x).items()}

    def radii(self, x: np.ndarray) -> dict[str, float]:
        """axis -> spectral radius of the nominal sampled loop (the rule's plant) at ``x``."""
        dt = 1.0 / float(self.af.loop_rate_hz)
        return {
            a: float(loop_radius(self.kind, g, sampled_plant(self.af.axis(a), dt, self.specs[a])))
            for a, g in self.gains(x).items()
        }


def pid_problem(af, tune: TuneSpec) -> PidProblem:
    """The PID space of ``tune`` on airframe ``af`` (the rule's gains as the start)."""
    from ..models.flown import flown_spec

    rate = float(af.loop_rate_hz)
    dt = 1.0 / rate
    specs = {a: flown_spec(af, a, rate_hz=rate) if tune.plant == "flown" else None for a in AXES}
    base: dict[str, dict[str, float]] = {}
    for a in AXES:
        gains, _rec = rule_tune(tune.style, af.axis(a), sampled_plant(af.axis(a), dt, specs[a]))
        base[a] = {k: float(v) for k, v in gains.items()}
    nyq = rate / 2.0
    names: list[str] = []
    lo: list[float] = []
    hi: list[float] = []
    for k, (blo, bhi) in tune.tunables.items():
        if k in ("DGYRO_CUTOFF", "FLTT", "FLTE", "FLTD") and bhi >= nyq:
            raise TuneError(f"'tune.pid.{k}': {bhi:g} Hz is not below the loop's Nyquist frequency {nyq:g} Hz")
        for ax in AXES:
            names.append(f"{ax}.{k}")
            lo.append(blo)
            hi.append(bhi)
    lo_a, hi_a = np.array(lo, float), np.array(hi, float)
    space = Space(tuple(names), lo_a, hi_a, lo_a > 0)
    return PidProblem(af=af, style=tune.style, specs=specs, base=base, space=space)


def pid_document(af, axis: str, style: str, gains: dict, spec) -> dict:
    """The coefficient document of ``style``'s law with ``gains`` on ``axis`` (validated)."""
    kind = STYLES[style]
    ax = af.axis(axis)
    rate = float(af.loop_rate_hz)
    dt = 1.0 / rate
    sec = law_section(kind, axis, gains)
    law = parse_law(sec, axis)
    A, B, C, D = linearization(law, dt)
    Kd = ct.ss(A, B, C, D, dt)
    Kc = inverse_tustin(A, B, C, D, dt)
    disc = Discretized(Kc=Kc, Kd=Kd, dt=dt, method="law", prewarp_rad_s=None, realization="law linearization")
    design_inputs = {"method": "pid", "style": style, "axis": axis, "rate_hz": rate, "tuned_by": "fcsitl tune"}
    if spec is not None:
        design_inputs.update(plant="flown", flown=spec.as_dict())
    doc = build_document(
        airframe=af,
        axis=ax,
        method="pid",
        disc=disc,
        inputs=TWO_DOF_INPUTS,
        design={"style": style, "law": kind, "gains": {k: float(v) for k, v in gains.items()}, "tuned": True},
        design_inputs=_plain(design_inputs),
    )
    doc = {k: v for k, v in doc.items() if k not in ("sha256", "anti_windup")}
    doc["law"] = sec
    doc["sos"] = None
    doc["discrete"] = {**doc["discrete"], "method": "exact linearization of the law (no discretization)"}
    doc = schema.finalize(doc)
    schema.validate(doc, f"tuned_{axis}")
    return doc


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


__all__ = ["PidProblem", "Space", "pid_document", "pid_problem"]
