"""Flight scenarios as data: setpoint steps and doublets, disturbances, perturbations, noise.

A scenario is a TOML file (shipped: ``fcsitl/data/scenario_default.toml``)::

    [scenario]
    name = "default"
    duration_s = 8.0
    mode = "rate"                 # setpoints are body rates ("rate") or angles ("attitude")

    [noise]
    gyro_std_rad_s = 0.0          # white gyro noise, standard deviation per sample [rad/s]
    gyro_bias_rad_s = 0.0         # constant gyro bias [rad/s]; a number or {pitch=.., roll=..}

    [plant]
    model = "design"              # or "rotor": the airframe's coupled rotor-fuselage model (docs/plant.md)
    servo = "first_order"         # "second_order" (airframe's [plant.servo]) or "ideal" (deflection = command)
    delay_s = 0.0                 # transport delay of the actuator command [s]
    substeps = 8                  # internal integration steps per loop period when limits act

    [plant.pitch]                 # optional per-axis perturbation: either
    delta = [0.0, 0.0, 0.0]       #   (dm, dc, dk) of the LFT, or
    # wn_pct = 30.0               #   natural frequency / damping moved by percent
    # zeta_pct = -25.0

    [[events]]
    time_s = 0.5
    axis = "pitch"                # "pitch", "roll" or "both"
    kind = "step"                 # step | doublet | disturbance_step | gust | turbulence | sysid
    amplitude = 0.2               # rad/s (rate mode) or rad (attitude mode)
    unit = "rad/s"                # optional: rad/s, deg/s, rad, deg

    [requirements]                # optional: what the flight must meet (fcsitl.requirements)
    overshoot_pct = 25.0          # an empty table: the shipped (thesis) defaults

Setpoint events add up (a step holds its amplitude from ``time_s`` on; a doublet is
``+amplitude`` for ``width_s`` then ``-amplitude`` for ``width_s``). Disturbance events add
up into the output disturbance ``d`` of each axis, which adds to the body rate: ``y = x + d``
as in the generalized plant of the thesis (3.7). ``gust`` is a 1-cosine pulse of ``duration_s``;
``turbulence`` is white noise through a first-order filter of ``bandwidth_rad_s`` with standard
deviation ``amplitude`` over ``duration_s`` (seeded).

Limits: a scenario file is read by the input rules of :mod:`fcsitl.inputs` (a regular file of
at most 1 MiB, strict UTF-8, nesting and finite numbers checked); an event's amplitude is at
most :data:`MAX_RATE_AMPLITUDE_RAD_S` (rates and disturbances) or :data:`MAX_ANGLE_AMPLITUDE_RAD`
(attitude setpoints), a perturbation at most :data:`MAX_PERTURBATION_PCT` percent or
:data:`MAX_DELTA` in the LFT's units; :func:`check_gyro_range` refuses noise and bias that
would put the gyro beyond the firmware's plausibility limit (docs/sitl.md, "Scenario limits").

``[requirements]`` (:func:`fcsitl.requirements.parse_requirements`): present (even empty), its
requirements are the flight's verdict; absent, the SITL enforces only the divergence bound
(``stability``) and reports the thesis defaults for information (docs/sitl.md).

Everything here is pure: :func:`parse_scenario` validates a dict and every error names its key;
:func:`setpoint_table` / :func:`disturbance_table` sample the scenario on the loop's time grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_model.axes import ARRAY_ORDER, AXES

from . import inputs
from .airframe import PLANT_MODELS
from .airframe import SERVO_MODELS as SERVO_MODELS
from .errors import FcsitlError
from .requirements import RequirementError, parse_requirements

SETPOINT_KINDS = ("step", "doublet")
#: the system-identification sweep flown by the firmware's SysID mode (:class:`Sweep`)
SYSID_KIND = "sysid"
SYSID_INJECTIONS = ("rate", "actuator")
DISTURBANCE_KINDS = ("disturbance_step", "gust", "turbulence")
KINDS = SETPOINT_KINDS + DISTURBANCE_KINDS
MODES = ("rate", "attitude")
SHIPPED = {
    "default": "scenario_default.toml",
    "perturbed": "scenario_perturbed.toml",
    "attitude": "scenario_attitude.toml",
    "gusts": "scenario_gusts.toml",
    "thesis": "scenario_thesis.toml",
}

_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0, "rad": 1.0, "deg": math.pi / 180.0}

#: largest amplitude of a rate setpoint, a disturbance or a turbulence [rad/s]: about three
#: times a MEMS gyro's full scale (the firmware's plausibility limit is 35 rad/s); larger values
#: only overflow the simulator's float32 messages
MAX_RATE_AMPLITUDE_RAD_S = 100.0
#: largest amplitude of an attitude setpoint [rad]
MAX_ANGLE_AMPLITUDE_RAD = math.pi
#: largest ``wn_pct`` / ``zeta_pct`` perturbation [percent] and ``|delta|`` of the LFT [-]
MAX_PERTURBATION_PCT = 1000.0
MAX_DELTA = 100.0
#: the gyro must stay within the firmware's limit by this many noise standard deviations
#: (:func:`check_gyro_range`; 5 sigma: one sample in 1.7 million beyond it)
GYRO_RANGE_SIGMAS = 5.0


class ScenarioError(FcsitlError):
    """The scenario file is malformed; the message names the key."""


@dataclass(frozen=True)
class Event:
    """One scenario event (SI units: rad, rad/s, s)."""

    time_s: float
    axis: str  # "pitch" or "roll" (``both`` is expanded at parse time)
    kind: str
    amplitude: float
    width_s: float = 0.0  # doublet half-width
    duration_s: float = 0.0  # gust / turbulence length
    bandwidth_rad_s: float = 0.0  # turbulence filter bandwidth


@dataclass(frozen=True)
class Sweep:
    """A ``kind = "sysid"`` event: the firmware's SysID mode entered at ``time_s`` [s] on
    ``axis`` with ``injection`` ``"rate"`` (``magnitude`` in rad/s, added to the rate target)
    or ``"actuator"`` (normalized, added at the mixer input); the chirp's frequencies [Hz] and
    times [s] are the SID_* parameters (docs/mavlink.md, "System identification mode")."""

    time_s: float
    axis: str
    injection: str
    magnitude: float
    f_start_hz: float
    f_stop_hz: float
    fade_in_s: float
    record_s: float
    fade_out_s: float


#: the keys of a sysid event, each required but ``unit`` (of the magnitude: rad/s or deg/s)
SWEEP_KEYS = (
    "time_s",
    "kind",
    "axis",
    "injection",
    "magnitude",
    "f_start_hz",
    "f_stop_hz",
    "fade_in_s",
    "record_s",
    "fade_out_s",
)


def _sweep(e: dict, w: str, duration: float) -> Sweep:
    """A sysid event's table, every key checked against the firmware's SID_* ranges
    (:func:`firmware_model.params.sysid_specs`) and the flight's duration."""
    from firmware_model.control.chirp import Chirp
    from firmware_model.control.sysid import START_DELAY_S
    from firmware_model.params import sysid_specs

    _check_keys(e, {*SWEEP_KEYS, "unit"}, w)
    spec = {s.name: s for s in sysid_specs()}
    t0 = _num(e, "time_s", w, nonneg=True)
    axis = e.get("axis")
    if axis not in AXES:
        raise ScenarioError(f"'{w}axis' of a sysid event must be pitch or roll, got {inputs.short(axis)}")
    inj = inputs.choice(e, "injection", f"{w}injection", SYSID_INJECTIONS, error=ScenarioError)
    mag = _num(e, "magnitude", w, positive=True)
    unit = e.get("unit")
    if unit is not None:
        if inj != "rate" or unit not in ("rad/s", "deg/s"):
            raise ScenarioError(f"'{w}unit' must be rad/s or deg/s, and only with injection = \"rate\"")
        mag *= _UNITS[unit]
    if inj == "rate" and math.degrees(mag) > spec["SID_MAGNITUDE"].hi:
        raise ScenarioError(
            f"'{w}magnitude' = {mag:g} rad/s is beyond SID_MAGNITUDE's {spec['SID_MAGNITUDE'].hi:g} deg/s"
        )
    if inj == "actuator" and mag > 1.0:
        raise ScenarioError(f"'{w}magnitude' = {mag:g} is beyond the actuator range (at most 1, normalized)")
    vals = {}
    for key, name in (
        ("f_start_hz", "SID_F_START_HZ"),
        ("f_stop_hz", "SID_F_STOP_HZ"),
        ("fade_in_s", "SID_T_FADE_IN"),
        ("record_s", "SID_T_REC"),
        ("fade_out_s", "SID_T_FADE_OUT"),
    ):
        sp = spec[name]
        vals[key] = _num(e, key, w, lo=sp.lo, hi=sp.hi)
    if vals["f_stop_hz"] <= vals["f_start_hz"]:
        raise ScenarioError(f"'{w}f_stop_hz' = {vals['f_stop_hz']:g} must be above f_start_hz = {vals['f_start_hz']:g}")
    why = Chirp.ardupilot(
        mag, vals["f_start_hz"], vals["f_stop_hz"], vals["fade_in_s"], vals["record_s"], vals["fade_out_s"]
    ).problem()
    if why:
        raise ScenarioError(f"'{w}record_s': {why}")
    if vals["fade_in_s"] + vals["fade_out_s"] > vals["record_s"]:
        raise ScenarioError(f"'{w}fade_in_s' + fade_out_s is longer than record_s = {vals['record_s']:g} s")
    end = t0 + START_DELAY_S + vals["record_s"]
    if end > duration:
        raise ScenarioError(
            f"'{w}record_s': the chirp ends at {end:g} s (time_s + {START_DELAY_S:g} s start delay + record_s), "
            f"after scenario.duration_s = {duration:g}"
        )
    return Sweep(t0, axis, inj, mag, **vals)


