"""The firmware's parameter table: names, types, ranges, defaults, persistence format. Pure.

Names are at most 16 characters (MAVLink ``param_id``). The table order is fixed at
construction, so ``param_index`` and ``param_count`` are stable for the life of the process.
Integers travel as ``MAV_PARAM_TYPE_INT32`` with C-cast encoding (the float carries the integer
value); floats as ``MAV_PARAM_TYPE_REAL32``. Every parameter is documented in docs/mavlink.md.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass

from .axes import AXES, PARAM_SUFFIX
from .inputfile import InputFileError, parse_json, short
from .link import contract

REAL32 = contract.mavlink.MAV_PARAM_TYPE_REAL32
INT32 = contract.mavlink.MAV_PARAM_TYPE_INT32
#: largest parameter file read [bytes] (the whole table is about 1 KB)
MAX_FILE_BYTES = 64 * 2**10


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    lo: float
    hi: float
    kind: int  # REAL32 or INT32
    unit: str
    doc: str


def gain_param(axis: str) -> str:
    """Name of the outer-loop gain parameter of ``axis`` (``ATT_GAIN_P``, ``ATT_GAIN_R``)."""
    return f"ATT_GAIN_{PARAM_SUFFIX[axis]}"


def rate_limit_param(axis: str) -> str:
    """Name of the outer-loop rate-command limit parameter of ``axis`` (``RATE_LIM_P``, ...)."""
    return f"RATE_LIM_{PARAM_SUFFIX[axis]}"


def controller_param(axis: str) -> str:
    """Name of the active-coefficient-file parameter of ``axis`` (``CTRL_PITCH``, ``CTRL_ROLL``)."""
    return f"CTRL_{axis.upper()}"


class ParamError(ValueError):
    """A parameter name is unknown or a value is out of range (message says what is allowed)."""


def default_specs(
    *, gains: Mapping[str, float], rate_limits: Mapping[str, float], n_ctrl: Mapping[str, int], mode: int
) -> list[ParamSpec]:
    """The firmware's parameter table.

    Parameters
    ----------
    gains, rate_limits : dict
        Per axis (``"pitch"``, ``"roll"``) outer-loop defaults [1/s] and [rad/s], from the active
        coefficient files' ``outer_loop`` (:func:`firmware_model.coeffs.outer_loop_value`).
    n_ctrl : dict
        Number of coefficient files loaded per axis (the range of CTRL_PITCH / CTRL_ROLL).
    mode : int
        Default FLT_MODE (0 rate, 1 attitude).
    """
    specs = []
    for ax in AXES:
        specs.append(ParamSpec(gain_param(ax), gains[ax], 0.0, 100.0, REAL32, "1/s", f"outer attitude loop gain, {ax}"))
    for ax in AXES:
        specs.append(
            ParamSpec(
                rate_limit_param(ax),
                rate_limits[ax],
                0.01,
                20.0,
                REAL32,
                "rad/s",
                f"outer-loop rate-command limit, {ax}",
            )
        )
    specs += [
        ParamSpec("SP_ATT_MAX", 0.5, 0.0, 1.5, REAL32, "rad", "attitude setpoint limit (both axes)"),
        ParamSpec("SP_RATE_MAX", 2.0, 0.0, 20.0, REAL32, "rad/s", "rate setpoint limit (both axes)"),
        ParamSpec(
            "SP_SOURCE",
            0,
            0,
            2,
            INT32,
            "",
            "setpoint source: 0 auto (external while fresh, else scenario), 1 scenario, 2 external",
        ),
        ParamSpec("SP_TIMEOUT_S", 1.0, 0.05, 60.0, REAL32, "s", "external setpoint staleness limit"),
        ParamSpec("FLT_MODE", mode, 0, 1, INT32, "", "scenario setpoint mode: 0 rate, 1 attitude"),
        ParamSpec("SCN_AMP", 0.1, 0.0, 1.0, REAL32, "rad or rad/s", "built-in scenario amplitude"),
        ParamSpec(
            "HIL_TIMEOUT_S",
            contract.HIL_LINK_TIMEOUT_S,
            0.05,
            10.0,
            REAL32,
            "s",
            "plant link-loss timeout (no accepted HIL_SENSOR) before failsafe",
        ),
    ]
    for ax in AXES:
        specs.append(
            ParamSpec(
                controller_param(ax),
                0,
                0,
                max(n_ctrl.get(ax, 0) - 1, 0),
                INT32,
                "",
                f"active {ax} coefficient file (index among the {ax} files of --coeffs)",
            )
        )
    specs += sysid_specs()
    for _msgid, (name, hz) in contract.STREAMS.items():
        specs.append(ParamSpec(name, hz, 0.0, contract.MAX_STREAM_HZ, REAL32, "Hz", "GCS stream rate (0 off)"))
    for s in specs:
        assert len(s.name) <= 16, s.name
    return specs


def sysid_specs() -> list[ParamSpec]:
    """The system-identification mode's parameters (:mod:`firmware_model.control.sysid`):
    ArduPilot's names, defaults and ranges (``ArduCopter/mode_systemid.cpp``, ``var_info``;
    SID_MAGNITUDE has no range there), plus this firmware's two abort limits."""
    return [
        ParamSpec(
            "SID_AXIS", 0, 0, 13, INT32, "", "SysID axis: 7 rate roll, 8 rate pitch, 10 mixer roll, 11 mixer pitch"
        ),
        ParamSpec("SID_MAGNITUDE", 15.0, 0.0, 360.0, REAL32, "deg/s or 0-1", "SysID chirp magnitude"),
        ParamSpec("SID_F_START_HZ", 0.5, 0.01, 100.0, REAL32, "Hz", "SysID start frequency"),
        ParamSpec("SID_F_STOP_HZ", 40.0, 0.01, 100.0, REAL32, "Hz", "SysID stop frequency"),
        ParamSpec("SID_T_FADE_IN", 15.0, 0.0, 20.0, REAL32, "s", "SysID fade-in time"),
        ParamSpec("SID_T_REC", 70.0, 0.0, 255.0, REAL32, "s", "SysID total sweep length"),
        ParamSpec("SID_T_FADE_OUT", 2.0, 0.0, 5.0, REAL32, "s", "SysID fade-out time"),
        ParamSpec("SID_ABORT_ATT", 0.7, 0.05, 1.5, REAL32, "rad", "SysID abort: attitude limit (either axis)"),
        ParamSpec("SID_ABORT_RATE", 10.0, 0.1, 35.0, REAL32, "rad/s", "SysID abort: rate limit (either axis)"),
    ]


