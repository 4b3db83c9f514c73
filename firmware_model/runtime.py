"""The firmware process shell: the two sockets, the two loops and the lockstep hot path.

Everything else lives in its own room and is handed what it needs (docs/firmware.md, module
structure):

* :mod:`.commander` - arming, failsafes, setpoint source, active controllers, parameters;
* :mod:`.gcs` - the ground-station port: commands, parameter protocol, telemetry, streams;
* :mod:`.link.can_link` - the CAN actuator bus (only with ``--actuator-bus can``);
* :mod:`.stats` - counters, the telemetry statistics and the run report;
* :mod:`.control` - the pure control chain the commander builds and this shell steps.

This module binds the UDP sockets (plant link, GCS link), runs the lockstep or the real-time
loop, and owns the hot path of one lockstep cycle: HIL datagram -> plausibility checks ->
control chain -> HIL_ACTUATOR_CONTROLS (:meth:`Firmware.on_hil_datagram`). See
docs/mavlink.md for the messages.
"""

from __future__ import annotations

import errno
import gc
import hashlib
import json
import math
import os
import select
import socket
import struct
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .axes import ARRAY_ORDER
from .coeffs import Coefficients
from .commander import Commander, load_coefficients
from .config import Config
from .control.chain import MODE_ATTITUDE, MODE_RATE, ControlChain
from .gcs.link import MAX_DATAGRAMS_PER_WAKE as GCS_DATAGRAMS_PER_WAKE
from .gcs.link import GcsLink
from .gcs.service import ITEM_BUDGET, GcsService
from .gcs.telemetry import statustext
from .health import LinkMonitor, attitude_ok, gyro_ok, quaternion_ok
from .interfaces import Addr, FirmwareError, MavMessage
from .link import contract, fastpath, signing
from .link.can_options import BusConfig
from .link.mavio import Decoder
from .params import ParamTable
from .rtsched import RealtimeScheduling, phase_step
from .state import SensorState
from .stats import LoopCounters, comm_counts, lockstep_due, next_deadline, run_report

if TYPE_CHECKING:
    from .flightlog import FlightLog
    from .link.can_link import CanLink

mavlink = contract.mavlink

MAX_DATAGRAMS_PER_WAKE = 256  #: plant-link datagrams handled per wake-up
#: GCS socket receive buffer asked for [bytes] (the kernel caps it at net.core.rmem_max)
GCS_RCVBUF = 1 << 20
#: Linux SO_RXQ_OVFL: each datagram carries the socket's count of datagrams dropped for a full buffer
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)
_U32 = struct.Struct("=I")
_SENSOR_ID = fastpath.SENSOR_ID
_FAST_NAMES = {fastpath.SENSOR_ID: fastpath.HIL_SENSOR.name, fastpath.STATE_ID: fastpath.HIL_STATE_QUATERNION.name}
assert ARRAY_ORDER == tuple(sorted(contract.CONTROL_INDEX, key=contract.CONTROL_INDEX.__getitem__))