@dataclass(frozen=True)
class AxisPerturbation:
    delta: tuple[float, float, float] | None = None
    wn_pct: float = 0.0
    zeta_pct: float = 0.0


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    mode: str
    events: tuple[Event, ...]
    gyro_std_rad_s: float = 0.0
    gyro_bias_rad_s: dict = field(default_factory=lambda: {a: 0.0 for a in AXES})
    servo: str = "first_order"
    #: the plant flown: "design" (the identified rate dynamics) or "rotor" (docs/plant.md)
    model: str = "design"
    delay_s: float = 0.0
    substeps: int = 8
    perturbation: dict = field(default_factory=lambda: {a: AxisPerturbation() for a in AXES})
    source: str = ""
    #: the ``[requirements]`` table as written (None: the file has none); validated at parse time
    requirements_table: dict | None = None
    #: the ``kind = "sysid"`` events, in time order (not among :attr:`events`)
    sweeps: tuple[Sweep, ...] = ()

    @property
    def sweeps_end_s(self) -> float:
        """When the last sysid chirp ends (0 without one) [s]: the stability tail starts after it."""
        from firmware_model.control.sysid import START_DELAY_S

        return max((s.time_s + START_DELAY_S + s.record_s for s in self.sweeps), default=0.0)

    def setpoint_events(self, axis: str) -> list[Event]:
        return [e for e in self.events if e.axis == axis and e.kind in SETPOINT_KINDS]

    def disturbance_events(self, axis: str) -> list[Event]:
        return [e for e in self.events if e.axis == axis and e.kind in DISTURBANCE_KINDS]


