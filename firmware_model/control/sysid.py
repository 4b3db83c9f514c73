"""The system-identification mode: which axis, where the chirp goes in, when it ends. Pure.

After ArduPilot's SystemId flight mode (``ArduCopter/mode_systemid.cpp``): the mode is entered
with the ``SID_*`` parameters of the moment, waits :data:`START_DELAY_S` (ArduPilot's
``SYSTEM_ID_DELAY``), then adds the chirp (:mod:`firmware_model.control.chirp`) either to the
rate target of one axis (``SID_AXIS`` 7 roll, 8 pitch; ``SID_MAGNITUDE`` in deg/s as in
ArduPilot) or to its actuator command at the mixer input (10 roll, 11 pitch; ``SID_MAGNITUDE``
normalized), with the rate loop closed. It ends by itself after
``START_DELAY_S + T_in + T_c + T_rec + T_out`` (ArduPilot's bound), and is aborted when the
attitude or the rate of any axis passes ``SID_ABORT_ATT`` / ``SID_ABORT_RATE`` (ArduPilot
aborts on its lean-angle limit), on disarm and in any failsafe (the commander's part).

ArduPilot's other axes (1-6 attitude input, 9/12 yaw, 13 throttle) are valid parameter values
but this two-axis firmware refuses to start them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from ..axes import ARRAY_ORDER
from .chirp import Chirp, sample

#: ArduPilot's wait between entering the mode and the start of the chirp [s] (``SYSTEM_ID_DELAY``)
START_DELAY_S = 1.0
#: ArduCopter's custom mode number of SYSTEMID (MAV_CMD_DO_SET_MODE param2, HEARTBEAT custom_mode)
CUSTOM_MODE = 25
#: SID_AXIS values this firmware flies: code -> (axis, injection)
AXES = {7: ("roll", "rate"), 8: ("pitch", "rate"), 10: ("roll", "actuator"), 11: ("pitch", "actuator")}
#: (axis, injection) -> SID_AXIS code
CODES = {v: k for k, v in AXES.items()}
INJECTIONS = ("rate", "actuator")


class SysIdMode:
    """The mode's state; :meth:`start`, :meth:`step` once per flown cycle, :meth:`stop`.

    Attributes
    ----------
    active : bool
        The mode is on (from :meth:`start` until it ends or is stopped).
    code : int
        The SID_AXIS being flown (0 when inactive).
    index : int
        The axis's array index (:data:`firmware_model.axes.ARRAY_ORDER`), -1 when inactive.
    injection : str
        ``"rate"`` or ``"actuator"``.
    output : float
        This cycle's injected signal [rad/s at the rate target, normalized at the mixer].
    freq_hz : float
        This cycle's instantaneous chirp frequency [Hz] (0 while waiting for the start).
    """

    def __init__(self) -> None:
        self.active = False
        self.code = 0
        self.index = -1
        self.injection = ""
        self.chirp: Chirp | None = None
        self.t_enter = 0.0
        self.end_s = 0.0
        self.output = 0.0
        self.freq_hz = 0.0
        self.att_limit = math.inf
        self.rate_limit = math.inf

    def start(self, get: Callable[[str], float], now: float) -> str:
        """Enter the mode at firmware time ``now`` [s] with the parameters ``get(name)``.

        Returns ``""`` when started, else the reason it was refused (one line).
        """
        code = int(get("SID_AXIS"))
        if code == 0:
            return "No axis selected, SID_AXIS = 0"
        if code not in AXES:
            return f"SID_AXIS = {code} not supported by this firmware (7, 8 rate; 10, 11 mixer)"
        axis, injection = AXES[code]
        mag = get("SID_MAGNITUDE")
        if injection == "rate":
            mag = math.radians(mag)  # ArduPilot's deg/s at the user-facing edge; rad/s inside
        elif mag > 1.0:
            return f"SID_MAGNITUDE = {mag:g} is more than the actuator range (0-1 at the mixer)"
        c = Chirp.ardupilot(
            mag,
            get("SID_F_START_HZ"),
            get("SID_F_STOP_HZ"),
            get("SID_T_FADE_IN"),
            get("SID_T_REC"),
            get("SID_T_FADE_OUT"),
        )
        why = c.problem()
        if why:
            return f"SystemID parameter error: {why}"
        self.active = True
        self.code = code
        self.index = ARRAY_ORDER.index(axis)
        self.injection = injection
        self.chirp = c
        self.t_enter = now
        self.end_s = START_DELAY_S + c.fade_in_s + c.dwell_s + c.record_s + c.fade_out_s
        self.att_limit = get("SID_ABORT_ATT")
        self.rate_limit = get("SID_ABORT_RATE")
        self.output = 0.0
        self.freq_hz = 0.0
        return ""

    def stop(self) -> None:
        """Leave the mode (no injection from the next cycle on)."""
        self.active = False
        self.code = 0
        self.index = -1
        self.output = 0.0
        self.freq_hz = 0.0

    def step(self, now: float, att: Sequence[float], rate: Sequence[float]) -> str:
        """This cycle's injection at firmware time ``now`` [s]; ``att``, ``rate`` (roll, pitch)
        are the measured attitude [rad] and rates [rad/s].

        Returns ``""`` while the mode goes on, else why it ended (``"finished"``, or the limit
        passed); the mode is then stopped and :attr:`output` is 0.
        """
        for i in range(2):
            if abs(att[i]) > self.att_limit:
                self.stop()
                return f"attitude {math.degrees(att[i]):.1f} deg beyond SID_ABORT_ATT"
            if abs(rate[i]) > self.rate_limit:
                self.stop()
                return f"rate {rate[i]:.2f} rad/s beyond SID_ABORT_RATE"
        t = now - self.t_enter
        if t > self.end_s:
            self.stop()
            return "finished"
        assert self.chirp is not None
        tw = t - START_DELAY_S
        out, w = sample(tw, self.chirp)
        self.output = out
        self.freq_hz = w / (2.0 * math.pi) if tw > 0.0 else 0.0
        return ""


__all__ = ["AXES", "CODES", "CUSTOM_MODE", "INJECTIONS", "START_DELAY_S", "SysIdMode"]