class Firmware:
    """One firmware instance. Construct, :meth:`open`, :meth:`run`, :meth:`close`.

    Parameters
    ----------
    cfg : Config
        What to load and where to listen.
    log : callable
        ``log(line: str)`` for event lines (the CLI writes and flushes them).

    Raises
    ------
    FirmwareError
        A bad coefficient file, rate, scenario or parameter file (from the commander).
    """

    def __init__(self, cfg: Config, log: Callable[[str], None] = print) -> None:
        self.cfg = cfg
        self._log = log
        self.wall0 = time.monotonic()
        self.run_t0 = self.wall0  # set again when run() starts
        self.stop_reason: str | None = None
        self.hil_sock: socket.socket | None = None
        self.gcs_sock: socket.socket | None = None
        self._rxq_ovfl = False  #: the GCS socket reports kernel drops (SO_RXQ_OVFL, Linux)
        self.state = SensorState()
        key = cfg.signing_key
        # the GCS link before the commander: it may tell the ground stations something at once
        self.gcs_link = GcsLink(
            self._gcs_sendto,
            self.log,
            cfg.gcs_peers,
            key=key,
            allow_unsigned=signing.READ_ONLY_IDS if (key is not None and cfg.allow_unsigned_readonly) else (),
        )
        self.commander = cm = Commander(
            cfg.coeff_files,
            state=self.state,
            rate_hz=cfg.rate_hz,
            mode=int(cfg.mode),
            scenario=cfg.scenario,
            anti_windup=cfg.anti_windup,
            auto_arm=cfg.auto_arm,
            params_file=cfg.params_file,
            log=self.log,
            notify=self.statustext,
        )
        self.chain: ControlChain = cm.chain
        self.params: ParamTable = cm.params
        self.link: LinkMonitor = cm.link
        self.rate_hz = cm.rate_hz
        self.period = cm.period
        self._period_us = self.period * 1e6
        self.counters = LoopCounters(self._period_us)
        # ---- plant link: the lockstep hot path
        self.hil_dec = Decoder(key=key)  # no unsigned exceptions on the plant link
        self.hil_framer = fastpath.ActuatorFramer()  #: HIL_ACTUATOR_CONTROLS, pre-framed (seq kept here)
        if key is not None:
            self.hil_framer.enable_signing(hashlib.sha256(key), signing.now_timestamp, signing.HIL_LINK_ID)
        #: decode the simulator's HIL_SENSOR / HIL_STATE_QUATERNION datagrams without pymavlink
        #: (fastpath.hil_frames; anything else still goes through pymavlink). False: always pymavlink.
        self.fast_hil = True
        #: where actuator outputs go: the plant. Fixed by ``--hil-peer`` or by the first accepted
        #: HIL_SENSOR (the handshake); datagrams from any other address are dropped and counted
        self.hil_peer: Addr | None = cfg.hil_peer
        self.pending: tuple[int, bool, float] | None = None  # lockstep: (time_usec, valid, wall_rx)
        self.sensor_rx = -math.inf  #: real time: arrival of the newest HIL_SENSOR [s, monotonic]
        self.sched = RealtimeScheduling()  #: real time: SCHED_FIFO (cfg.rt_priority) and its guard
        self.phase_locked = False  #: real time: the deadline grid follows the sensor samples
        self.due_us = math.nan
        self._ctl_buf = [0.0] * 16
        self.can: CanLink | None = None  #: the CAN actuator bus when cfg.can_bus is set (opened in open())
        self.flight_log: FlightLog | None = None  #: the DataFlash log when cfg.dataflash is set (open())
        # ---- ground stations
        self.gcs = GcsService(
            link=self.gcs_link,
            send=self._send_to_gcs,
            commander=cm,
            state=self.state,
            counters=self.counters,
            hil_decoder=self.hil_dec,
            log=self.log,
            notify=self.statustext,
        )
        self.decoders = (self.hil_dec, self.gcs_link.decoder)

    # ------------------------------------------------------------------ logging / GCS output
    def log(self, event: str, /, **kv: object) -> None:
        """One event line: ``fw <seconds since start> <event> key=value ...``."""
        t = time.monotonic() - self.wall0
        extra = " ".join(f"{k}={v}" for k, v in kv.items())
        self._log(f"fw {t:9.3f} {event}" + (f" {extra}" if extra else ""))

    def send_gcs(self, msg: MavMessage, addr: Addr | None = None) -> None:
        """Send to one GCS peer, or to every known peer when ``addr`` is None.

        Every message for the ground stations passes here (the rooms' ``send`` callable).
        """
        if self.gcs_sock is None:
            return
        self.gcs_link.send(msg, addr)

    def _send_to_gcs(self, msg: MavMessage, addr: Addr | None) -> None:
        self.send_gcs(msg, addr)

    def statustext(self, severity: int, text: str) -> None:
        """A STATUSTEXT to every ground station (the rooms' ``notify`` callable), and to the log."""
        self.send_gcs(statustext(self.gcs_link.mav, severity, text))
        if self.flight_log is not None:
            self.flight_log.message(text)

    # ------------------------------------------------------------------ sockets
    def _bind(self, addr: Addr, flag: str) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(addr)
        except OSError as e:
            s.close()
            if e.errno == errno.EADDRINUSE:
                raise FirmwareError(
                    f"UDP {addr[0]}:{addr[1]} is already in use; choose another port with {flag} HOST:PORT"
                ) from None
            raise FirmwareError(f"cannot bind UDP {addr[0]}:{addr[1]} ({flag}): {e.strerror or e}") from None
        s.setblocking(False)
        return s

    def open(self) -> None:
        """Bind both sockets and open the CAN bus if configured; raises FirmwareError.

        A link on a non-loopback address needs a signing key (:func:`.link.signing.check_bind`).
        """
        (hh, hp), (gh, gp) = self.cfg.hil, self.cfg.gcs
        signing.check_bind((hh, int(hp)), "--hil", self.cfg.signing_key)
        signing.check_bind((gh, int(gp)), "--gcs", self.cfg.signing_key)
        self.hil_sock = self._bind((hh, int(hp)), "--hil")
        try:
            self.gcs_sock = self._bind((gh, int(gp)), "--gcs")
            self._gcs_socket_options(self.gcs_sock)
            if self.cfg.can_bus is not None:
                self._open_can(self.cfg.can_bus)
            if self.cfg.dataflash is not None:
                from .flightlog import FlightLog

                self.flight_log = FlightLog(
                    self.cfg.dataflash, commander=self.commander, state=self.state, chain=self.chain
                )
        except FirmwareError:
            self.close()
            raise

    def _gcs_socket_options(self, s: socket.socket) -> None:
        """A large receive buffer, and the kernel's drop count on every datagram (Linux)."""
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, GCS_RCVBUF)
        except OSError:
            pass
        try:
            s.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            self._rxq_ovfl = True
        except OSError:
            self._rxq_ovfl = False

    def _open_can(self, bus: BusConfig) -> None:
        """Open the actuator bus (python-can is imported only when CAN is used)."""
        from .link.can_link import CanLink

        cfg = self.cfg
        self.can = CanLink.open(
            bus,
            log_path=cfg.can_log,
            status_timeout_s=cfg.can_status_timeout_s,
            drop_every=cfg.can_drop_every,
            lockstep=cfg.lockstep,
            period_us=self._period_us,
        )
        self.commander.servos = self.can

    @property
    def hil_address(self) -> Addr:
        assert self.hil_sock is not None, "open() first"
        host, port = self.hil_sock.getsockname()
        return host, port

    @property
    def gcs_address(self) -> Addr:
        assert self.gcs_sock is not None, "open() first"
        host, port = self.gcs_sock.getsockname()
        return host, port

    def close(self) -> None:
        for s in (self.hil_sock, self.gcs_sock):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        self.hil_sock = self.gcs_sock = None
        if self.can is not None:
            self.can.close()
            self.can = self.commander.servos = None
        if self.flight_log is not None:
            self.flight_log.close()
            self.flight_log = None

    def _sendto(self, sock: socket.socket, data: bytes | bytearray | memoryview, addr: Addr) -> None:
        try:
            sock.sendto(data, addr)
        except OSError:
            self.counters.tx_errors += 1

    def _gcs_sendto(self, data: bytes, addr: Addr) -> None:
        if self.gcs_sock is not None:
            self._sendto(self.gcs_sock, data, addr)

    def _drain(self, sock: socket.socket, handler: Callable[[bytes, Addr], None]) -> None:
        for _ in range(MAX_DATAGRAMS_PER_WAKE):
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            handler(data, addr)

    def _drain_gcs(self, sock: socket.socket) -> None:
        """Queue what the GCS socket holds (cheap: parsing is budgeted in :meth:`poll_io`)."""
        link = self.gcs_link
        now = time.monotonic()
        ovfl = self._rxq_ovfl
        cspace = socket.CMSG_SPACE(_U32.size)
        for _ in range(GCS_DATAGRAMS_PER_WAKE):
            try:
                if ovfl:
                    data, anc, _flags, addr = sock.recvmsg(65536, cspace)
                    for level, kind, cdata in anc:
                        if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(cdata) >= _U32.size:
                            link.kernel_dropped = _U32.unpack_from(cdata)[0]
                else:
                    data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            link.enqueue(data, addr, now)

    def poll_io(self, timeout: float) -> None:
        """Wait up to ``timeout`` [s] for input and handle what arrived, within budget.

        Ground-station input is queued and parsed at most :data:`~.gcs.service.ITEM_BUDGET`
        frames per call (messages, not datagrams: one 65 KB datagram holds ~4600 frames);
        while some is left the call does not wait, so the loop goes on with its cycles and
        works the backlog off between them.
        """
        hil, gcs = self.hil_sock, self.gcs_sock
        assert hil is not None and gcs is not None, "open() first"
        if self.gcs_link.busy:
            timeout = 0.0
        try:
            r, _, _ = select.select([hil, gcs], [], [], max(0.0, timeout))
        except InterruptedError:
            return
        # GCS first: a setpoint sent just before a sensor (from the same peer, on the other
        # socket) is already queued and applies to that sensor's cycle, deterministically
        if gcs in r:
            self._drain_gcs(gcs)
        self.gcs.process(ITEM_BUDGET)
        if hil in r:
            self._drain(hil, self.on_hil_datagram)

    def on_gcs_datagram(self, data: bytes, addr: Addr) -> None:
        """One GCS datagram: queued and handled within one wake-up's budget."""
        self.gcs.on_datagram(data, addr, time.monotonic())

    # ------------------------------------------------------------------ plant link: the hot path
    def on_hil_datagram(self, data: bytes, addr: Addr) -> None:
        """One datagram from the simulator: sensors in, at most one lockstep answer out per sample.

        Only the plant's address is heard once it is known (``--hil-peer``, or the sender of the
        first accepted HIL_SENSOR): anything from another address is dropped and counted, so no
        local process can take the actuator outputs over.
        """
        peer = self.hil_peer
        if peer is not None and addr != peer:
            c = self.counters
            c.hil_foreign_datagrams += 1
            c.hil_foreign_bytes += len(data)
            return
        fast = self.hil_dec.decode_hil(data) if self.fast_hil else None
        if fast is not None:  # the lockstep hot path: same handlers, same order, same counts
            if peer is None:
                self._bind_hil_peer(addr)
            for mid, v in fast:
                try:
                    if mid == _SENSOR_ID:
                        self._hil_sensor(v[0], v[1], v[2], v[3])
                    else:
                        self._hil_state(v[0], v[1:])
                except Exception as e:  # noqa: BLE001 - as below
                    self.counters.handler_errors += 1
                    self.log("hil_message_failed", type=_FAST_NAMES[mid], error=json.dumps(f"{type(e).__name__}: {e}"))
            return
        msgs = self.hil_dec.decode(data)
        if self.hil_peer is None:
            if not any(m.get_type() == "HIL_SENSOR" for m in msgs):
                return  # nothing is taken from a sender before it has sent an acceptable sensor
            self._bind_hil_peer(addr)
        for m in msgs:
            t = m.get_type()
            try:
                if t == "HIL_SENSOR":
                    self._hil_sensor(m.time_usec, m.xgyro, m.ygyro, m.zgyro)
                elif t == "HIL_STATE_QUATERNION":
                    self._hil_state(m.time_usec, m.attitude_quaternion)
                elif t == "SET_ATTITUDE_TARGET":  # a simulator may carry the scenario's setpoints
                    self.commander.on_attitude_target(m, "hil", addr)
            except Exception as e:  # noqa: BLE001 - input must never stop the loop; log it, count it
                self.counters.handler_errors += 1
                self.log("hil_message_failed", type=t, error=json.dumps(f"{type(e).__name__}: {e}"))

    def _bind_hil_peer(self, addr: Addr) -> None:
        """The handshake: the first sender of an accepted HIL_SENSOR is the plant from now on."""
        self.hil_peer = addr
        self.log("hil_peer", peer=f"{addr[0]}:{addr[1]}", signed=self.cfg.signing_key is not None)

    def _hil_sensor(self, time_usec: int, xgyro: float, ygyro: float, zgyro: float) -> None:
        c = self.counters
        s = self.state
        c.sensors_rx += 1
        valid = gyro_ok(xgyro, ygyro, zgyro)
        if valid:
            s.rate[0] = xgyro
            s.rate[1] = ygyro
            s.yaw_rate = zgyro
            s.have_rate = True
            ev = self.link.on_data(time.monotonic())
            if ev is not None:
                self.commander.on_link_event(ev, self.hil_peer)
        else:
            c.rejected_sensors += 1
        s.sensor_time_us = time_usec
        if not self.cfg.lockstep:
            self.sensor_rx = time.monotonic()
            return
        if self.can is not None:  # servo Status in, judged on simulation time
            self._can_poll(time_usec * 1e-6)
        if self.pending is not None:  # the previous sensor never got its attitude
            self._answer(stale=True)
        self.pending = (time_usec, valid, time.monotonic())
        if s.att_time_us == time_usec or not self.commander.needs_attitude:
            self._answer(stale=False)

    def _hil_state(self, time_usec: int, q: Sequence[float]) -> None:
        s = self.state
        if quaternion_ok(q):
            roll, pitch, yaw = contract.euler_from_quaternion(q)
            if attitude_ok(roll, pitch):
                s.att[0], s.att[1], s.yaw = roll, pitch, yaw
                s.att_time_us = time_usec
                self.counters.attitude_rx += 1
            else:
                self.counters.rejected_sensors += 1
        else:
            self.counters.rejected_sensors += 1
        if self.pending is not None and self.pending[0] == time_usec:
            self._answer(stale=s.att_time_us != time_usec)  # a rejected attitude: the last one

    def _answer(self, stale: bool) -> None:
        """Lockstep: run the cycle for the pending sensor (if due) and send its one answer."""
        assert self.pending is not None
        t_us, valid, _ = self.pending
        self.pending = None
        c = self.counters
        run, self.due_us, skipped = lockstep_due(float(t_us), self.due_us, self._period_us)
        if run:
            c.overruns += skipped
            self.state.fw_time = t_us * 1e-6
            c.period.tick(float(t_us))
            self.cycle(valid)
        self.send_actuators(t_us, contract.FLAG_LOCKSTEP)
        c.lockstep_answers += 1
        if stale:
            c.stale_attitude += 1

    def cycle(self, sensor_valid: bool) -> None:
        """One control cycle on the latest accepted sensors (the commander says whether to fly)."""
        t0 = time.perf_counter()
        c = self.counters
        c.cycles += 1
        cm = self.commander
        if cm.flying(self.state.have_rate):
            if sensor_valid:
                sp = cm.update_setpoint()
                if cm.sysid.active:
                    cm.sysid.cycle(self.state.fw_time, self.state.att, self.state.rate)
                self.chain.step(sp.mode, sp.att, sp.rate, self.state.rate, self.state.att)
            # a rejected sample: the controller is not stepped, the last output is held
        else:
            cm.sysid.leave("failsafe")
            self.chain.hold()
        cost = (time.perf_counter() - t0) * 1e6
        c.step_cost.add(cost)
        c.step_avg += 0.01 * (cost - c.step_avg)  # for SYS_STATUS load, O(1)
        if self.flight_log is not None:
            self.flight_log.cycle()

    def send_actuators(self, time_usec: int, flags: int) -> None:
        """HIL_ACTUATOR_CONTROLS with the chain's outputs (after the cycle's ArrayCommand on CAN)."""
        peer = self.hil_peer
        if peer is None or self.hil_sock is None:
            return
        u = self.chain.u
        c = self._ctl_buf
        c[0] = float(u[0])  # controls[] index = array index (axes.ARRAY_ORDER, asserted above)
        c[1] = float(u[1])
        sid = self.commander.sysid.mode  # the sweep's log channels (docs/mavlink.md)
        c[contract.SYSID_SIGNAL_INDEX] = sid.output
        c[contract.SYSID_FREQ_INDEX] = sid.freq_hz
        c[contract.SYSID_AXIS_INDEX] = float(sid.code)
        armed = self.commander.armed
        if self.can is not None:  # the servos' commands first; HIL_ACTUATOR_CONTROLS stays the lockstep token
            self.can.send(time_usec, self.counters.cycles, self.state.fw_time, u, armed)
        mode = contract.MODE_HIL | (contract.MODE_ARMED if armed else 0)
        self._sendto(self.hil_sock, self.hil_framer.pack(int(time_usec), c, mode, flags), peer)
        self.counters.actuator_tx += 1

    def _can_poll(self, now: float) -> None:
        """Read servo Status at ``now`` [s]; the commander acts on a transition."""
        can = self.can
        assert can is not None
        ev = can.poll(now)
        if ev is not None:
            self.commander.on_servo_event(ev, can.lost_ids, can.timeout_s)

    # ------------------------------------------------------------------ loops
    def housekeeping(self) -> None:
        """Link-loss check, auto-arm, the duration limit, heartbeat and streams (wall clock)."""
        now = time.monotonic()
        self.commander.housekeeping(now, self.hil_peer)
        if self.cfg.duration_s is not None and now - self.run_t0 >= self.cfg.duration_s:
            self.stop_reason = self.stop_reason or "duration"
        self.gcs.service(now)

    def _idle_timeout(self, cap: float) -> float:
        """Time [s] until the next housekeeping item is due (at most ``cap``)."""
        nxt = self.gcs.next_due()
        if nxt is None:
            return cap
        return max(0.0, min(cap, nxt - time.monotonic()))

    def request_stop(self, reason: str = "signal") -> None:
        self.stop_reason = self.stop_reason or reason

    def run(self) -> None:
        """Run the loop until :meth:`request_stop` (signal) or ``duration_s`` after this call."""
        self.run_t0 = time.monotonic()
        mode = "lockstep" if self.cfg.lockstep else "realtime"
        self.log(
            "start",
            mode=mode,
            rate_hz=f"{self.rate_hz:g}",
            controllers=",".join(f"{a}:{c.method}/{c.order}" for a, c in self.commander.active.items()) or "none",
        )
        # Everything loaded so far lives for the whole run: move it out of the cyclic garbage
        # collector's reach, so a full collection costs microseconds instead of ~10 ms mid-loop.
        if self.flight_log is not None:
            self.flight_log.start(mode, self.rate_hz)
        gc.collect()
        gc.freeze()
        if self.cfg.lockstep:
            self._run_lockstep()
        else:
            self._run_realtime()

    def _run_lockstep(self) -> None:
        wait = contract.LOCKSTEP_ATTITUDE_WAIT_S
        while self.stop_reason is None:
            timeout = self._idle_timeout(0.02)
            if self.pending is not None:
                timeout = max(0.0, min(timeout, self.pending[2] + wait - time.monotonic()))
            self.poll_io(timeout)
            if self.pending is not None and time.monotonic() - self.pending[2] >= wait:
                self._answer(stale=True)
            self.housekeeping()

    def _run_realtime(self) -> None:
        period = self.period
        clock = time.monotonic
        c = self.counters
        sched = self.sched
        if sched.enter(self.cfg.rt_priority):
            self.log("realtime_scheduling", policy="fifo", priority=sched.priority)
        elif sched.state == "refused":
            self.log("realtime_scheduling", policy="other", reason=json.dumps(sched.reason))
        t0 = clock()
        deadline = t0 + period
        dropped = 0
        while self.stop_reason is None:
            while True:
                now = clock()
                if now >= deadline:
                    break
                self.poll_io(deadline - now)
            start = clock()
            c.latency.add((start - deadline) * 1e6)
            c.period.tick(start * 1e6)
            self.state.fw_time = start - t0
            if self.can is not None:
                self._can_poll(self.state.fw_time)
            self.cycle(True)
            self.send_actuators(self.state.sensor_time_us, 0)
            self.housekeeping()
            deadline, missed = next_deadline(deadline, clock(), period)
            c.overruns += missed
            if missed and self.commander.armed:
                c.overruns_armed += missed
            if start - self.sensor_rx < 2.0 * period:  # a live sample clock: follow its phase
                deadline += phase_step(deadline, self.sensor_rx, period)
                self.phase_locked = True
            if sched.dropped != dropped:
                dropped = sched.dropped
                self.log("realtime_scheduling", policy="other", reason=json.dumps(sched.reason))
        sched.leave()

    # ------------------------------------------------------------------ final statistics
    def stats(self) -> dict[str, Any]:
        """The run report (:func:`firmware_model.stats.run_report`)."""
        cm = self.commander
        report = run_report(
            lockstep=self.cfg.lockstep,
            rate_hz=self.rate_hz,
            wall_s=time.monotonic() - self.wall0,
            sim_time_s=self.state.fw_time,
            counters=self.counters,
            rejected_setpoints=cm.rejected_setpoints,
            hil_decoder=self.hil_dec,
            gcs_decoder=self.gcs_link.decoder,
            gcs_handler_errors=self.gcs.handler_errors,
            link=cm.link,
            servo_failsafes=cm.servo_failsafes,
            servo_failsafe_active=cm.servo_failsafe,
            armed=cm.armed,
            controllers={a: cm.active.get(a) for a in ARRAY_ORDER},
            exit_reason=self.stop_reason,
            can=self.can.report() if self.can is not None else None,
            setpoint_sources=cm.setpoint_sources,
            params_set_armed=cm.params_set_armed,
            gcs=self.gcs.report(),
            hil_peer=self.hil_peer,
        )
        if not self.cfg.lockstep:
            report["scheduling"] = {**self.sched.report(), "phase_locked": self.phase_locked}
        return report

    def write_stats(self, path: str) -> None:
        """Write :meth:`stats` as JSON, atomically (temporary name, then rename)."""
        p = Path(path)
        tmp = p.with_suffix(p.suffix + ".tmp")
        tmp.write_text(json.dumps(self.stats(), indent=1) + "\n")
        os.replace(tmp, p)

    def comm_errors(self) -> int:
        """Dropped input on both links (bad data, unknown ids, foreign targets, refused frames,
        plant-link datagrams from other addresses)."""
        return comm_counts(self.decoders)["errors"] + self.counters.hil_foreign_datagrams

    # ------------------------------------------------------------------ views for callers and tests
    @property
    def armed(self) -> bool:
        return self.commander.armed

    @armed.setter
    def armed(self, value: bool) -> None:
        self.commander.armed = value

    @property
    def active(self) -> dict[str, Coefficients]:
        return self.commander.active

    @property
    def sp_source(self) -> str:
        return self.commander.sp_source

    @property
    def rate(self) -> list[float]:
        return self.state.rate

    @property
    def cycles(self) -> int:
        return self.counters.cycles

    @property
    def rejected_sensors(self) -> int:
        return self.counters.rejected_sensors

    @property
    def lockstep_answers(self) -> int:
        return self.counters.lockstep_answers

    @property
    def stale_attitude(self) -> int:
        return self.counters.stale_attitude

    @property
    def handler_errors(self) -> int:
        return self.counters.handler_errors + self.gcs.handler_errors

    def set_param(self, name: str, value: float) -> tuple[bool, str]:
        return self.commander.set_param(name, value)

    def arm(self, source: str) -> int:
        return self.commander.arm(source)

    def on_gcs_message(self, m: MavMessage, addr: Addr) -> None:
        self.gcs.on_message(m, addr)

    def _apply_all_params(self) -> None:
        self.commander.apply_params()

    def _write_params_file(self) -> None:
        self.commander.save_params_file()


__all__ = ["Config", "Firmware", "FirmwareError", "load_coefficients", "MODE_RATE", "MODE_ATTITUDE"]