def _num(tbl: dict, key: str, where: str, *, default=None, positive=False, nonneg=False, **kw) -> float:
    """``tbl[key]`` as a finite number (:func:`fcsitl.inputs.number`, naming ``where + key``)."""
    return inputs.number(
        tbl, key, f"{where}{key}", error=ScenarioError, default=default, positive=positive, nonneg=nonneg, **kw
    )


def _table(data: dict, key: str, where: str = "") -> dict:
    v = data.get(key, {})
    if not isinstance(v, dict):
        raise ScenarioError(f"'{where}{key}' must be a table")
    return v


def _check_keys(tbl: dict, allowed: set, where: str) -> None:
    for k in tbl:
        if k not in allowed:
            raise ScenarioError(f"unknown key '{where}{k}' (allowed: {', '.join(sorted(allowed))})")


def _noise(data: dict) -> tuple[float, dict[str, float]]:
    """``[noise]``: the gyro's noise standard deviation and its bias per axis [rad/s]."""
    noise = _table(data, "noise")
    _check_keys(noise, {"gyro_std_rad_s", "gyro_bias_rad_s"}, "noise.")
    std = _num(noise, "gyro_std_rad_s", "noise.", default=0.0, nonneg=True)
    bias_v = noise.get("gyro_bias_rad_s", 0.0)
    if isinstance(bias_v, dict):
        _check_keys(bias_v, set(AXES), "noise.gyro_bias_rad_s.")
        bias = {a: _num(bias_v, a, "noise.gyro_bias_rad_s.", default=0.0) for a in AXES}
    else:
        b = _num(noise, "gyro_bias_rad_s", "noise.", default=0.0)
        bias = {a: b for a in AXES}
    return std, bias


