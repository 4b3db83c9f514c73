"""The simulator process's thin shell: one UDP socket to the firmware's HIL port.

Lockstep (default): the simulator owns time. Per cycle it sends the cycle's frames, waits for the
``HIL_ACTUATOR_CONTROLS`` whose ``time_usec`` echoes the cycle, and steps. If no answer comes
within ``timeout_s`` it re-sends the same bytes (the firmware answers a repeated ``time_usec``
without running its controller again), up to ``max_resends`` times, and then steps on with the
last controls. Every event is counted; after ``dead_after`` cycles in a row without an answer
(or ``dead_time_s`` of wall time without one) the flight is aborted (the firmware is gone): the simulator never deadlocks.

Real time (``lockstep=False``): the simulator steps on the wall clock at the loop rate, sends
each cycle's frames and applies the latest controls received.

All traffic is written to a .tlog (8-byte big-endian µs timestamp, then the raw packet). In
lockstep the timestamp is simulation time (so two runs with one seed give the same file), in real
time the wall clock.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import select
import socket
import struct
import sys
import time
from dataclasses import dataclass, field

from firmware_model.link import contract, fastpath, signing
from firmware_model.link import dronecan_codec as dc
from firmware_model.rtsched import DEFAULT_PRIORITY, RealtimeScheduling

from ..sysid_sweep import entry_cycle
from . import mavfast as mf
from . import protocol
from .core import FlightCore, write_csv
from .gcs_side import GcsSide
from .protocol import EXIT_ARM_TIMEOUT, EXIT_FIRMWARE_LOST, EXIT_NO_FIRMWARE, EXIT_OK

TLOG_TS = struct.Struct(">Q")
ACT_ID = mf.HIL_ACTUATOR_CONTROLS.id
#: real time: controls answering a sample more than this many cycles old are stale (the answer
#: to sample k arrives during period k or k + 1; 3 more periods of lateness is no jitter)
STALE_AGE_CYCLES = 4
AGE_HIST_MAX = 50  #: control ages at or above this are counted together


@dataclass
class LinkConfig:
    """How the simulator talks to the firmware (times are wall-clock seconds)."""

    firmware: tuple[str, int] = (contract.HOST, contract.HIL_PORT)
    bind: tuple[str, int] = (contract.HOST, 0)
    lockstep: bool = True
    timeout_s: float = 0.02  #: wait for an answer before re-sending (adaptive: its ceiling)
    #: lockstep: re-send after :class:`AdaptiveTimeout` (the measured round trip) instead of timeout_s
    adaptive_timeout: bool = False
    max_resends: int = 3  #: re-sends per cycle before stepping on with the last controls
    dead_after: int = 50  #: consecutive unanswered cycles that end the flight
    dead_time_s: float = 2.0  #: ... or this much wall time without any answer, whichever comes first
    connect_timeout_s: float = 10.0  #: wait this long for the very first answer
    wait_arm_s: float = 0.0  #: > 0: hold at t = 0 until the firmware reports armed (at most this long)
    #: real time: SCHED_FIFO priority of the plant's loop (firmware_model/rtsched.py); 0: normal
    rt_priority: int = DEFAULT_PRIORITY
    bundle: bool = False  #: send a cycle's frames in one datagram
    progress: bool = False  #: progress lines on stderr
    firmware_gcs: tuple[str, int] | None = None  #: the firmware's GCS address (setpoints, arm polling)
    setpoint_link: str = "gcs"  #: "gcs": SET_ATTITUDE_TARGET to firmware_gcs with a barrier; "hil": in the HIL bundle
    #: MAVLink 2 signing key: every frame sent is signed (afresh on each re-send), every answer
    #: must be signed with it and fresh (docs/security.md); None: no signing
    signing_key: bytes | None = None


class AdaptiveTimeout:
    """Lockstep re-send time-out from the measured round trip (TCP's, RFC 6298, in small).

    ``timeout_s = clamp(srtt + 4 rttvar, floor_s, ceiling_s)`` with the smoothed round trip
    ``srtt`` and its mean deviation ``rttvar`` (gains 1/8 and 1/4), sampled on answers to first
    sends only (an answer after a re-send is ambiguous). A lost datagram on loopback is then
    noticed within a few round trips instead of after the fixed time-out.

    Parameters
    ----------
    ceiling_s : the longest time-out [s] (the fixed one: ``--timeout-ms``).
    floor_s : the shortest [s] (a scheduling hiccup of the other process is not a loss).
    """

    def __init__(self, ceiling_s: float, floor_s: float = 0.002):
        self.ceiling_s = float(ceiling_s)
        self.floor_s = min(float(floor_s), self.ceiling_s)
        self.srtt: float | None = None
        self.rttvar = 0.0
        self.samples = 0

    @property
    def timeout_s(self) -> float:
        if self.srtt is None:
            return self.ceiling_s
        return min(self.ceiling_s, max(self.floor_s, self.srtt + 4.0 * self.rttvar))

    def sample(self, rtt_s: float) -> None:
        """One measured round trip [s]."""
        self.samples += 1
        if self.srtt is None:
            self.srtt, self.rttvar = rtt_s, rtt_s / 2.0
            return
        self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt_s)
        self.srtt = 0.875 * self.srtt + 0.125 * rtt_s


@dataclass
class LinkStats:
    cycles: int = 0
    answered: int = 0
    bundles_sent: int = 0
    resends: int = 0
    timeouts: int = 0
    stepped_on: int = 0  #: cycles stepped with the previous controls (no answer at all)
    lost_out: int = 0  #: injected drops of outgoing bundles
    lost_in: int = 0  #: injected drops of received answers
    stale: int = 0  #: answers for another cycle (late answers to a re-send), discarded
    bad_frames: int = 0  #: garbage or bad CRC on the link
    other_msgs: int = 0  #: frames other than HIL_ACTUATOR_CONTROLS (heartbeats, ...)
    not_lockstep: int = 0  #: answers without the lockstep flag while in lockstep
    refused_answers: int = 0  #: signed link: datagrams not signed with the key, or replayed
    disarmed_in_flight: int = 0  #: answers reporting disarmed after the flight started armed
    #: real time: cycles flown with controls answering a sample more than STALE_AGE_CYCLES old
    stale_controls: int = 0
    max_unanswered_run: int = 0
    wall_s: float = 0.0
    sim_s: float = 0.0
    cpu_s: float = 0.0  #: this process's CPU time during the flight [s]
    arm_wait_s: float = 0.0
    setpoints_sent: int = 0
    hold_keepalives: int = 0  #: cycle-0 re-sends while waiting for arming (keep the link healthy)
    #: datagrams that set a sysid event's SID_* parameters (one per sweep, more after a lost answer)
    sysid_attempts: int = 0
    aborted: str = ""
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d.update(d.pop("extra"))
        d["speed_factor"] = self.sim_s / self.wall_s if self.wall_s > 0 else 0.0
        d["lost_packets"] = self.lost_out + self.lost_in
        return d


class ServoLink:
    """A :class:`~fcsitl.plant.can_servo.ServoBusNode` with its bus and the run's CAN options."""

    def __init__(self, node, bus, fault, describe: str, wait_s: float, status_off_after: int | None):
        self.node, self.bus, self.fault = node, bus, fault
        self.describe = describe
        self.wait_s = wait_s
        self.status_off_after = status_off_after
        self.ids = (dc.ACTUATOR_ID["roll"], dc.ACTUATOR_ID["pitch"])  # the order of model pairs

    def sends_status(self, k: int) -> bool:
        return self.status_off_after is None or k < self.status_off_after

    def positions(self, model) -> dict[int, float]:
        """Servo positions to report: actuator id -> deflection [normalized]."""
        d = model.deflections()  # (roll, pitch)
        return {self.ids[0]: d[0], self.ids[1]: d[1]}

    def stats(self) -> dict:
        d = self.node.stats()
        d["bus"] = self.describe
        d["log"] = self.node.endpoint.log_path
        if self.fault is not None:
            d["fault_dropped"] = self.fault.dropped
        if self.status_off_after is not None:
            d["status_off_after"] = self.status_off_after
        return d

    def close(self) -> None:
        self.node.close()
        self.bus.shutdown()


class Simulator:
    """Runs one flight of a :class:`FlightCore` against the firmware."""

    def __init__(
        self,
        core: FlightCore,
        cfg: LinkConfig,
        tlog_path=None,
        log=sys.stderr,
        on_hold=None,
        servo: ServoLink | None = None,
    ):
        if cfg.setpoint_link not in ("gcs", "hil"):
            raise ValueError(f"setpoint_link must be 'gcs' or 'hil', got {cfg.setpoint_link!r}")
        if cfg.setpoint_link == "gcs" and cfg.firmware_gcs is None:
            raise ValueError("setpoints over the GCS link need the firmware's GCS address")
        if core.scenario.sweeps and cfg.firmware_gcs is None:
            raise ValueError("a sysid event needs the firmware's GCS address (the SysID mode is a GCS command)")
        self.core = core
        self.cfg = cfg
        self.stats = LinkStats()
        self.log = log
        self.on_hold = on_hold
        core.setpoint_on_hil = cfg.setpoint_link == "hil"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(cfg.bind)
        self.sock.connect(cfg.firmware)  # only the firmware's datagrams are received
        self.address = self.sock.getsockname()
        self.gcs = GcsSide(cfg.firmware_gcs, cfg.bind[0], cfg.signing_key) if cfg.firmware_gcs else None
        #: cycle -> the sysid event that starts there (sent over the GCS link before its sensor)
        self.sweeps = {entry_cycle(sw, core.rate_hz): sw for sw in core.scenario.sweeps}
        key = cfg.signing_key
        self._signer = fastpath.FrameSigner(hashlib.sha256(key), signing.now_timestamp) if key else None
        self._verify_hash = hashlib.sha256(key) if key else None
        self._answer_streams: dict = {}  #: signed link: last timestamp per answer stream
        #: output files that could not be written: name -> reason (one line each on stderr)
        self.file_errors: dict[str, str] = {}
        self._tlog_path = os.fspath(tlog_path) if tlog_path else None
        #: the .tlog, written under its temporary name and renamed by :meth:`close`
        self._tlog = open(protocol.tmp_path(self._tlog_path), "wb") if self._tlog_path else None
        self._ts = 0
        self._rxbuf = bytearray(65536)
        #: real time: an armed answer has been drained since the flight started (then every
        #: disarmed answer drained counts, even one overwritten by a newer answer in the same cycle)
        self._armed_once = False
        self._lossy = core.loss > 0.0
        self.rto: AdaptiveTimeout | None = None  #: the lockstep flight's adaptive time-out, if any
        self.servo = servo  #: the CAN actuator bus (ServoLink) or None: commands from MAVLink

    def can_stats(self) -> dict | None:
        return None if self.servo is None else self.servo.stats()

    def close(self) -> None:
        try:
            self.sock.close()
            if self.gcs:
                self.gcs.close()
        finally:
            self._finish_tlog()
            if self.servo is not None:
                self.servo.close()

    # -- I/O helpers ---------------------------------------------------------------------
    def _log_frames(self, frames) -> None:
        if self._tlog is not None:
            ts = TLOG_TS.pack(self._ts)
            try:
                self._tlog.write(b"".join(ts + f for f in frames))
            except OSError as e:  # full disk / size limit: stop logging, keep flying
                self._tlog_failed(e)

    def _tlog_failed(self, e: OSError) -> None:
        """The .tlog cannot be written: drop it (never left partial), say so once, fly on."""
        f, self._tlog = self._tlog, None
        name = os.path.basename(str(self._tlog_path))
        self.file_errors[name] = protocol.oserror_text(e)
        print(f"plant: cannot write {name}: {protocol.oserror_text(e)}; the flight goes on", file=self.log, flush=True)
        try:
            assert f is not None
            f.close()
        except OSError:
            pass
        try:
            os.unlink(protocol.tmp_path(str(self._tlog_path)))
        except OSError:
            pass

    def _finish_tlog(self) -> None:
        """Close the .tlog and give it its final name (it is complete)."""
        if self._tlog is None:
            return
        try:
            self._tlog.close()
        except OSError as e:
            self._tlog_failed(e)
            return
        self._tlog = None
        os.replace(protocol.tmp_path(str(self._tlog_path)), str(self._tlog_path))

    def _send(self, frames: list[bytes]) -> None:
        """Send one cycle's frames (or drop them all, by injected loss)."""
        self.stats.bundles_sent += 1
        if self._lossy and self.core.drop():
            self.stats.lost_out += 1
            return
        if self._signer is not None:  # signed afresh on every send: a re-send is not a replay
            frames = [self._signer.sign(f) for f in frames]
        try:
            if self.cfg.bundle:
                self.sock.send(b"".join(frames))
            else:
                for f in frames:
                    self.sock.send(f)
        except OSError:  # nobody listening (yet / any more), no buffer space: like a lost packet
            return  # (not logged: it never went on the link); the time-out and re-send handle it
        self._log_frames(frames)

    def _recv_answer(self, t_us: int, timeout: float):
        """Wait up to ``timeout`` s for the answer to ``t_us``; None on time-out.

        Hot path: the socket's own time-out (one poll + recv in C), and a datagram holding just
        one HIL_ACTUATOR_CONTROLS is decoded without the general frame splitter.
        """
        sock = self.sock
        st = self.stats
        deadline = None
        sock.settimeout(timeout)
        while True:
            try:
                data = sock.recv(65536)
            except TimeoutError:
                return None
            except ConnectionRefusedError:
                data = b""  # ICMP port unreachable from an earlier send
            if self._verify_hash is not None and data and not self._signed_ok(data):
                data = b""
            got = None
            one = mf.single_controls(data)
            if one is not None:
                if self._lossy and self.core.drop():
                    st.lost_in += 1
                else:
                    self._log_frames((data,))
                    ans = FlightCore.decode_controls(one)
                    if ans[0] == t_us:
                        return ans
                    st.stale += 1
            elif data:
                logged = []
                for msgid, _sys, _comp, payload, raw in mf.frames(data):
                    if msgid == ACT_ID and payload is not None:
                        if self.core.drop():
                            st.lost_in += 1
                            continue
                        logged.append(raw)
                        ans = FlightCore.decode_controls(payload)
                        if ans[0] == t_us:
                            got = ans
                        else:
                            st.stale += 1
                    elif msgid < 0 or (payload is None and msgid in mf.LAYOUTS):
                        st.bad_frames += 1  # garbage, truncated, or a bad CRC
                    else:
                        st.other_msgs += 1
                        logged.append(raw)
                self._log_frames(logged)
                if got is not None:
                    return got
            # not (yet) the answer: keep waiting for what is left of the time-out
            now = time.perf_counter()
            if deadline is None:
                deadline = now + timeout
            rem = deadline - now
            if rem <= 0:
                return None
            sock.settimeout(rem)

    def _signed_ok(self, data: bytes) -> bool:
        """Signed link: every frame of ``data`` signed with the key and fresh (else counted)."""
        if fastpath.signed_datagram_ok(data, self._verify_hash, self._answer_streams, signing.now_timestamp()):
            return True
        self.stats.refused_answers += 1
        return False

    def _progress(self, k: int, t0: float, last: list) -> None:
        now = time.perf_counter()
        if now - last[0] < 0.5:
            return
        last[0] = now
        c = self.core
        sim = k / c.rate_hz
        wall = now - t0
        try:
            print(
                f"plant: t = {sim:6.2f} / {c.n / c.rate_hz:.2f} s sim, {sim / wall if wall > 0 else 0:5.1f}x real time, "
                f"resends {self.stats.resends}, lost {self.stats.lost_out + self.stats.lost_in}",
                file=self.log,
                flush=True,
            )
        except (OSError, ValueError):  # nobody reads the progress any more: the flight goes on
            last[0] = math.inf

    # -- flights -------------------------------------------------------------------------
    def run(self) -> int:
        """Fly the scenario. Returns an exit code (:data:`EXIT_OK` on a complete flight)."""
        try:
            if self.cfg.lockstep:
                return self._run_lockstep()
            return self._run_realtime()
        finally:
            if self._tlog:
                try:
                    self._tlog.flush()
                except OSError as e:
                    self._tlog_failed(e)

    def _frames(self, k: int) -> list[bytes] | None:
        """Cycle ``k``'s HIL frames, after delivering a due setpoint over the GCS link.

        None when the firmware did not confirm the setpoint (the flight must end)."""
        sp, frames = self.core.packets(k)
        sweep = self.sweeps.get(k)
        if sweep is not None and self.gcs is not None:
            ok = self.gcs.start_sweep(sweep)
            self.stats.sysid_attempts = self.gcs.sweep_attempts
            if not ok:
                return None  # the firmware did not confirm the SysID mode: the flight must end
        if sp is not None:
            self.stats.setpoints_sent += 1
            if self.gcs is not None and self.cfg.setpoint_link == "gcs":
                f = self.core.setpoint_frame(self.gcs.framer, self.core.time_usec(k), sp)
                self._log_frames((f,))
                if not self.gcs.send_setpoint(f):
                    return None
        return frames

    def _wait_armed(self, frames, t_us, ans):
        """Hold at t = 0 until the firmware is armed; the latest answer, or None on time-out."""
        cfg, st = self.cfg, self.stats
        t_arm = time.perf_counter()
        give_up = t_arm + cfg.wait_arm_s
        last_hil = t_arm
        if self.on_hold:
            self.on_hold()
        while not (ans[3] & contract.MODE_ARMED):
            now = time.perf_counter()
            if now > give_up:
                return None
            if self.gcs is not None:
                if self.gcs.armed(0.02):
                    break
                if time.perf_counter() - last_hil < 0.3:
                    continue
            # keep the HIL link healthy (the firmware's link-loss timeout is wall clock)
            st.hold_keepalives += 1
            last_hil = time.perf_counter()
            self._send(frames)
            ans = self._recv_answer(t_us, 0.05) or ans
        st.arm_wait_s = time.perf_counter() - t_arm
        return ans

    def _abort(self, k: int, t_start: float, why: str, code: int) -> int:
        st = self.stats
        st.cycles = k
        st.sim_s = k / self.core.rate_hz
        st.wall_s = time.perf_counter() - t_start
        st.aborted = why
        return code

    def _run_lockstep(self) -> int:
        core, cfg, st = self.core, self.cfg, self.stats
        timeout = cfg.timeout_s
        rto = AdaptiveTimeout(timeout) if cfg.adaptive_timeout else None
        self.rto = rto
        budget = (cfg.max_resends + 1) * timeout  #: adaptive: the longest wait before stepping on [s]
        unanswered = 0
        u_roll, u_pitch = core.u
        armed = False
        armed_once = False
        silent_since = 0.0
        servo = self.servo
        if servo is not None:
            node, wait_can = servo.node, servo.wait_s
            c_roll, c_pitch = servo.ids
        t_start = time.perf_counter()
        cpu0 = time.process_time()
        last = [t_start]
        for k in range(core.n):
            t_us = core.time_usec(k)
            self._ts = t_us
            frames = self._frames(k)
            if frames is None:
                return self._abort(
                    k,
                    t_start,
                    f"the firmware did not confirm the setpoint at t = {k / core.rate_hz:.3f} s",
                    EXIT_FIRMWARE_LOST,
                )
            ans = None
            if k == 0:
                # first contact: keep re-sending until the firmware answers at all
                give_up = time.perf_counter() + cfg.connect_timeout_s
                while ans is None and time.perf_counter() < give_up:
                    self._send(frames)
                    ans = self._recv_answer(t_us, max(timeout, 0.05))
                if ans is None:
                    return self._abort(
                        0,
                        t_start,
                        f"the firmware at {cfg.firmware[0]}:{cfg.firmware[1]} never answered",
                        EXIT_NO_FIRMWARE,
                    )
                if cfg.wait_arm_s > 0:
                    ans = self._wait_armed(frames, t_us, ans)
                    if ans is None:
                        return self._abort(
                            0, t_start, f"the firmware was not armed within {cfg.wait_arm_s:g} s", EXIT_ARM_TIMEOUT
                        )
                    t_start = time.perf_counter()
                    cpu0 = time.process_time()
            elif rto is None:
                self._send(frames)
                ans = self._recv_answer(t_us, timeout)
                tries = 0
                while ans is None and tries < cfg.max_resends:
                    st.timeouts += 1
                    st.resends += 1
                    tries += 1
                    self._send(frames)
                    ans = self._recv_answer(t_us, timeout)
            else:  # adaptive: re-send soon after a loss, back off, step on only after the fixed budget
                t_send = time.perf_counter()
                self._send(frames)
                wait = rto.timeout_s
                ans = self._recv_answer(t_us, wait)
                if ans is not None:
                    rto.sample(time.perf_counter() - t_send)  # first tries only (Karn)
                waited = wait
                while ans is None and waited < budget:
                    st.timeouts += 1
                    st.resends += 1
                    self._send(frames)
                    wait = min(2.0 * wait, timeout, budget - waited)
                    ans = self._recv_answer(t_us, wait)
                    waited += wait
            if ans is None:
                st.timeouts += 1
                st.stepped_on += 1
                unanswered += 1
                st.max_unanswered_run = max(st.max_unanswered_run, unanswered)
                if unanswered == 1:
                    silent_since = time.perf_counter()
                if unanswered >= cfg.dead_after or time.perf_counter() - silent_since >= cfg.dead_time_s:
                    return self._abort(
                        k,
                        t_start,
                        f"the firmware stopped answering at t = {k / core.rate_hz:.3f} s",
                        EXIT_FIRMWARE_LOST,
                    )
                if servo is not None:  # whatever command the bus has for this cycle (else held)
                    u = node.poll(k, 0.0)
                    u_roll, u_pitch = u[c_roll], u[c_pitch]
                core.finish_cycle(False, u_roll, u_pitch, armed)
            else:
                unanswered = 0
                st.answered += 1
                _, u_roll, u_pitch, mode, flags = ans
                armed = bool(mode & contract.MODE_ARMED)
                if not flags & contract.FLAG_LOCKSTEP:
                    st.not_lockstep += 1
                if armed:
                    armed_once = True
                elif armed_once:
                    st.disarmed_in_flight += 1
                if servo is not None:  # the servos obey the ArrayCommand, not HIL_ACTUATOR_CONTROLS
                    u = node.poll(k, wait_can)
                    u_roll, u_pitch = u[c_roll], u[c_pitch]
                core.finish_cycle(True, u_roll, u_pitch, armed)
            if servo is not None and servo.sends_status(k):
                node.send_status(k, servo.positions(core.model))
            if cfg.progress:
                self._progress(k, t_start, last)
        self._finish_stats(t_start, cpu0)
        return EXIT_OK

    def _finish_stats(self, t_start: float, cpu0: float) -> None:
        """Run figures of a flight flown to its end."""
        st, core = self.stats, self.core
        st.cycles = core.n
        st.sim_s = core.n / core.rate_hz
        st.wall_s = time.perf_counter() - t_start
        st.cpu_s = time.process_time() - cpu0

    def _run_realtime(self) -> int:
        sched = RealtimeScheduling()
        sched.enter(self.cfg.rt_priority)
        try:
            return self._fly_realtime()
        finally:
            sched.leave()
            self.stats.extra["scheduling"] = sched.report()

    def _fly_realtime(self) -> int:
        core, cfg, st = self.core, self.cfg, self.stats
        dt = 1.0 / core.rate_hz
        sock = self.sock
        sock.setblocking(False)
        u_roll, u_pitch = core.u
        armed = False
        fresh = False
        last_rx = None
        if cfg.wait_arm_s > 0:
            frames = self._frames(0)
            if frames is None:
                return self._abort(
                    0, time.perf_counter(), "the firmware did not confirm the setpoint", EXIT_FIRMWARE_LOST
                )
            t_arm = time.perf_counter()
            if self.on_hold:
                self.on_hold()
            while True:
                if time.perf_counter() - t_arm > cfg.wait_arm_s:
                    return self._abort(
                        0, t_arm, f"the firmware was not armed within {cfg.wait_arm_s:g} s", EXIT_ARM_TIMEOUT
                    )
                self._ts = int(time.time() * 1e6)
                self._send(frames)
                st.hold_keepalives += 1
                select.select((sock,), (), (), dt)
                ans = self._drain()
                if ans is not None and ans[3] & contract.MODE_ARMED:
                    armed = True
                    break
            st.arm_wait_s = time.perf_counter() - t_arm
        t_start = time.perf_counter()
        cpu0 = time.process_time()
        last = [t_start]
        ctl_t_us = None  #: sample time the applied controls answer [µs]
        ages: dict[int, int] = {}  #: control age [cycles] -> cycles flown with it
        rate_per_us = core.rate_hz / 1e6
        for k in range(core.n):
            deadline = t_start + k * dt
            while True:
                now = time.perf_counter()
                if now >= deadline:
                    break
                r, _, _ = select.select((sock,), (), (), deadline - now)
                if r:
                    ans = self._drain()
                    if ans is not None:
                        ctl_t_us, u_roll, u_pitch, mode, _ = ans
                        armed = bool(mode & contract.MODE_ARMED)
                        fresh = True
                        last_rx = time.perf_counter()
            ans = self._drain()
            if ans is not None:
                ctl_t_us, u_roll, u_pitch, mode, _ = ans
                armed = bool(mode & contract.MODE_ARMED)
                fresh = True
                last_rx = time.perf_counter()
            if ctl_t_us is not None:  # how old the controls flown this cycle are
                age = min(k - int(round(ctl_t_us * rate_per_us)), AGE_HIST_MAX)
                ages[age] = ages.get(age, 0) + 1
                if age > STALE_AGE_CYCLES:
                    st.stale_controls += 1
            self._ts = int(time.time() * 1e6)
            frames = self._frames(k)
            if frames is None:
                return self._abort(k, t_start, "the firmware did not confirm the setpoint", EXIT_FIRMWARE_LOST)
            self._send(frames)
            if fresh:
                st.answered += 1
            else:
                st.stepped_on += 1
            if self.servo is not None:  # the newest ArrayCommand (held when none is fresh)
                u = self.servo.node.poll_latest()
                u_roll, u_pitch = u[self.servo.ids[0]], u[self.servo.ids[1]]
            core.finish_cycle(fresh, u_roll, u_pitch, armed)
            if self.servo is not None and self.servo.sends_status(k):
                self.servo.node.send_status(k, self.servo.positions(core.model))
            fresh = False
            if last_rx is None and time.perf_counter() - t_start > cfg.connect_timeout_s:
                st.aborted = "the firmware never sent controls"
                st.cycles = k + 1
                return EXIT_NO_FIRMWARE
            if last_rx is not None and time.perf_counter() - last_rx > min(cfg.dead_after * dt + 1.0, cfg.dead_time_s):
                st.aborted = f"the firmware stopped sending controls at t = {k * dt:.3f} s"
                st.cycles = k + 1
                st.sim_s = (k + 1) * dt
                st.wall_s = time.perf_counter() - t_start
                return EXIT_FIRMWARE_LOST
            if cfg.progress:
                self._progress(k, t_start, last)
            st.extra["control_age_cycles"] = ages  # (the same dict: current at any exit)
        self._finish_stats(t_start, cpu0)
        return EXIT_OK

    def _drain(self):  # (real time)
        """Read every pending datagram; the newest controls or None."""
        got = None
        self._ts = int(time.time() * 1e6)
        while True:
            try:
                n = self.sock.recv_into(self._rxbuf)
            except (BlockingIOError, InterruptedError):
                return got
            except ConnectionRefusedError:
                continue
            data = bytes(self._rxbuf[:n])
            if self._verify_hash is not None and not self._signed_ok(data):
                continue
            logged = []
            for msgid, _s, _c, payload, raw in mf.frames(data):
                if msgid == ACT_ID and payload is not None:
                    if self.core.drop():
                        self.stats.lost_in += 1
                        continue
                    got = FlightCore.decode_controls(payload)
                    if got[3] & contract.MODE_ARMED:
                        self._armed_once = True
                    elif self._armed_once:
                        self.stats.disarmed_in_flight += 1
                    logged.append(raw)
                elif payload is None and (msgid < 0 or msgid in mf.LAYOUTS):
                    self.stats.bad_frames += 1
                else:
                    self.stats.other_msgs += 1
                    logged.append(raw)
            self._log_frames(logged)


def write_outputs(core: FlightCore, stats: LinkStats, out_dir, meta: dict, file_errors: dict | None = None) -> dict:
    """Write the time series and the statistics (:data:`protocol.PLANT_CSV`, :data:`protocol.PLANT_STATS`)
    into ``out_dir``, each under a temporary name renamed when complete; return the stats dict.

    A file that cannot be written (full disk, size limit) is left out, its reason added to
    ``file_errors`` (name -> reason) and to the stats (``file_errors``); the others are still written.
    """
    errors = file_errors if file_errors is not None else {}
    os.makedirs(out_dir, exist_ok=True)
    csv = os.path.join(out_dir, protocol.PLANT_CSV)
    try:
        write_csv(csv, core.array())
    except OSError as e:
        errors[protocol.PLANT_CSV] = protocol.oserror_text(e)
    d = stats.as_dict()
    d.update(meta)
    d["limited_segments"] = core.model.limited_segments
    d["file_errors"] = dict(errors)

    def dump(f):
        json.dump(d, f, indent=1, default=lambda o: None if isinstance(o, float) and not math.isfinite(o) else str(o))

    try:
        protocol.write_atomic(os.path.join(out_dir, protocol.PLANT_STATS), dump)
    except OSError as e:
        errors[protocol.PLANT_STATS] = protocol.oserror_text(e)
    return d
