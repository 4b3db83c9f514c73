"""A scenario's sysid events as the firmware flies them: SID_* parameters, entry cycle, injection. Pure.

The SITL plant sends, at the first cycle ``k`` at or after an event's ``time_s`` and before that
cycle's sensor, the event's SID_* parameters and ``MAV_CMD_DO_SET_MODE`` (custom mode 25) in one
datagram with its barrier; the firmware enters the mode at its clock of that instant, the
previous cycle's sensor time ``t[k-1]``, and injects from cycle ``k`` on
(:class:`firmware_model.control.sysid.SysIdMode`). :func:`injection_table` computes the same
injection per cycle with the firmware's own law, for the batch simulator (which has no
GCS link; it does not model the mode's attitude/rate aborts).
"""

from __future__ import annotations

import math

import numpy as np

from firmware_model.axes import ARRAY_ORDER
from firmware_model.control.sysid import CODES, SysIdMode
from firmware_model.params import ParamTable, sysid_specs

from .scenario import Scenario, Sweep

#: injection kinds, the table's middle index
KIND_INDEX = {"rate": 0, "actuator": 1}


def sweep_params(sw: Sweep) -> dict[str, float]:
    """The SID_* parameters that fly ``sw`` (SID_MAGNITUDE in deg/s for a rate injection)."""
    mag = math.degrees(sw.magnitude) if sw.injection == "rate" else sw.magnitude
    return {
        "SID_AXIS": float(CODES[(sw.axis, sw.injection)]),
        "SID_MAGNITUDE": mag,
        "SID_F_START_HZ": sw.f_start_hz,
        "SID_F_STOP_HZ": sw.f_stop_hz,
        "SID_T_FADE_IN": sw.fade_in_s,
        "SID_T_REC": sw.record_s,
        "SID_T_FADE_OUT": sw.fade_out_s,
    }


def entry_cycle(sw: Sweep, rate_hz: float) -> int:
    """The first cycle at or after ``sw.time_s`` (the scenario's event rule), at least 1."""
    return max(1, int(math.ceil(sw.time_s * rate_hz - 1e-9)))


def injection_table(scn: Scenario, rate_hz: float, t_s: np.ndarray) -> np.ndarray:
    """The firmware's injection per cycle, shape ``(n, 2, 2)``: [cycle, kind (rate, actuator),
    axis (roll, pitch)], in rad/s (rate) and normalized (actuator); ``t_s`` the cycles' times [s]."""
    n = len(t_s)
    out = np.zeros((n, 2, 2))
    zero = (0.0, 0.0)
    for sw in scn.sweeps:
        table = ParamTable(sysid_specs())
        for name, v in sweep_params(sw).items():
            table.set(name, float(np.float32(v)))  # PARAM_SET carries float32, as the plant sends them
        k0 = entry_cycle(sw, rate_hz)
        if k0 >= n:
            continue
        mode = SysIdMode()
        why = mode.start(table.get, float(t_s[k0 - 1]))
        if why:
            raise ValueError(why)
        j = KIND_INDEX[sw.injection]
        i = ARRAY_ORDER.index(sw.axis)
        for k in range(k0, n):
            if mode.step(float(t_s[k]), zero, (0.0, 0.0)):
                break
            out[k, j, i] = mode.output
    return out


def planned_sweep_params(scn: Scenario, attempts: int | None = None) -> dict[str, int]:
    """Parameter -> how often the scenario's sysid events set it while armed (the verdict's
    plan): once per sweep, or ``attempts`` times (the plant's count of the datagrams it sent,
    one per sweep plus a re-send after a lost answer; each sets every SID_* parameter)."""
    if not scn.sweeps:
        return {}
    names = sweep_params(scn.sweeps[0])
    n = len(scn.sweeps) if attempts is None else max(int(attempts), len(scn.sweeps))
    return {name: n for name in names}


__all__ = ["KIND_INDEX", "entry_cycle", "injection_table", "planned_sweep_params", "sweep_params"]