def _axis_perturbation(plant: dict, ax: str) -> AxisPerturbation:
    """``[plant.<axis>]``: the axis's (δm, δc, δk) or its wn / ζ change in percent."""
    t = _table(plant, ax, "plant.")
    w = f"plant.{ax}."
    _check_keys(t, {"delta", "wn_pct", "zeta_pct"}, w)
    if "delta" in t and ("wn_pct" in t or "zeta_pct" in t):
        raise ScenarioError(f"'{w}delta' and '{w}wn_pct'/'{w}zeta_pct' are exclusive: give one or the other")
    delta = None
    if "delta" in t:
        d = t["delta"]
        if (
            not isinstance(d, list)
            or len(d) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in d)
        ):
            raise ScenarioError(f"'{w}delta' must be a list of three finite numbers [dm, dc, dk]")
        delta = (float(d[0]), float(d[1]), float(d[2]))
        if max(map(abs, delta)) > MAX_DELTA:
            raise ScenarioError(f"'{w}delta' {list(delta)} has an entry beyond +-{MAX_DELTA:g}")
    wn = _num(t, "wn_pct", w, default=0.0, hi=MAX_PERTURBATION_PCT)
    zt = _num(t, "zeta_pct", w, default=0.0, hi=MAX_PERTURBATION_PCT)
    if wn <= -100 or zt <= -100:
        raise ScenarioError(f"'{w}wn_pct' and '{w}zeta_pct' must be > -100")
    return AxisPerturbation(delta, wn, zt)


def _plant_table(data: dict) -> tuple[str, str, float, int, dict[str, AxisPerturbation]]:
    """``[plant]``: model, servo, transport delay [s], substeps and each axis's perturbation."""
    plant = _table(data, "plant")
    _check_keys(plant, {"model", "servo", "delay_s", "substeps", *AXES}, "plant.")
    model = inputs.choice(plant, "model", "plant.model", PLANT_MODELS, error=ScenarioError, default="design")
    servo = inputs.choice(plant, "servo", "plant.servo", SERVO_MODELS, error=ScenarioError, default="first_order")
    delay = _num(plant, "delay_s", "plant.", default=0.0, nonneg=True)
    if delay > 1.0:
        raise ScenarioError(f"'plant.delay_s' = {delay} s is implausibly long (max 1 s)")
    sub = plant.get("substeps", 8)
    if isinstance(sub, bool) or not isinstance(sub, int) or not 1 <= sub <= 1000:
        raise ScenarioError(f"'plant.substeps' must be an integer 1..1000, got {sub!r}")
    pert = {ax: _axis_perturbation(plant, ax) for ax in AXES}
    return model, servo, delay, sub, pert


