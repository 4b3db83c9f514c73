"""Telemetry: the messages the firmware tells ground stations, and the stream schedule.

Encoders for HEARTBEAT, SYS_STATUS, ATTITUDE, ATTITUDE_TARGET, SERVO_OUTPUT_RAW, the
NAMED_VALUE_FLOAT loop statistics and AUTOPILOT_VERSION, built from the rooms' state (the
commander, the control chain, the shared sensor record, the loop counters, the decoders)
without changing any of it; the streams (``SR_*`` parameters, docs/mavlink.md) are scheduled
on the wall clock. Messages go out through the ``send`` callable.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from .. import version_triple
from ..axes import ARRAY_ORDER
from ..commander import Commander
from ..control import sysid
from ..control.chain import MODE_ATTITUDE
from ..interfaces import Addr, MavMessage, SendMessage
from ..link import contract
from ..link.mavio import Decoder
from ..state import SensorState
from ..stats import LoopCounters, loop_stats

mavlink = contract.mavlink

#: a stream that is off is looked at again after this long [s]
STREAM_OFF_RECHECK_S = 0.5


def statustext(mav: MavMessage, severity: int, text: str) -> MavMessage:
    """A STATUSTEXT (``MAV_SEVERITY_*``; the text cut to MAVLink's 50 characters)."""
    return mav.statustext_encode(severity, text[:50].encode())


class Telemetry:
    """Message encoders and the stream schedule of the ground-station link.

    Parameters
    ----------
    mav : pymavlink MAVLink
        Message factory of the link's encoder.
    send : SendMessage
        Sends a message to one peer or all.
    commander : Commander
        Arming, failsafes, setpoint, parameters, control chain.
    state : SensorState
        The latest accepted sensors and the firmware clock.
    counters : LoopCounters
        The loop's counters (cycles, jitter, step cost, ...).
    decoders : sequence of Decoder
        Both links' decoders (dropped-input counts).
    """

    def __init__(
        self,
        *,
        mav: MavMessage,
        send: SendMessage,
        commander: Commander,
        state: SensorState,
        counters: LoopCounters,
        decoders: Sequence[Decoder],
    ) -> None:
        self.mav = mav
        self.send = send
        self.commander = commander
        self.state = state
        self.counters = counters
        self.decoders = tuple(decoders)
        self.next_heartbeat = 0.0  #: [s, monotonic]
        self.stream_due = {mid: 0.0 for mid in contract.STREAMS}  #: message id -> due [s, monotonic]
        commander.param_listeners.append(self.on_param_changed)

    # ------------------------------------------------------------------ schedule
    def on_param_changed(self, name: str) -> None:
        """A stream rate changed: every stream is due now (then at its new rate)."""
        if name.startswith("SR_"):
            self.reset_streams()

    def reset_streams(self) -> None:
        self.stream_due = {mid: 0.0 for mid in contract.STREAMS}

    def stream_hz(self, mid: int) -> float:
        """The rate [Hz] of stream ``mid`` (a key of ``contract.STREAMS``); 0 is off."""
        return self.commander.params.get(contract.STREAMS[mid][0])

    def service(self, now: float) -> None:
        """Heartbeat and every due stream at ``now`` [s, monotonic], to all peers."""
        if now >= self.next_heartbeat:
            self.next_heartbeat = now + contract.HEARTBEAT_PERIOD_S
            self.send(self.heartbeat(), None)
        for mid, due in self.stream_due.items():
            if now >= due:
                hz = self.stream_hz(mid)
                if hz <= 0:
                    self.stream_due[mid] = now + STREAM_OFF_RECHECK_S
                    continue
                iv = 1.0 / hz
                # keep the average rate; after a long stall restart instead of bursting
                self.stream_due[mid] = due + iv if now - due < iv else now + iv
                self.send_message(mid, None)

    def next_due(self) -> float:
        """When [s, monotonic] the next heartbeat or stream is due."""
        return min(self.next_heartbeat, min(self.stream_due.values()))

    # ------------------------------------------------------------------ on request
    def requestable(self) -> dict[int, Callable[[], MavMessage] | None]:
        """Message id -> encoder of what MAV_CMD_REQUEST_MESSAGE may ask for (NAMED_VALUE_FLOAT:
        all loop statistics, :meth:`send_loop_stats`)."""
        return {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: self.attitude_target,
            mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output,
            mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: None,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }

    def send_message(self, mid: int, addr: Addr | None) -> None:
        """Send message ``mid`` (a key of :meth:`requestable`) to ``addr`` or all peers."""
        if mid == mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            self.send_loop_stats(addr)
            return
        encode = self.requestable()[mid]
        assert encode is not None
        self.send(encode(), addr)

    # ------------------------------------------------------------------ encoders
    def _time_boot_ms(self) -> int:
        return int(self.state.fw_time * 1000.0) & 0xFFFFFFFF

    def system_status(self) -> int:
        """MAV_STATE: CRITICAL in any failsafe, ACTIVE armed, else STANDBY."""
        cm = self.commander
        if cm.link.failsafe or cm.servo_failsafe:
            return int(mavlink.MAV_STATE_CRITICAL)
        if cm.armed:
            return int(mavlink.MAV_STATE_ACTIVE)
        return int(mavlink.MAV_STATE_STANDBY)

    def custom_mode(self) -> int:
        """HEARTBEAT custom_mode: FLT_MODE, or ArduCopter's SYSTEMID (25) while a sweep is on."""
        cm = self.commander
        return sysid.CUSTOM_MODE if cm.sysid.active else int(cm.params.get("FLT_MODE"))

    def heartbeat(self) -> MavMessage:
        cm = self.commander
        # CUSTOM_MODE_ENABLED: custom_mode carries the mode (FLT_MODE), as ArduPilot and PX4 set it
        base = contract.MODE_HIL | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (contract.MODE_ARMED if cm.armed else 0)
        if cm.sp.mode == MODE_ATTITUDE:
            base |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        return self.mav.heartbeat_encode(
            contract.MAV_TYPE, contract.MAV_AUTOPILOT, base, self.custom_mode(), self.system_status(), 3
        )

    def sys_status(self) -> MavMessage:
        cm = self.commander
        gyro = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
        ctl = mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        # PREARM_CHECK: present and enabled always, healthy while an arm command would be accepted
        # (a healthy plant link and a controller), as ArduPilot and PX4 report their arming checks
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        have_ctl = any(c is not None for c in cm.chain.ctrls)
        present = gyro | ctl | prearm
        health = (gyro if cm.link.healthy else 0) | (ctl if have_ctl else 0)
        health |= prearm if cm.link.healthy and have_ctl else 0
        enabled = gyro | prearm | (ctl if cm.armed else 0)
        load = min(1000, int(round(self.counters.step_avg * 1e-6 / cm.period * 1000)))

        def c16(n: int) -> int:
            return min(int(n), 0xFFFF)

        decs = self.decoders
        return self.mav.sys_status_encode(
            present,
            enabled,
            health,
            load,
            0xFFFF,
            -1,
            -1,
            0,
            c16(sum(d.errors for d in decs)),
            c16(sum(d.bad_data for d in decs)),
            c16(sum(d.unknown_id for d in decs)),
            c16(sum(d.foreign_target for d in decs)),
            c16(self.counters.rejected_sensors),
            0,
            0,
            0,
        )

    def attitude(self) -> MavMessage:
        s = self.state
        return self.mav.attitude_encode(
            self._time_boot_ms(), s.att[0], s.att[1], s.yaw, s.rate[0], s.rate[1], s.yaw_rate
        )

    def attitude_target(self) -> MavMessage:
        sp = self.commander.sp
        chain = self.commander.chain
        ac, rc = chain.att_cmd, chain.rate_cmd
        q = contract.quaternion_from_euler(float(ac[0]), float(ac[1]), 0.0)
        return self.mav.attitude_target_encode(
            self._time_boot_ms(), sp.type_mask, q, float(rc[0]), float(rc[1]), sp.yaw_rate, sp.thrust
        )

    def servo_output(self) -> MavMessage:
        ch = [0] * 16
        u = self.commander.chain.u
        for i, axis in enumerate(ARRAY_ORDER):
            v = max(-1.0, min(1.0, float(u[i])))
            ch[contract.SERVO_CHANNEL[axis] - 1] = int(round(contract.PWM_CENTER_US + contract.PWM_HALF_RANGE_US * v))
        return self.mav.servo_output_raw_encode(int(self.state.fw_time * 1e6) & 0xFFFFFFFF, 0, *ch)

    def autopilot_version(self) -> MavMessage:
        major, minor, patch = version_triple()
        caps = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        return self.mav.autopilot_version_encode(
            caps, (major << 24) | (minor << 16) | (patch << 8), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
        )

    def loop_stats(self) -> dict[str, float]:
        """The NAMED_VALUE_FLOAT values (``contract.LOOP_STAT_NAMES``)."""
        return loop_stats(self.counters, self.decoders, self.commander.link.failsafes)

    def send_loop_stats(self, addr: Addr | None) -> None:
        st = self.loop_stats()
        tb = self._time_boot_ms()
        for name in contract.LOOP_STAT_NAMES:
            self.send(self.mav.named_value_float_encode(tb, name.encode(), float(st[name])), addr)


__all__ = ["STREAM_OFF_RECHECK_S", "Telemetry", "statustext"]
