"""Seeded sweeps flown in the batch simulator, as segments to identify (accuracy and coverage runs).

:func:`fly_sweeps` flies N seeded copies of a scenario with one ``sysid`` event in
:func:`fcsitl.campaign.sim.fly` (the SITL's flight, every MAVLink crossing mirrored, the SysID
injection computed by the firmware's own law: :mod:`fcsitl.sysid_sweep`) and cuts each flight's
sweep out as a :class:`~.readers.Segment` exactly as the tlog reader does from a SITL run: from
the cycle the firmware enters the mode to the end of its chirp, the command ``u`` and the
gyro of ``plant.csv``'s columns, the injection as logged.
"""

from __future__ import annotations

import numpy as np

from firmware_model.axes import ARRAY_ORDER
from firmware_model.control.sysid import START_DELAY_S

from ..airframe import Airframe
from ..plant.core import COLUMNS
from ..scenario import Scenario
from ..sysid_sweep import KIND_INDEX, entry_cycle, injection_table
from .readers import Segment


def fly_sweeps(af: Airframe, scn: Scenario, controllers: dict, seeds, *, chunk: int = 50) -> list[Segment]:
    """One segment per seed: the scenario's (single) sweep flown with ``controllers`` on ``af``
    (``chunk`` flights at a time: every flight is recorded in full)."""
    seeds = np.asarray(seeds, dtype=np.int64)
    out: list[Segment] = []
    for i in range(0, len(seeds), chunk):
        out += _fly(af, scn, controllers, seeds[i : i + chunk])
    return out


def _fly(af: Airframe, scn: Scenario, controllers: dict, seeds: np.ndarray, block: int = 400) -> list[Segment]:
    from ..campaign.flights import FlightBuilder
    from ..campaign.sim import fly

    if len(scn.sweeps) != 1:
        raise ValueError("the scenario must have exactly one sysid event")
    sw = scn.sweeps[0]
    rate = af.loop_rate_hz
    fb = FlightBuilder(af, scn, [], rate)
    inputs = fb.batch(np.zeros((len(seeds), 0)), seeds)
    res = fly(controllers, inputs, rate, record=range(len(seeds)), block=block)
    t = inputs.t_s
    inj = injection_table(scn, rate, t)[:, KIND_INDEX[sw.injection], ARRAY_ORDER.index(sw.axis)]
    k0 = entry_cycle(sw, rate)
    k1 = min(len(t), k0 + int(round((START_DELAY_S + sw.record_s) * rate)) + 1)
    iu, iy = COLUMNS.index(f"u_{sw.axis}"), COLUMNS.index(f"gyro_{sw.axis}")
    out = []
    for i, s in enumerate(seeds):
        rec = res.records[i]
        out.append(
            Segment(
                sw.axis,
                sw.injection,
                t[k0:k1].copy(),
                inj[k0:k1].astype(np.float32).astype(float),  # HIL_ACTUATOR_CONTROLS carries float32
                rec[k0:k1, iu].copy(),
                rec[k0:k1, iy].astype(np.float32).astype(float),  # HIL_SENSOR carries float32
                f"batch seed {int(s)}",
                0,
                "batch sweep",
                (sw.f_start_hz, sw.f_stop_hz),
            )
        )
    return out


__all__ = ["fly_sweeps"]