def _event(e: dict, w: str, duration: float, mode: str) -> list[Event]:
    """One ``[[events]]`` entry (not a sysid sweep) as its events (one per axis for ``both``)."""
    _check_keys(e, {"time_s", "axis", "kind", "amplitude", "unit", "width_s", "duration_s", "bandwidth_rad_s"}, w)
    kind = inputs.choice(e, "kind", f"{w}kind", (*KINDS, SYSID_KIND), error=ScenarioError)
    t0 = _num(e, "time_s", w, nonneg=True)
    if t0 >= duration:
        raise ScenarioError(f"'{w}time_s' = {t0} is not before scenario.duration_s = {duration}")
    axis = e.get("axis")
    if axis not in (*AXES, "both"):
        raise ScenarioError(f"'{w}axis' must be pitch, roll or both, got {axis!r}")
    amp = _num(e, "amplitude", w)
    unit = e.get("unit")
    if unit is not None:
        if not isinstance(unit, str) or unit not in _UNITS:
            raise ScenarioError(f"'{w}unit' must be one of {', '.join(_UNITS)}, got {inputs.short(unit)}")
        angle_unit = unit in ("rad", "deg")
        wants_angle = kind in SETPOINT_KINDS and mode == "attitude"
        if angle_unit != wants_angle:
            need = "rad or deg" if wants_angle else "rad/s or deg/s"
            raise ScenarioError(f"'{w}unit' {unit!r} does not fit a {kind} in {mode} mode (use {need})")
        amp *= _UNITS[unit]
    angle = kind in SETPOINT_KINDS and mode == "attitude"
    cap = MAX_ANGLE_AMPLITUDE_RAD if angle else MAX_RATE_AMPLITUDE_RAD_S
    if abs(amp) > cap:
        raise ScenarioError(
            f"'{w}amplitude' = {amp:g} {'rad' if angle else 'rad/s'} is beyond the largest "
            f"{'attitude' if angle else 'rate or disturbance'} amplitude {cap:g} {'rad' if angle else 'rad/s'}"
        )
    width = dur = bw = 0.0
    if kind == "doublet":
        width = _num(e, "width_s", w, positive=True)
    if kind in ("gust", "turbulence"):
        dur = _num(e, "duration_s", w, positive=True)
    if kind == "turbulence":
        bw = _num(e, "bandwidth_rad_s", w, positive=True)
        if amp < 0:
            raise ScenarioError(f"'{w}amplitude' of a turbulence is a standard deviation and must be >= 0")
    return [Event(t0, ax, kind, amp, width, dur, bw) for ax in (AXES if axis == "both" else (axis,))]


def _events(data: dict, duration: float, mode: str) -> tuple[list[Event], list[Sweep]]:
    """``[[events]]``: the setpoint and disturbance events in time order, and the sysid sweeps."""
    evs_raw = data.get("events", [])
    if not isinstance(evs_raw, list):
        raise ScenarioError("'events' must be an array of tables ([[events]])")
    events: list[Event] = []
    sweeps: list[Sweep] = []
    for i, e in enumerate(evs_raw):
        w = f"events[{i}]."
        if not isinstance(e, dict):
            raise ScenarioError(f"'events[{i}]' must be a table")
        if e.get("kind") == SYSID_KIND:
            sweeps.append(_sweep(e, w, duration))
            continue
        events += _event(e, w, duration, mode)
    events.sort(key=lambda ev: (ev.time_s, AXES.index(ev.axis)))
    return events, sweeps


def _requirements_table(data: dict) -> dict | None:
    """``[requirements]``, checked (:func:`fcsitl.requirements.parse_requirements`), as given."""
    req_tbl = data.get("requirements")
    if req_tbl is not None:
        if not isinstance(req_tbl, dict):
            raise ScenarioError("'requirements' must be a table ([requirements])")
        try:
            parse_requirements(req_tbl)
        except RequirementError as e:
            raise ScenarioError(str(e)) from None
    return req_tbl