class ParamTable:
    """Values of a fixed list of :class:`ParamSpec`, with range checks."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        self.specs = list(specs)
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        self.values = [float(s.default) for s in self.specs]

    def __len__(self) -> int:
        return len(self.specs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def get(self, name: str) -> float:
        return self.values[self.index(name)]

    def spec(self, name: str) -> ParamSpec:
        return self.specs[self.index(name)]

    def check(self, name: str, value: float) -> float:
        """The value ``name`` would take, or :class:`ParamError` saying the allowed range."""
        s = self.spec(name)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParamError(f"{name}: value {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ParamError(f"{name}: value must be finite")
        if s.kind == INT32:
            if v != round(v):
                raise ParamError(f"{name}: must be an integer, got {v:g}")
            v = float(round(v))
        if not s.lo <= v <= s.hi:
            raise ParamError(f"{name}={v:g} out of range [{s.lo:g}, {s.hi:g}]")
        return v

    def set(self, name: str, value: float) -> float:
        """Range-check and store; returns the stored value."""
        v = self.check(name, value)
        self.values[self._index[name]] = v
        return v

    def as_dict(self) -> dict[str, float]:
        return {s.name: (int(v) if s.kind == INT32 else v) for s, v in zip(self.specs, self.values, strict=True)}

    def dumps(self) -> str:
        return json.dumps({"schema": "firmware_model.params", "params": self.as_dict()}, indent=1) + "\n"

    def parse_file(self, text: str, source: str) -> dict[str, float]:
        """Validate a parameter file's text; returns ``{name: value}`` without applying it.

        Raises
        ------
        ParamError
            Not JSON, nested too deep, wrong shape, unknown name, a value that is not a JSON
            number (``true``, ``"1.0"``) or out of range (the message names the file and the key).
        """
        try:
            doc = parse_json(text, source, what="parameter file")
        except InputFileError as e:
            raise ParamError(str(e)) from None
        if not isinstance(doc, dict) or not isinstance(doc.get("params"), dict):
            raise ParamError(f'{source}: expected an object {{"params": {{NAME: value, ...}}}}')
        out = {}
        for name, value in doc["params"].items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamError(f"{source}: 'params.{name}' must be a number, got {short(value)}")
            try:
                out[name] = self.check(name, value)
            except ParamError as e:
                raise ParamError(f"{source}: {e}") from None
        return out
