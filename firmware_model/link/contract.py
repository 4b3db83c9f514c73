"""The MAVLink link contract between the plant simulator, the firmware and ground stations.

This module is the one source of truth for ports, ids, message choice, field meaning and
scaling on the links (documented in docs/mavlink.md). The plant simulator (in ``fcsitl``)
imports it; the firmware uses it. PX4 simulator-API style:

* simulator -> firmware: ``HIL_SENSOR`` (body rates in ``xgyro``/``ygyro``/``zgyro`` [rad/s],
  ``time_usec`` is simulation time) then ``HIL_STATE_QUATERNION`` (attitude quaternion
  [w, x, y, z], body rates [rad/s]) for the same ``time_usec``.
* firmware -> simulator: exactly one ``HIL_ACTUATOR_CONTROLS`` per ``HIL_SENSOR`` in lockstep:
  ``controls[0]`` roll cyclic, ``controls[1]`` pitch cyclic, normalized -1..1; ``mode`` has
  :data:`MODE_ARMED` (128) when armed; ``flags`` bit 0 (:data:`FLAG_LOCKSTEP`) in lockstep;
  ``time_usec`` echoes the sensor time it answers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from .. import axes  # noqa: E402

# --- addresses (loopback only) -------------------------------------------------------------
HOST = "127.0.0.1"
HIL_PORT = 4560  #: simulator link; the firmware listens here
GCS_PORT = 14550  #: ground-station link; the firmware sends telemetry to peers here

# --- identities ----------------------------------------------------------------------------
FIRMWARE_SYSID = 1
FIRMWARE_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
SIM_SYSID = 1  # PX4's simulator speaks for the vehicle it simulates
SIM_COMPID = 51  # arbitrary component id distinct from the autopilot's
GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER

MAV_TYPE = mavlink.MAV_TYPE_HELICOPTER
MAV_AUTOPILOT = mavlink.MAV_AUTOPILOT_GENERIC

# --- HIL_ACTUATOR_CONTROLS -----------------------------------------------------------------
CONTROL_INDEX = axes.CONTROL_INDEX  #: controls[] index per axis (defined in firmware_model.axes)
MODE_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # 128
#: HIL_ACTUATOR_CONTROLS.controls[] channels of the system-identification mode (0 outside a
#: sweep): the injected chirp [rad/s at the rate target, normalized at the mixer], its
#: instantaneous frequency [Hz] and the SID_AXIS being flown (docs/mavlink.md)
SYSID_SIGNAL_INDEX = 8
SYSID_FREQ_INDEX = 9
SYSID_AXIS_INDEX = 10
MODE_HIL = mavlink.MAV_MODE_FLAG_HIL_ENABLED  # 32
FLAG_LOCKSTEP = 1  #: flags bit 0: the firmware runs in lockstep

# --- HIL_SENSOR ----------------------------------------------------------------------------
#: fields_updated bits for the gyro (xgyro, ygyro, zgyro)
HIL_SENSOR_GYRO_BITS = (1 << 3) | (1 << 4) | (1 << 5)
#: axis -> body-rate field of HIL_SENSOR
GYRO_FIELD = {"roll": "xgyro", "pitch": "ygyro"}

#: plausibility limits for sensor inputs: anything outside is rejected and counted
MAX_RATE_RAD_S = 35.0  # ~2000 deg/s, a typical MEMS gyro full scale
MAX_ATTITUDE_RAD = math.pi


#: quaternion norm accepted from HIL_STATE_QUATERNION: | |q| - 1 | <= this, else rejected
QUAT_NORM_TOL = 0.1

# --- HIL timing ------------------------------------------------------------------------------
#: link-loss timeout (default of parameter HIL_TIMEOUT_S): no accepted HIL_SENSOR for this long
#: -> failsafe [s] (firmware clock in real time, wall clock in lockstep)
HIL_LINK_TIMEOUT_S = 0.5
#: lockstep: how long [s, wall clock] to wait for the HIL_STATE_QUATERNION matching a HIL_SENSOR
#: before answering with the last attitude
LOCKSTEP_ATTITUDE_WAIT_S = 0.02
#: value every actuator output takes when disarmed or in failsafe [normalized]
SAFE_OUTPUT = 0.0
#: range of HIL_ACTUATOR_CONTROLS.controls[]; a coefficient file's actuator limits must lie inside
CONTROL_MIN, CONTROL_MAX = -1.0, 1.0

# --- GCS link ------------------------------------------------------------------------------
HEARTBEAT_PERIOD_S = 1.0
MAX_GCS_PEERS = 16  #: learned ground-station peers kept (oldest dropped beyond this)

#: SERVO_OUTPUT_RAW scaling: servo_us = PWM_CENTER_US + PWM_HALF_RANGE_US * u (u normalized)
PWM_CENTER_US = 1500
PWM_HALF_RANGE_US = 500
#: SERVO_OUTPUT_RAW channel (servoN_raw) per axis: controls[i] -> servo{i+1}_raw
SERVO_CHANNEL = {axis: i + 1 for axis, i in CONTROL_INDEX.items()}

#: streamed GCS messages: message id -> (rate parameter name, default rate [Hz])
STREAMS = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE: ("SR_ATTITUDE", 10.0),
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: ("SR_ATT_TARGET", 10.0),
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: ("SR_SERVO_OUT", 10.0),
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: ("SR_SYS_STATUS", 1.0),
    mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: ("SR_LOOP_STATS", 1.0),
}
MAX_STREAM_HZ = 100.0

#: NAMED_VALUE_FLOAT loop statistics (name <= 10 chars -> meaning); see docs/mavlink.md
LOOP_STAT_NAMES = (
    "cycles",  # control cycles run
    "overruns",  # deadline overruns (real time) / skipped cycles (lockstep)
    "jit_p50us",  # period jitter p50 [us]
    "jit_p99us",  # period jitter p99 [us]
    "jit_maxus",  # period jitter max [us]
    "step_p99us",  # control chain cost p99 [us]
    "rej_sens",  # rejected sensor messages
    "comm_err",  # dropped input (bad data + unknown id + foreign target)
    "bad_data",  # garbage / bad CRC / truncated
    "unknown_id",  # unknown message ids
    "foreign",  # messages addressed to another system
    "failsafes",  # link-loss failsafes entered
)

# --- SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK) --------------------------
IGNORE_ROLL_RATE = 1
IGNORE_PITCH_RATE = 2
IGNORE_YAW_RATE = 4
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128

# --- COMMAND_LONG ----------------------------------------------------------------------------
ARM_FORCE_MAGIC = 21196  #: COMPONENT_ARM_DISARM param2 that forces arming/disarming


def parse_address(text: str, default_port: int | None = None) -> tuple[str, int]:
    """``"HOST:PORT"``, ``"PORT"`` or ``"udpin:HOST:PORT"`` -> ``(host, port)``.

    Raises
    ------
    ValueError
        With a message saying what form is expected.
    """
    s = text.strip()
    for prefix in ("udpin:", "udpout:", "udp:"):
        if s.startswith(prefix):
            s = s[len(prefix) :]
    host, sep, port = s.rpartition(":")
    if not sep:
        host, port = HOST, s
    try:
        p = int(port)
    except ValueError:
        if default_port is None:
            raise ValueError(f"address {text!r} must look like HOST:PORT, e.g. {HOST}:{HIL_PORT}") from None
        host, p = s, default_port
    if not 0 <= p <= 65535:
        raise ValueError(f"port in {text!r} must be 0..65535")
    return (host or HOST), p


def connection(address: str, *, source_system: int, source_component: int, **kw: Any) -> Any:
    """Open a pymavlink connection (``udpin:HOST:PORT`` / ``udpout:HOST:PORT``) with robust parsing.

    Returns a ``pymavlink.mavutil`` connection (pymavlink ships no type stubs, hence ``Any``).
    """
    from pymavlink import mavutil

    return mavutil.mavlink_connection(
        address,
        source_system=source_system,
        source_component=source_component,
        dialect="common",
        robust_parsing=True,
        **kw,
    )


def __getattr__(name: str) -> Any:
    """``contract.mavutil``: imported when first asked for. The firmware, the plant and the
    orchestrator speak through the dialect module (:data:`mavlink`) alone; ``pymavlink.mavutil``
    (its connection classes, and two more dialect modules it loads) cost every process about
    20 ms of start-up for nothing."""
    if name == "mavutil":
        from pymavlink import mavutil

        return mavutil
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def quaternion_from_euler(roll: float, pitch: float, yaw: float = 0.0) -> list[float]:
    """[w, x, y, z] for ZYX Euler angles [rad]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def euler_from_quaternion(q: Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] from [w, x, y, z]."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