def parse_scenario(data: dict, source: str = "<dict>") -> Scenario:
    """Validate a parsed scenario table.

    Raises
    ------
    ScenarioError
        Naming the key that is missing, unknown, of the wrong type or out of range.
    """
    if not isinstance(data, dict):
        raise ScenarioError("a scenario must be a TOML table")
    _check_keys(data, {"scenario", "noise", "plant", "events", "requirements"}, "")
    if "scenario" not in data:
        raise ScenarioError("missing table '[scenario]'")
    sc = _table(data, "scenario")
    _check_keys(sc, {"name", "description", "duration_s", "mode"}, "scenario.")
    name = sc.get("name", "scenario")
    if not isinstance(name, str) or not name:
        raise ScenarioError("'scenario.name' must be a non-empty string")
    duration = _num(sc, "duration_s", "scenario.", positive=True)
    if duration > 3600:
        raise ScenarioError(f"'scenario.duration_s' = {duration} is longer than one hour")
    mode = inputs.choice(sc, "mode", "scenario.mode", MODES, error=ScenarioError, default="rate")

    std, bias = _noise(data)
    model, servo, delay, sub, pert = _plant_table(data)
    events, sweeps = _events(data, duration, mode)
    req_tbl = _requirements_table(data)
    return Scenario(
        name=name,
        description=inputs.string(sc, "description", "scenario.description", error=ScenarioError, default=""),
        duration_s=duration,
        mode=mode,
        events=tuple(events),
        gyro_std_rad_s=std,
        gyro_bias_rad_s=bias,
        servo=servo,
        model=model,
        delay_s=delay,
        substeps=int(sub),
        perturbation=pert,
        source=source,
        requirements_table=req_tbl,
        sweeps=tuple(_check_sweeps(sweeps)),
    )


def _check_sweeps(sweeps: list[Sweep]) -> list[Sweep]:
    """Sweeps in time order; one at a time (the firmware refuses a second while one is on)."""
    from firmware_model.control.chirp import DWELL_PERIODS
    from firmware_model.control.sysid import START_DELAY_S

    sweeps.sort(key=lambda s: s.time_s)
    for a, b in zip(sweeps, sweeps[1:], strict=False):
        end = a.time_s + START_DELAY_S + a.fade_in_s + DWELL_PERIODS / a.f_start_hz + a.record_s + a.fade_out_s
        if b.time_s <= end:
            raise ScenarioError(
                f"the sysid event at {b.time_s:g} s starts before the one at {a.time_s:g} s has ended ({end:g} s)"
            )
    return sweeps


def scenario_text(path_or_name: str | Path | None = None) -> tuple[str, str]:
    """(TOML text, source) of a shipped scenario name (``default``) or a file path (read by the input rules)."""
    key = str(path_or_name or "default")
    if key in SHIPPED:
        return inputs.shipped_text(SHIPPED[key]), f"shipped:{key}"
    p = Path(key)
    if not p.exists():
        raise ScenarioError(f"scenario {key!r} is neither a shipped scenario ({', '.join(SHIPPED)}) nor a file")
    return inputs.input_text(p, what="scenario file", error=ScenarioError), str(p)


