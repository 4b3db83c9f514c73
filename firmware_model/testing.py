"""Test-side helpers: hand-built coefficient documents, a firmware subprocess, a MAVLink peer.

Used by tests/test_firmware_*.py and tools/bench_loop.py; a launcher (the SITL orchestrator)
may use :class:`FirmwareProcess` too. Everything talks over UDP on 127.0.0.1.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from .coeffs import Doc, finalize
from .interfaces import Addr, MavMessage
from .link import contract
from .link.mavio import Decoder, Encoder

mavlink = contract.mavlink


def coeff_doc(
    A: ArrayLike,
    B: ArrayLike,
    C: ArrayLike,
    D: ArrayLike,
    *,
    axis: str = "pitch",
    inputs: Sequence[str] = ("rate_error",),
    rate_hz: float = 400.0,
    L: ArrayLike | None = None,
    u_min: float = -1.0,
    u_max: float = 1.0,
    method: str = "test",
    outer_loop: Mapping[str, float] | None = None,
) -> Doc:
    """A finalized coefficient document around hand-made discrete matrices."""
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    doc: Doc = {
        "airframe": "test",
        "axis": axis,
        "method": method,
        "sample_rate_hz": float(rate_hz),
        "inputs": [{"name": i, "unit": "rad/s" if "rate" in i else "rad"} for i in inputs],
        "outputs": [{"name": "delta", "unit": "normalized"}],
        "discrete": {
            "A": A.reshape(n, n),
            "B": np.asarray(B, float).reshape(n, len(inputs)),
            "C": np.asarray(C, float).reshape(1, n),
            "D": np.asarray(D, float).reshape(1, len(inputs)),
            "dt": 1.0 / rate_hz,
            "method": "hand",
            "prewarp_rad_s": None,
        },
        "actuator": {"min": u_min, "max": u_max, "rate_limit_per_s": 20.0},
    }
    if L is not None:
        doc["anti_windup"] = {"L": np.asarray(L, float).reshape(n, 1), "form": "observer"}
    if outer_loop is not None:
        doc["outer_loop"] = dict(outer_loop)
    return finalize(doc)


def pi_doc(
    kp: float = 0.5,
    ki: float = 2.0,
    *,
    axis: str = "pitch",
    rate_hz: float = 400.0,
    aw: bool = True,
    u_max: float = 1.0,
    **kw: Any,
) -> Doc:
    """A discrete PI rate controller (forward Euler integrator), order 1, input rate_error.

    x+ = x + dt e, u = ki x + kp e. With ``aw`` the observer gain is ``L = 1/ki`` (back-calculation:
    the integrator is pulled back by the saturation excess).
    """
    dt = 1.0 / rate_hz
    return coeff_doc(
        [[1.0 - 1e-9]],
        [[dt]],
        [[ki]],
        [[kp]],
        axis=axis,
        rate_hz=rate_hz,
        L=[[0.5 / ki]] if aw else None,
        u_min=-u_max,
        u_max=u_max,
        **kw,
    )


def law_doc(
    kind: str,
    gains: Mapping[str, float] | None = None,
    *,
    axis: str = "pitch",
    rate_hz: float = 400.0,
    u_min: float = -1.0,
    u_max: float = 1.0,
    **kw: Any,
) -> Doc:
    """A finalized coefficient document running a PID ``law`` (``pid-px4`` / ``pid-ardupilot-heli``):
    the autopilot's defaults overridden by ``gains`` (generic keys), ``discrete`` its linearization."""
    from .control.pid import linearization
    from .lawspec import law_section, parse_law

    sec = law_section(kind, axis, gains or {})
    A, B, C, D = linearization(parse_law(sec, axis), 1.0 / rate_hz)
    doc = coeff_doc(
        A,
        B,
        C,
        D,
        axis=axis,
        inputs=("rate_cmd", "rate"),
        rate_hz=rate_hz,
        u_min=u_min,
        u_max=u_max,
        method="pid",
        **kw,
    )
    doc = {k: v for k, v in doc.items() if k != "sha256"}
    doc["law"] = sec
    return finalize(doc)