#: the contract, and the pymavlink dialect module it is written in (``contract.mavlink``)
__all__ = [
    "ARM_FORCE_MAGIC",
    "CONTROL_INDEX",
    "SYSID_AXIS_INDEX",
    "SYSID_FREQ_INDEX",
    "SYSID_SIGNAL_INDEX",
    "CONTROL_MAX",
    "CONTROL_MIN",
    "FIRMWARE_COMPID",
    "FIRMWARE_SYSID",
    "FLAG_LOCKSTEP",
    "GCS_COMPID",
    "GCS_PORT",
    "GCS_SYSID",
    "GYRO_FIELD",
    "HEARTBEAT_PERIOD_S",
    "HIL_LINK_TIMEOUT_S",
    "HIL_PORT",
    "HIL_SENSOR_GYRO_BITS",
    "HOST",
    "IGNORE_ATTITUDE",
    "IGNORE_PITCH_RATE",
    "IGNORE_ROLL_RATE",
    "IGNORE_THRUST",
    "IGNORE_YAW_RATE",
    "LOCKSTEP_ATTITUDE_WAIT_S",
    "LOOP_STAT_NAMES",
    "MAV_AUTOPILOT",
    "MAV_TYPE",
    "MAX_ATTITUDE_RAD",
    "MAX_GCS_PEERS",
    "MAX_RATE_RAD_S",
    "MAX_STREAM_HZ",
    "MODE_ARMED",
    "MODE_HIL",
    "PWM_CENTER_US",
    "PWM_HALF_RANGE_US",
    "QUAT_NORM_TOL",
    "SAFE_OUTPUT",
    "SERVO_CHANNEL",
    "SIM_COMPID",
    "SIM_SYSID",
    "STREAMS",
    "connection",
    "euler_from_quaternion",
    "parse_address",
    "quaternion_from_euler",
    "mavlink",
]