def loads_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML text; every error is one line naming ``source`` and the key."""
    data = inputs.parse_toml(text, source, what="scenario", error=ScenarioError)
    try:
        return parse_scenario(data, source)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}") from None


def load_scenario(path_or_name: str | Path | None = None) -> Scenario:
    """Load and validate a scenario by shipped name or TOML path."""
    text, source = scenario_text(path_or_name)
    return loads_scenario(text, source)


def check_gyro_range(scn: Scenario, limit_rad_s: float) -> None:
    """Refuse gyro noise and bias the firmware's gyro validation would reject.

    The plant's gyro reads rate + disturbance + bias + noise; a sample beyond ``limit_rad_s``
    (the firmware's plausibility limit, ``firmware_model.link.contract.MAX_RATE_RAD_S``) is
    rejected, so a bias beyond the limit or noise that reaches it fails (almost) every sample
    and the firmware never arms. Refused when ``|bias| + GYRO_RANGE_SIGMAS * std`` reaches the
    limit on an axis.

    Raises
    ------
    ScenarioError
        Naming the scenario and ``noise.gyro_std_rad_s`` / ``noise.gyro_bias_rad_s``.
    """
    for ax in AXES:
        bias = abs(scn.gyro_bias_rad_s[ax])
        reach = bias + GYRO_RANGE_SIGMAS * scn.gyro_std_rad_s
        if reach >= limit_rad_s:
            key = "noise.gyro_bias_rad_s" if bias >= limit_rad_s else "noise.gyro_std_rad_s"
            raise ScenarioError(
                f"{scn.source}: '{key}' puts the {ax} gyro beyond the firmware's validation limit "
                f"+-{limit_rad_s:g} rad/s (|bias| {bias:g} + {GYRO_RANGE_SIGMAS:g} x noise std "
                f"{scn.gyro_std_rad_s:g} = {reach:g} rad/s): the firmware would reject the gyro samples "
                "and never arm"
            )


# --- sampling on the loop grid (pure) -------------------------------------------------------


def n_cycles(scn: Scenario, rate_hz: float) -> int:
    """Number of loop cycles in the scenario."""
    return int(round(scn.duration_s * rate_hz))


def setpoint_table(scn: Scenario, rate_hz: float) -> np.ndarray:
    """Setpoints per cycle, shape ``(n, 2)``, columns in ``ARRAY_ORDER`` (roll, pitch) [rad/s or rad].

    Cycle ``k`` is at scenario time ``k / rate_hz``; an event at ``time_s`` takes effect from the
    first cycle at or after it.
    """
    n = n_cycles(scn, rate_hz)
    t = np.arange(n) / rate_hz
    out = np.zeros((n, 2))
    eps = 1e-9
    for j, ax in enumerate(ARRAY_ORDER):
        for e in scn.setpoint_events(ax):
            if e.kind == "step":
                out[:, j] += np.where(t >= e.time_s - eps, e.amplitude, 0.0)
            else:  # doublet
                up = (t >= e.time_s - eps) & (t < e.time_s + e.width_s - eps)
                dn = (t >= e.time_s + e.width_s - eps) & (t < e.time_s + 2 * e.width_s - eps)
                out[:, j] += np.where(up, e.amplitude, 0.0) - np.where(dn, e.amplitude, 0.0)
    return out


def disturbance_table(scn: Scenario, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
    """Output disturbance ``d`` per cycle, shape ``(n, 2)`` in ``ARRAY_ORDER`` (roll, pitch) [rad/s], held over the cycle.

    ``rng`` draws the turbulence (deterministic for a seeded generator).
    """
    n = n_cycles(scn, rate_hz)
    dt = 1.0 / rate_hz
    t = np.arange(n) * dt
    out = np.zeros((n, 2))
    eps = 1e-9
    for j, ax in enumerate(ARRAY_ORDER):
        for e in scn.disturbance_events(ax):
            on = t >= e.time_s - eps
            if e.kind == "disturbance_step":
                out[:, j] += np.where(on, e.amplitude, 0.0)
                continue
            win = on & (t < e.time_s + e.duration_s - eps)
            if e.kind == "gust":
                tau = (t - e.time_s) / e.duration_s
                out[:, j] += np.where(win, 0.5 * e.amplitude * (1.0 - np.cos(2 * np.pi * tau)), 0.0)
            else:  # turbulence: exact discretization of a first-order shaping filter
                a = math.exp(-e.bandwidth_rad_s * dt)
                g = e.amplitude * math.sqrt(1.0 - a * a)  # stationary std = amplitude
                w = rng.standard_normal(n)
                s = 0.0
                seq = np.zeros(n)
                for k in np.flatnonzero(win):
                    s = a * s + g * w[k]
                    seq[k] = s
                out[:, j] += seq
    return out