def random_stable_doc(
    n: int,
    m: int = 1,
    *,
    seed: int = 0,
    axis: str = "pitch",
    inputs: Sequence[str] | None = None,
    rate_hz: float = 400.0,
    **kw: Any,
) -> Doc:
    """A random stable discrete system of order ``n`` with ``m`` inputs (spectral radius 0.95)."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= 0.95 / max(abs(np.linalg.eigvals(A)))
    inputs = inputs or ("rate_error", "rate", "rate_cmd")[:m]
    return coeff_doc(
        A,
        rng.normal(size=(n, m)) * 0.1,
        rng.normal(size=(1, n)) * 0.1,
        rng.normal(size=(1, m)) * 0.1,
        axis=axis,
        inputs=inputs,
        rate_hz=rate_hz,
        **kw,
    )


def free_port() -> int:
    """A UDP port that was free a moment ago on 127.0.0.1."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((contract.HOST, 0))
    p: int = s.getsockname()[1]
    s.close()
    return p


class FirmwareProcess:
    """``python -m firmware_model`` as a child process; a context manager that always stops it.

    Parameters
    ----------
    args : list of str
        Command-line arguments (``--hil``/``--gcs`` default to port 0; the actual ports are read
        from the READY line into :attr:`hil` and :attr:`gcs`).
    """

    def __init__(
        self, args: Iterable[str], *, ready_timeout: float = 20.0, env: Mapping[str, str] | None = None
    ) -> None:
        self.args = list(args)
        if not any(a.startswith("--hil") for a in self.args):
            self.args += ["--hil", f"{contract.HOST}:0"]
        if not any(a == "--gcs" or a.startswith("--gcs=") for a in self.args):
            self.args += ["--gcs", f"{contract.HOST}:0"]
        self.ready_timeout = ready_timeout
        self.env = env
        self.proc: subprocess.Popen[str] | None = None
        self.lines: list[str] = []
        self.hil: Addr | None = None
        self.gcs: Addr | None = None
        self.stderr = ""
        self._reader: threading.Thread | None = None
        self._ready = threading.Event()

    def __enter__(self) -> FirmwareProcess:
        env = dict(os.environ if self.env is None else self.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        self.proc = proc = subprocess.Popen(
            [sys.executable, "-m", "firmware_model", *self.args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        if not self._ready.wait(self.ready_timeout) or self.hil is None:  # timeout, or exited first
            err = self.stop()
            self._close_pipes()
            raise RuntimeError(f"firmware did not become ready: rc={proc.returncode} stderr={err!r}")
        return self

    def _close_pipes(self) -> None:
        if self.proc is None:
            return
        for f in (self.proc.stdout, self.proc.stderr):
            if f:
                f.close()

    def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            if line.startswith("READY "):
                kv = dict(tok.split("=", 1) for tok in line.split()[1:])
                self.hil = contract.parse_address(kv["hil"])
                self.gcs = contract.parse_address(kv["gcs"])
                self._ready.set()
        self._ready.set()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> str:
        """Signal the process, wait, kill on timeout. Returns its stderr."""
        if self.proc is None:
            return ""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        err = self.proc.stderr.read() if self.proc.stderr else ""
        if self._reader is not None:
            self._reader.join(5)
        self.stderr = err
        return err

    def __exit__(self, *exc: object) -> Literal[False]:
        self.stop()
        self._close_pipes()
        return False

    def events(self, name: str) -> list[str]:
        """Event log lines (``fw <t> <event> k=v ...``) whose event is ``name``."""
        out: list[str] = []
        for ln in list(self.lines):
            parts = ln.split()
            if len(parts) >= 3 and parts[0] == "fw" and parts[2] == name:
                out.append(ln)
        return out


class Peer:
    """A UDP MAVLink peer on 127.0.0.1 (plays the simulator or a ground station).

    Parameters
    ----------
    target : (str, int)
        The firmware address this peer sends to.
    sysid, compid : int
        Source identity of the messages this peer sends.
    key : bytes, optional
        MAVLink 2 signing key: everything sent is signed, everything received must be.
    link_id : int
        The signature's link id.
    """

    def __init__(
        self,
        target: Addr,
        *,
        sysid: int = contract.GCS_SYSID,
        compid: int = contract.GCS_COMPID,
        key: bytes | None = None,
        link_id: int = 0,
    ) -> None:
        self.target: Addr = (target[0], target[1])
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((contract.HOST, 0))
        self.enc = Encoder(sysid, compid, key=key, link_id=link_id)
        self.mav = self.enc.mav
        self.dec = Decoder(own_sysid=sysid, key=key)

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> Peer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, msg: MavMessage) -> None:
        self.sock.sendto(self.enc.pack(msg), self.target)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.target)

    def recv(
        self,
        types: str | Sequence[str] | None = None,
        timeout: float = 5.0,
        where: Callable[[MavMessage], bool] | None = None,
    ) -> MavMessage | None:
        """The next message of one of ``types`` (str or tuple) satisfying ``where``, or None."""
        if isinstance(types, str):
            types = (types,)
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            r, _, _ = select.select([self.sock], [], [], left)
            if not r:
                return None
            data, _ = self.sock.recvfrom(65536)
            for m in self.dec.decode(data):
                if (types is None or m.get_type() in types) and (where is None or where(m)):
                    return m

    def collect(self, duration: float, types: str | Sequence[str] | None = None) -> list[MavMessage]:
        """Every message (of ``types``) received during ``duration`` seconds."""
        if isinstance(types, str):
            types = (types,)
        out: list[MavMessage] = []
        end = time.monotonic() + duration
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return out
            r, _, _ = select.select([self.sock], [], [], left)
            if not r:
                continue
            data, _ = self.sock.recvfrom(65536)
            out += [m for m in self.dec.decode(data) if types is None or m.get_type() in types]

    def command(
        self, cmd: int, *params: float, timeout: float = 5.0, target_system: int = contract.FIRMWARE_SYSID
    ) -> MavMessage | None:
        """Send COMMAND_LONG and return its COMMAND_ACK (or None)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(target_system, contract.FIRMWARE_COMPID, cmd, 0, *p))
        return self.recv("COMMAND_ACK", timeout, where=lambda m: m.command == cmd)

    def hil_sensor(self, time_usec: float, p: float = 0.0, q: float = 0.0, r: float = 0.0) -> None:
        """Send HIL_SENSOR with body rates p (roll), q (pitch), r (yaw) [rad/s]."""
        self.send(
            self.mav.hil_sensor_encode(
                int(time_usec), 0, 0, -9.81, p, q, r, 0, 0, 0, 1013.0, 0, 0, 20.0, contract.HIL_SENSOR_GYRO_BITS, 0
            )
        )

    def hil_state(
        self,
        time_usec: float,
        roll: float = 0.0,
        pitch: float = 0.0,
        p: float = 0.0,
        q: float = 0.0,
        quat: Sequence[float] | None = None,
    ) -> None:
        quat = quat if quat is not None else contract.quaternion_from_euler(roll, pitch, 0.0)
        self.send(
            self.mav.hil_state_quaternion_encode(int(time_usec), quat, p, q, 0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        )


def _echoes(t_us: int) -> Callable[[MavMessage], bool]:
    """A ``where`` for :meth:`Peer.recv`: the answer to the sensor of ``t_us``."""
    return lambda m: bool(m.time_usec == t_us)


class PlantDriver:
    """A minimal plant in a thread: feeds the firmware HIL_SENSOR + HIL_STATE_QUATERNION bundles.

    Lockstep: one bundle per cycle, the next one as soon as the answer for this ``time_usec``
    arrives (re-sent after ``resend_s`` without one); real time: one bundle per period on the
    wall clock, answers collected as they come. Records the wall time of every answer, so a
    test or an attack script can see the longest gap (a stalled loop) and count answers.
    Optionally sends ``after_each`` from a second socket after every bundle (a hostile
    process on the HIL port).

    Parameters
    ----------
    hil : (str, int)
        The firmware's HIL address.
    lockstep : bool
        The firmware's mode.
    rate_hz : float
        Cycle rate (simulation time in lockstep, wall clock in real time) [Hz].
    key : bytes, optional
        Sign the bundles (and verify the answers) with this MAVLink 2 key.
    after_each : bytes, optional
        A datagram an extra socket sends to the HIL port after every bundle.
    """

    def __init__(
        self,
        hil: Addr,
        *,
        lockstep: bool = True,
        rate_hz: float = 400.0,
        key: bytes | None = None,
        after_each: bytes | None = None,
        resend_s: float = 0.02,
    ) -> None:
        self.peer = Peer(hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID, key=key)
        self.intruder = Peer(hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID) if after_each else None
        self.after_each = after_each
        self.lockstep = lockstep
        self.period = 1.0 / rate_hz
        self.resend_s = resend_s
        self.answer_times: list[float] = []  #: wall time [s, monotonic] of each answer
        #: (wall time [s, monotonic], controls[0], controls[1], mode) of each answer
        self.answers: list[tuple[float, float, float, int]] = []
        self.armed_answers = 0
        self.resends = 0
        self.intruder_sent = 0
        self.cycles = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def start(self) -> PlantDriver:
        self._t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._t.join(5.0)
        self.peer.close()
        if self.intruder is not None:
            self.intruder.close()

    def __enter__(self) -> PlantDriver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def intruder_answers(self, timeout: float = 0.2) -> int:
        """HIL_ACTUATOR_CONTROLS that reached the intruder's socket."""
        return 0 if self.intruder is None else len(self.intruder.collect(timeout, "HIL_ACTUATOR_CONTROLS"))

    def max_gap_s(self, since: float = 0.0) -> float:
        """The longest wall time between consecutive answers from the last answer before
        ``since`` [s, monotonic] on (a stall that began just before ``since`` counts)."""
        ts = self.answer_times
        k = next((i for i, t in enumerate(ts) if t >= since), len(ts))
        ts = ts[max(0, k - 1) :]
        return max((b - a for a, b in zip(ts, ts[1:], strict=False)), default=0.0)

    def _bundle(self, t_us: int) -> bytes:
        enc, mav = self.peer.enc, self.peer.mav
        s = mav.hil_sensor_encode(t_us, 0, 0, -9.81, 0.0, 0.0, 0.0, 0, 0, 0, 1013.0, 0, 0, 20.0, 56, 0)
        a = mav.hil_state_quaternion_encode(t_us, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        return enc.pack(s) + enc.pack(a)

    def _send(self, t_us: int) -> None:
        self.peer.send_raw(self._bundle(t_us))
        if self.intruder is not None and self.after_each is not None:
            self.intruder.send_raw(self.after_each)
            self.intruder_sent += 1

    def _note(self, m: MavMessage) -> None:
        t = time.monotonic()
        self.answer_times.append(t)
        self.answers.append((t, float(m.controls[0]), float(m.controls[1]), int(m.mode)))
        if m.mode & contract.MODE_ARMED:
            self.armed_answers += 1

    def _run(self) -> None:
        k = 0
        t0 = time.monotonic()
        while not self._stop.is_set():
            t_us = int(round(k * self.period * 1e6))
            if self.lockstep:
                while not self._stop.is_set():
                    self._send(t_us)
                    m = self.peer.recv("HIL_ACTUATOR_CONTROLS", self.resend_s, where=_echoes(t_us))
                    if m is not None:
                        self._note(m)
                        break
                    self.resends += 1
            else:
                self._send(t_us)
                end = t0 + (k + 1) * self.period
                while (left := end - time.monotonic()) > 0:
                    m = self.peer.recv("HIL_ACTUATOR_CONTROLS", left)
                    if m is not None:
                        self._note(m)
            k += 1
            self.cycles = k
