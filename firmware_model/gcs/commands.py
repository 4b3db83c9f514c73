"""COMMAND_LONG / COMMAND_INT: each command answered by exactly one COMMAND_ACK.

Supported: arm/disarm (the commander decides), SET/GET_MESSAGE_INTERVAL (the ``SR_*``
stream parameters), REQUEST_MESSAGE and REQUEST_AUTOPILOT_CAPABILITIES (telemetry),
PREFLIGHT_STORAGE (the commander's parameter file) and DO_SET_MODE (the SysID mode, entered
with ArduCopter's custom mode 25 and left with any other). Anything else is
``MAV_RESULT_UNSUPPORTED``; malformed parameters (NaN, Inf, a fraction where a whole number belongs) are DENIED. A
requested message follows its ACK.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..commander import Commander
from ..control import sysid
from ..interfaces import Addr, EventLog, MavMessage, SendMessage
from ..link import contract
from .telemetry import Telemetry

mavlink = contract.mavlink


def whole(x: float) -> int:
    """A command parameter that must be a whole number, or -1 when it is not (NaN, Inf, 2.5)."""
    try:
        f = float(x)
    except (TypeError, ValueError):
        return -1
    if not math.isfinite(f) or f != int(f):
        return -1
    return int(f)


class CommandHandler:
    """Executes ground-station commands and acknowledges them.

    Parameters
    ----------
    mav : pymavlink MAVLink
        Message factory.
    send : SendMessage
        Sends a message to one peer or all.
    commander : Commander
        Arming, parameters and their storage.
    telemetry : Telemetry
        Requested messages and the stream rates.
    log : EventLog
        Event lines (``command`` for every refused command, ``message_interval``).
    """

    def __init__(
        self, *, mav: MavMessage, send: SendMessage, commander: Commander, telemetry: Telemetry, log: EventLog
    ) -> None:
        self.mav = mav
        self.send = send
        self.commander = commander
        self.telemetry = telemetry
        self.log = log

    def on_command(self, cmd: int, p: Sequence[float], m: MavMessage, addr: Addr) -> None:
        """Execute command ``cmd`` with parameters ``p`` (param1..7) from ``m``; ACK to ``addr``."""
        cm = self.commander
        result = int(mavlink.MAV_RESULT_UNSUPPORTED)
        after: int | MavMessage | None = None  # a message id to send after the ACK, or a message
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                result = cm.arm("gcs")
            elif p[0] == 0.0:
                result = cm.disarm("gcs")
            else:
                result = int(mavlink.MAV_RESULT_DENIED)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(whole(p[0]), p[1])
        elif cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = whole(p[0])
            if mid in contract.STREAMS:
                hz = self.telemetry.stream_hz(mid)
                iv = -1 if hz == 0 else int(round(1e6 / hz))
                result = int(mavlink.MAV_RESULT_ACCEPTED)
                after = self.mav.message_interval_encode(mid, iv)
            elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                result = int(mavlink.MAV_RESULT_ACCEPTED)
                after = self.mav.message_interval_encode(mid, int(contract.HEARTBEAT_PERIOD_S * 1e6))
            else:
                result = int(mavlink.MAV_RESULT_DENIED)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = whole(p[0])
            if mid in self.telemetry.requestable():
                result = int(mavlink.MAV_RESULT_ACCEPTED)
                after = mid
            else:
                result = int(mavlink.MAV_RESULT_DENIED)
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = int(mavlink.MAV_RESULT_ACCEPTED)
            after = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        elif cmd == mavlink.MAV_CMD_PREFLIGHT_STORAGE:
            result = cm.storage(whole(p[0]))
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(whole(p[0]), whole(p[1]))
        ack = self.mav.command_ack_encode(cmd, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())
        self.send(ack, addr)
        if isinstance(after, int):
            self.telemetry.send_message(after, addr)
        elif after is not None:
            self.send(after, addr)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            self.log("command", cmd=cmd, result=result)

    def _set_mode(self, base_mode: int, custom_mode: int) -> int:
        """MAV_CMD_DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: custom mode 25
        (ArduCopter's SYSTEMID) enters the system-identification mode, any other custom mode
        leaves it (the flight goes on in FLT_MODE)."""
        if base_mode < 0 or not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or custom_mode < 0:
            return int(mavlink.MAV_RESULT_DENIED)
        cm = self.commander
        if custom_mode == sysid.CUSTOM_MODE:
            if cm.sysid.active:
                return int(mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
            return cm.sysid.enter(cm.state.fw_time, cm.flying(cm.state.have_rate))
        cm.sysid.leave("mode change")
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _set_interval(self, mid: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 off, 0 default rate, > 0 the interval [µs]."""
        if mid not in contract.STREAMS:
            return int(mavlink.MAV_RESULT_DENIED)
        name, default_hz = contract.STREAMS[mid]
        if interval_us == -1:
            hz = 0.0
        elif interval_us == 0:
            hz = default_hz
        elif interval_us > 0 and math.isfinite(interval_us):
            hz = 1e6 / interval_us
        else:
            return int(mavlink.MAV_RESULT_DENIED)
        ok, _ = self.commander.set_param(name, hz)
        if not ok:
            return int(mavlink.MAV_RESULT_DENIED)
        self.log("message_interval", msg=mid, rate_hz=f"{hz:g}")
        return int(mavlink.MAV_RESULT_ACCEPTED)


__all__ = ["CommandHandler", "whole"]
