"""The SysID flight mode in the firmware: entering, leaving, aborting, the chirp into the chain.

The law (chirp, axis codes, limits) is :mod:`firmware_model.control.sysid`; this room wires it:
it is handed the control chain, the parameter getter, the event ``log`` and ``notify``
(STATUSTEXT) and is called by the commander (disarm), the command handler
(``MAV_CMD_DO_SET_MODE``) and the runtime's cycle. No sockets, no clocks of its own (the
firmware clock is passed in).

Messages are ArduPilot's where it has one ("SystemID Starting: axis=8", "SystemID Finished",
"SystemID Stopped: ...").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from .control.chain import ControlChain
from .control.sysid import SysIdMode
from .interfaces import EventLog, Notify
from .link import contract

mavlink = contract.mavlink


class SysIdControl:
    """The mode as the rest of the firmware sees it.

    Parameters
    ----------
    chain : ControlChain
        Where the injection goes (``inject_rate`` / ``inject_u``).
    get : callable
        ``get(name)`` -> a parameter's value (the commander's table).
    log : EventLog
        Event lines ``sysid_start``, ``sysid_stop``, ``sysid_refused``.
    notify : Notify
        STATUSTEXT to the ground stations.
    """

    def __init__(self, chain: ControlChain, get: Callable[[str], float], log: EventLog, notify: Notify) -> None:
        self.chain = chain
        self.get = get
        self.log = log
        self.notify = notify
        self.mode = SysIdMode()
        self.runs = 0  #: sweeps started
        self.last_stop = ""  #: why the last sweep ended

    @property
    def active(self) -> bool:
        return self.mode.active

    def enter(self, now: float, flying: bool) -> int:
        """Enter the mode at firmware time ``now`` [s]; needs a flying vehicle. Returns MAV_RESULT."""
        if not flying:
            why = "not flying (arm first)"
        else:
            why = self.mode.start(self.get, now)
        if why:
            self.log("sysid_refused", reason=why.replace(" ", "_"))
            self.notify(mavlink.MAV_SEVERITY_WARNING, f"SystemID refused: {why}"[:50])
            return int(mavlink.MAV_RESULT_DENIED)
        self.runs += 1
        m = self.mode
        self.log("sysid_start", axis=m.code, injection=m.injection, t_s=f"{now:.6f}")
        self.notify(mavlink.MAV_SEVERITY_INFO, f"SystemID Starting: axis={m.code}")
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def leave(self, reason: str) -> None:
        """Leave the mode (a no-op when it is off), saying why."""
        if not self.mode.active:
            return
        self.mode.stop()
        self._ended(reason)

    def _ended(self, reason: str) -> None:
        self._zero()
        self.last_stop = reason
        self.log("sysid_stop", reason=reason.replace(" ", "_"))
        text = "SystemID Finished" if reason == "finished" else f"SystemID Stopped: {reason}"
        self.notify(mavlink.MAV_SEVERITY_INFO, text[:50])

    def cycle(self, now: float, att: Sequence[float], rate: Sequence[float]) -> None:
        """A flown cycle: this cycle's chirp into the chain, or the end of the sweep."""
        m = self.mode
        why = m.step(now, att, rate)
        if why:  # the law stopped itself
            self._ended(why)
            return
        self._zero()
        if m.injection == "rate":
            self.chain.inject_rate[m.index] = m.output
        else:
            self.chain.inject_u[m.index] = m.output

    def _zero(self) -> None:
        c = self.chain
        c.inject_rate[0] = c.inject_rate[1] = 0.0
        c.inject_u[0] = c.inject_u[1] = 0.0


__all__ = ["SysIdControl"]
