"""The firmware's DataFlash flight log (``--dataflash FILE``): what the firmware records, and when.

:mod:`.dataflash` knows the file format; this room knows the firmware: at the start every
parameter (PARM, with its default) and who the vehicle is (MSG), every control cycle ATT, RATE,
PIDR and PIDP (and SIDS / SIDD during a system-identification sweep), every STATUSTEXT sent to the ground stations as MSG (as ArduPilot logs its
``send_text``), every parameter change as PARM and every arming change as ARM. Time stamps
(``TimeUS``) are the firmware clock: simulation time in lockstep, time since start in real time.
docs/firmware.md, "DataFlash log".
"""

from __future__ import annotations

import math

from . import version
from .commander import Commander
from .control.chain import ControlChain
from .dataflash import DataFlashError, DataFlashWriter, LogFormat, cycle_records
from .interfaces import FirmwareError
from .state import SensorState

#: ARM record ``Method`` (AP_Arming::Method has no "automatic"/"SITL"; 0 is its RUDDER, so we
#: log ArduPilot's UNKNOWN = 100 for every arming, the event log names the source)
ARM_METHOD_UNKNOWN = 100


class FlightLog:
    """The firmware's ``.bin`` log. ``open`` at start, :meth:`start` when the loop starts,
    :meth:`cycle` every control cycle, :meth:`close` at exit."""

    def __init__(self, path: str, *, commander: Commander, state: SensorState, chain: ControlChain) -> None:
        try:
            self.writer = DataFlashWriter(path)
        except OSError as e:
            raise FirmwareError(f"cannot write the DataFlash log {path}: {e.strerror or e}") from None
        self.cm = commander
        self.state = state
        self.chain = chain
        self._armed = False
        self._sid_run = 0  #: the sweep whose SIDS was written
        commander.param_listeners.append(self.on_param_changed)

    def _now_us(self) -> int:
        return max(0, round(self.state.fw_time * 1e6))

    def start(self, mode: str, rate_hz: float) -> None:
        """The log's header records: who this is, every parameter."""
        w = self.writer
        cm = self.cm
        w.message(0, f"firmware_model V{version()}")
        w.message(0, "Frame: HELI (Joker 3, pitch and roll rate loops)")
        w.message(0, f"Loop: {mode} {rate_hz:g} Hz")
        for axis, c in cm.active.items():
            w.message(0, f"{axis}: {c.method} order {c.order} sha256 {c.sha256[:12]}")
        for spec, value in zip(cm.params.specs, cm.params.values, strict=True):
            w.parameter(0, spec.name, value, spec.default)

    def on_param_changed(self, name: str) -> None:
        p = self.cm.params
        self.writer.parameter(self._now_us(), name, p.get(name), p.spec(name).default)

    def message(self, text: str) -> None:
        """A STATUSTEXT sent to the ground stations."""
        self.writer.message(self._now_us(), text)

    def cycle(self) -> None:
        """The cycle's records (after the chain stepped or held)."""
        s = self.state
        ch = self.chain
        t = self._now_us()
        armed = self.cm.armed
        if armed != self._armed:
            self._armed = armed
            self.writer.write_numbers("ARM", t, 1 if armed else 0, 0, 0, ARM_METHOD_UNKNOWN)
        sat = [c is not None and c.v != c.u for c in ch.ctrls]
        cycle_records(self.writer, t, ch.att_cmd, s.att, s.yaw, ch.rate_cmd, s.rate, s.yaw_rate, ch.u, sat)
        if self.cm.sysid.active:
            self._sysid(t)

    def _sysid(self, t: int) -> None:
        """A sweep's SIDS (once, at its first cycle) and SIDD (every cycle), as ArduCopter logs
        them (``ModeSystemId::init`` / ``log_data``): Targ in SID_MAGNITUDE's unit (deg/s at the
        rate target, normalized at the mixer), gyro in deg/s, no accelerometer here (0)."""
        sid = self.cm.sysid
        m = sid.mode
        c = m.chirp
        assert c is not None
        rate = m.injection == "rate"
        if sid.runs != self._sid_run:
            self._sid_run = sid.runs
            mag = math.degrees(c.magnitude) if rate else c.magnitude
            fs = (c.f_start_hz, c.f_stop_hz, c.fade_in_s, c.dwell_s, c.record_s, c.fade_out_s)
            self.writer.write_numbers("SIDS", t, m.code, mag, *fs)
        targ = math.degrees(m.output) if rate else m.output
        g = self.state.rate  # roll, pitch [rad/s]
        gx, gy, gz = math.degrees(g[0]), math.degrees(g[1]), math.degrees(self.state.yaw_rate)
        tw = self.state.fw_time - m.t_enter
        self.writer.write_numbers("SIDD", t, tw, targ, m.freq_hz, gx, gy, gz, 0.0, 0.0, 0.0)

    def define(self, f: LogFormat) -> int:
        """A record type of another part of the firmware (e.g. SIDS/SIDD are predefined)."""
        return self.writer.define(f)

    def close(self) -> None:
        try:
            self.writer.close()
        except (OSError, DataFlashError):
            pass


__all__ = ["ARM_METHOD_UNKNOWN", "FlightLog"]
