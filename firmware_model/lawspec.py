"""The ``law`` section of a coefficient file: the PID rate laws real autopilots fly (issue 20 §4).

A coefficient file of the two-input form (``[rate_cmd, rate]``, :data:`firmware_model.coeffs.FORMS`)
may carry a ``law`` section; the firmware then runs that law (:mod:`firmware_model.control.pid`)
instead of the ``discrete`` state space, which holds the law's small-signal linearization (what
``analyze`` and the linear cross-checks read). Two law types:

``pid-px4``
    PX4's multicopter rate controller, ``src/lib/rate_control/rate_control.cpp``
    (``RateControl::update``, ``RateControl::updateIntegral``) with the gains as
    ``src/modules/mc_rate_control/MulticopterRateControl.cpp`` (``parameters_updated``) sets them:
    ``K`` scales P, I and D, not FF. The D input is the measured rate's backward difference
    low-passed as ``VehicleAngularVelocity::FilterAngularAcceleration`` does (an ``AlphaFilter``,
    first order, cutoff ``IMU_DGYRO_CUTOFF``).
``pid-ardupilot-heli``
    ArduPilot's ``AC_HELI_PID`` as ``AC_AttitudeControl_Heli::rate_bf_to_motor_roll_pitch`` runs
    it: ``update_leaky_i`` (leak toward ILMI), ``AC_PID::update_all`` (target, error and derivative
    filters, the limit flag), plus ``get_ff``.

The file stores each parameter under the autopilot's own name for its axis (``MC_PITCHRATE_P``,
``ATC_RAT_RLL_IMAX``, ...) with the autopilot's defaults beside them; :func:`parse_law` turns
that into a :class:`LawSpec` with generic keys (``P``, ``I``, ...). Pure: no files, no globals
that change.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

PX4 = "pid-px4"
ARDUPILOT = "pid-ardupilot-heli"
LAW_TYPES = (PX4, ARDUPILOT)

#: PX4 parameter name of each generic key, per axis (mc_rate_control_params.c; IMU_DGYRO_CUTOFF in
#: the sensors module)
PX4_NAMES: dict[str, dict[str, str]] = {
    axis: {
        "P": f"MC_{a}RATE_P",
        "I": f"MC_{a}RATE_I",
        "D": f"MC_{a}RATE_D",
        "FF": f"MC_{a}RATE_FF",
        "K": f"MC_{a}RATE_K",
        "INT_LIM": f"MC_{a[0]}R_INT_LIM",
        "DGYRO_CUTOFF": "IMU_DGYRO_CUTOFF",
    }
    for axis, a in (("pitch", "PITCH"), ("roll", "ROLL"))
}
#: PX4's defaults (mc_rate_control_params.c: P 0.15, I 0.2, D 0.003, FF 0, K 1, INT_LIM 0.3, the
#: same for roll and pitch; IMU_DGYRO_CUTOFF 20 Hz since PX4 1.17, 30 Hz before) [normalized
#: torque per rad/s, per rad, per rad/s^2; Hz]
PX4_DEFAULTS: dict[str, float] = {
    "P": 0.15,
    "I": 0.2,
    "D": 0.003,
    "FF": 0.0,
    "K": 1.0,
    "INT_LIM": 0.3,
    "DGYRO_CUTOFF": 20.0,
}
#: the integrator gain factor's scale in RateControl::updateIntegral: i_factor = max(0, 1 - (e / 400 deg/s)^2)
PX4_I_FACTOR_RATE_RAD_S = math.radians(400.0)
#: the threshold of "torque not allocated" in MulticopterRateControl::Run (FLT_EPSILON)
PX4_SATURATION_EPS = 1.1920928955078125e-07

#: ArduPilot parameter name of each generic key, per axis (AC_HELI_PID var_info; the heli option
#: bit 0 of H_OPTIONS is "use leaky I", AP_MotorsHeli::HeliOption::USE_LEAKY_I)
ARDUPILOT_NAMES: dict[str, dict[str, str]] = {
    axis: {
        **{k: f"ATC_RAT_{a}_{k}" for k in ("P", "I", "D", "FF", "IMAX", "ILMI", "FLTT", "FLTE", "FLTD", "SMAX")},
        "PDMX": f"ATC_RAT_{a}_PDMX",
        "D_FF": f"ATC_RAT_{a}_D_FF",
        "H_OPTIONS": "H_OPTIONS",
    }
    for axis, a in (("pitch", "PIT"), ("roll", "RLL"))
}
#: ArduPilot's helicopter roll/pitch defaults (AC_AttitudeControl_Heli.h: AC_ATC_HELI_RATE_RP_P
#: 0.024, _I 0.15, _D 0.001, _IMAX 0.4, _FF 0.15, FLTE = AC_ATC_HELI_RATE_RP_FILT_HZ 20, FLTT =
#: AC_ATTITUDE_HELI_RATE_RP_FF_FILTER 20, FLTD 0; ILMI AC_PID_LEAK_MIN 0.1 in AC_HELI_PID.h; SMAX,
#: PDMX, D_FF 0 (off); H_OPTIONS 1: the leaky integrator)
ARDUPILOT_DEFAULTS: dict[str, float] = {
    "P": 0.024,
    "I": 0.15,
    "D": 0.001,
    "FF": 0.15,
    "IMAX": 0.4,
    "ILMI": 0.1,
    "FLTT": 20.0,
    "FLTE": 20.0,
    "FLTD": 0.0,
    "SMAX": 0.0,
    "PDMX": 0.0,
    "D_FF": 0.0,
    "H_OPTIONS": 1.0,
}
#: AC_ATTITUDE_HELI_RATE_INTEGRATOR_LEAK_RATE (AC_AttitudeControl_Heli.h): fraction of (I - ILMI)
#: removed per call of update_leaky_i
ARDUPILOT_LEAK_RATE = 0.02
#: keys the law does not model: they must be 0 (the autopilot's "off")
ARDUPILOT_OFF = ("SMAX", "PDMX", "D_FF")

NAMES = {PX4: PX4_NAMES, ARDUPILOT: ARDUPILOT_NAMES}
DEFAULTS = {PX4: PX4_DEFAULTS, ARDUPILOT: ARDUPILOT_DEFAULTS}
SOURCES = {
    PX4: "PX4-Autopilot src/lib/rate_control/rate_control.cpp (RateControl::update, updateIntegral); "
    "src/modules/mc_rate_control/MulticopterRateControl.cpp (parameters_updated: K scales P, I, D; the "
    "allocator's saturation flags); src/modules/sensors/vehicle_angular_velocity/VehicleAngularVelocity.cpp "
    "(FilterAngularAcceleration: backward difference, AlphaFilter at IMU_DGYRO_CUTOFF)",
    ARDUPILOT: "ArduPilot libraries/AC_PID/AC_PID.cpp (update_all, update_i, get_ff), libraries/AC_PID/"
    "AC_HELI_PID.cpp (update_leaky_i), libraries/AC_AttitudeControl/AC_AttitudeControl_Heli.cpp "
    "(rate_bf_to_motor_roll_pitch: leak, update_all with the motors' limit flag, + get_ff)",
}


class LawError(ValueError):
    """A ``law`` section that is malformed or names a law the firmware does not run."""


@dataclass(frozen=True)
class LawSpec:
    """A validated ``law`` section: its type and its parameters under generic keys."""

    type: str
    gains: Mapping[str, float]

    def __getitem__(self, key: str) -> float:
        return self.gains[key]


def alpha_px4(dt: float, cutoff_hz: float) -> float:
    """PX4 ``AlphaFilter::setCutoffFreq`` weight: ``dt / (dt + 1/(2 pi fc))``; 1 (no filter) when
    the cutoff is 0 or not below half the sample rate (VehicleAngularVelocity::ResetFilters)."""
    fs = 1.0 / dt
    if not (0.0 < cutoff_hz < fs / 2.0):
        return 1.0
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


def alpha_ardupilot(dt: float, cutoff_hz: float) -> float:
    """ArduPilot ``calc_lowpass_alpha_dt``: ``dt / (dt + 1/(2 pi f))``; 1 (no filter) for f = 0."""
    if cutoff_hz <= 0.0:
        return 1.0
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def parse_law(sec: Any, axis: str, where: str = "law") -> LawSpec:
    """Check a ``law`` section and return its :class:`LawSpec` (raises :class:`LawError` naming the key).

    ``sec`` is ``{"type": ..., "parameters": {NAME: value}, ...}`` with every parameter of the
    type under its name for ``axis``; extra keys (``defaults``, ``source``) are informational.
    """
    if not isinstance(sec, dict):
        raise LawError(f"'{where}' must be an object {{type, parameters}}, got {type(sec).__name__}")
    kind = sec.get("type")
    if kind not in LAW_TYPES:
        raise LawError(f"'{where}.type' must be one of {list(LAW_TYPES)}, got {kind!r}")
    params = sec.get("parameters")
    if not isinstance(params, dict):
        raise LawError(f"'{where}.parameters' must be an object of named numbers")
    names = NAMES[kind][axis]
    known = set(names.values())
    extra = sorted(k for k in params if k not in known)
    if extra:
        raise LawError(f"'{where}.parameters.{extra[0]}' is not a {kind} parameter of the {axis} axis")
    gains: dict[str, float] = {}
    for key, name in names.items():
        if name not in params:
            raise LawError(f"missing '{where}.parameters.{name}'")
        v = params[name]
        if not _number(v):
            raise LawError(f"'{where}.parameters.{name}' must be a finite number, got {v!r}")
        if v < 0:
            raise LawError(f"'{where}.parameters.{name}' must be >= 0, got {v!r}")
        gains[key] = float(v)
    if kind == PX4 and not gains["K"] > 0:
        raise LawError(f"'{where}.parameters.{names['K']}' must be > 0, got {gains['K']!r}")
    if kind == ARDUPILOT:
        for key in ARDUPILOT_OFF:
            if gains[key] != 0.0:
                raise LawError(
                    f"'{where}.parameters.{names[key]}' is {gains[key]:g}: this firmware runs AC_HELI_PID "
                    f"with {key} off (0) only"
                )
        if gains["H_OPTIONS"] != int(gains["H_OPTIONS"]):
            raise LawError(f"'{where}.parameters.H_OPTIONS' must be an integer bit mask, got {gains['H_OPTIONS']!r}")
    return LawSpec(kind, gains)


def law_section(kind: str, axis: str, gains: Mapping[str, float]) -> dict[str, Any]:
    """The ``law`` section for ``gains`` (generic keys; missing ones take the autopilot's defaults)."""
    names = NAMES[kind][axis]
    defaults = DEFAULTS[kind]
    values = {**defaults, **dict(gains)}
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise LawError(f"unknown {kind} gain {unknown[0]!r}; known: {sorted(names)}")
    return {
        "type": kind,
        "parameters": {names[k]: float(values[k]) for k in names},
        "defaults": {names[k]: float(defaults[k]) for k in names},
        "source": SOURCES[kind],
    }
