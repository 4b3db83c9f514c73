"""Supervising the SITL run's processes: start them, read their status lines, stop them.

The firmware (``python -m firmware_model``) and the plant simulator (``python -m fcsitl.plant``)
each run as a :class:`Proc` in its own process group, with SIGTERM on the orchestrator's death;
their command lines are built here from the run's options; the flight is awaited here (the
plant's ``DONE`` line), and the detached figure renderer is started here. Nothing here talks
MAVLink (:mod:`.handshake`) or writes the summary (:mod:`.outputs`, :mod:`.summary`).
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from firmware_model.link import contract

from ..plant import protocol
from ..plant.protocol import parse_status_line
from .options import ADAPTIVE_TIMEOUT_MAX_MS, SitlError, SitlOptions
from .signals import STOP_SIGNALS


def _libc_prctl():
    """libc's prctl, resolved in the parent (no dlopen after fork)."""
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl
    except Exception:
        return None


_PRCTL = _libc_prctl() if sys.platform.startswith("linux") else None


def _child_setup():
    """Runs in the child between fork and exec, with the stop signals blocked since the fork
    (:class:`Proc`): their dispositions back to the default (not the orchestrator's Python handler,
    which would raise KeyboardInterrupt inside the fork's own Python code and print a traceback),
    SIGTERM when the orchestrator dies, then unblocked. A ^C that reached the child before it left
    the orchestrator's process group ends it here, before exec (the orchestrator stops in order)."""
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_DFL)
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


class Proc:
    """A child process whose stdout lines are collected by a thread."""

    def __init__(self, name: str, argv: list[str], stderr, cwd=None, *, stdin_pipe: bool = False, keep_fds=()):
        self.name = name
        self.argv = argv
        # the stop signals blocked across the fork: the child unblocks them in _child_setup, after
        # giving them their default dispositions; here a signal waits until Popen has returned
        old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            self.p = subprocess.Popen(
                argv,
                stdout=subprocess.PIPE,
                stderr=stderr,
                stdin=subprocess.PIPE if stdin_pipe else subprocess.DEVNULL,
                text=True,
                bufsize=1,
                cwd=cwd,
                preexec_fn=_child_setup,
                process_group=0,  # a terminal's ^C reaches the orchestrator only; it stops the children in order
                pass_fds=tuple(keep_fds),
            )
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        self.lines: queue.Queue = queue.Queue()
        self.all_lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    @property
    def pid(self) -> int:
        return self.p.pid

    def _read(self):
        for line in self.p.stdout:
            line = line.rstrip("\n")
            self.all_lines.append(line)
            self.lines.put(line)
        self.lines.put(None)

    def poll(self):
        return self.p.poll()

    def send_line(self, line: str) -> None:
        """One line on the child's stdin (then closed)."""
        assert self.p.stdin is not None, f"{self.name} was started without a stdin pipe"
        try:
            self.p.stdin.write(line + "\n")
            self.p.stdin.close()
        except (BrokenPipeError, OSError):
            pass  # it died: its exit is noticed by the next wait

    def wait_line(self, prefix: str, timeout: float) -> str:
        """The next stdout line starting with ``prefix``; SitlError on exit or time-out."""
        deadline = time.monotonic() + timeout
        while True:
            rem = deadline - time.monotonic()
            if rem <= 0:
                raise SitlError(f"{self.name} did not print {prefix!r} within {timeout:g} s")
            try:
                line = self.lines.get(timeout=min(rem, 0.2))
            except queue.Empty:
                continue
            if line is None:
                code = self.p.wait()
                raise SitlError(f"{self.name} exited with code {code} before printing {prefix!r}")
            if line.startswith(prefix):
                return line

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, wait, then SIGKILL. Returns the exit code."""
        if self.p.poll() is None:
            try:
                self.p.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5.0)
        self._t.join(1.0)
        return self.p.returncode

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(5.0)


def proc_cpu_s(pid: int) -> float | None:
    """CPU time (user + system) of a live process [s], from /proc (None where unavailable)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def process_age_s() -> float | None:
    """Seconds since this process started (Linux /proc; None elsewhere): the interpreter's and
    the imports' time before :func:`run_sitl` is called."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return None


def firmware_argv(
    opts: SitlOptions,
    files: dict[str, Path],
    mode: str,
    out: Path,
    gcs_fwd: tuple[str, int] | None,
    can_args: list[str],
) -> list[str]:
    """The firmware's command line (``mode``: the scenario's, rate or attitude)."""
    argv = [
        sys.executable,
        "-m",
        "firmware_model",
        "--coeffs",
        ",".join(str(files[a]) for a in files),
        "--realtime" if opts.realtime else "--lockstep",
        "--hil",
        f"{contract.HOST}:0",
        "--gcs",
        f"{contract.HOST}:0",
        "--mode",
        mode,
        "--stats-file",
        str(out / protocol.FIRMWARE_STATS),
        "--log",
        str(out / protocol.FIRMWARE_LOG),
    ]
    if opts.dataflash:
        argv += ["--dataflash", str(out / protocol.FLIGHT_BIN)]
    if gcs_fwd is not None:
        argv += ["--gcs-peer", f"{gcs_fwd[0]}:{gcs_fwd[1]}"]
    if opts.signing_key:
        argv += ["--signing-key", str(opts.signing_key)]
    return argv + can_args


def plant_argv(opts: SitlOptions, loop_rate_hz: float, out: Path, can_args: list[str]) -> list[str]:
    """The plant's command line; the firmware's addresses come later on its stdin."""
    timeout = ["--timeout-ms", repr(opts.timeout_ms)]
    if opts.timeout_ms is None:
        timeout = ["--timeout-ms", repr(ADAPTIVE_TIMEOUT_MAX_MS), "--adaptive-timeout"]
    argv = [
        sys.executable,
        "-m",
        "fcsitl.plant",
        "--addresses-from-stdin",
        "--setpoint-link",
        opts.setpoint_link,
        "--scenario",
        str(opts.scenario),
        "--seed",
        str(opts.seed),
        "--loss",
        repr(opts.loss_pct),
        "--out",
        str(out),
        "--wait-arm",
        str(opts.start_timeout_s),
        *timeout,
        "--rate",
        repr(loop_rate_hz),
        "--connect-timeout",
        repr(max(10.0, opts.start_timeout_s)),
    ]
    if opts.airframe:
        argv += ["--airframe", str(opts.airframe)]
    if opts.realtime:
        argv.append("--realtime")
    if opts.bundle:
        argv.append("--bundle")
    if opts.progress:
        argv.append("--progress")
    if opts.signing_key:
        argv += ["--signing-key", str(opts.signing_key)]
    return argv + can_args + opts.extra_plant_args


def flight_limit_s(opts: SitlOptions, duration_s: float) -> float:
    """Wall-clock limit of the flight [s] (``duration_s``: the scenario's)."""
    return opts.flight_timeout_s or max(60.0, duration_s * (3.0 if opts.realtime else 2.0) + 30.0)


def wait_done(fw: Proc, plant: Proc, limit: float) -> tuple[dict[str, str] | None, str | None]:
    """Wait for the plant's DONE line (or its exit, or the firmware's death).

    Returns ``(done, event)``: the parsed DONE line (None: no complete flight) and what went
    wrong, if anything (the firmware died). SitlError when the flight exceeds ``limit`` [s].
    """
    deadline = time.monotonic() + limit
    while True:
        try:
            line = plant.lines.get(timeout=0.1)
        except queue.Empty:
            line = ""
        if line is None:  # plant stdout closed: it exited without DONE
            return None, None
        if line.startswith(protocol.DONE):
            return parse_status_line(line), None
        if fw.poll() is not None:
            return None, f"firmware died with exit code {fw.poll()} during the flight"
        if time.monotonic() > deadline:
            raise SitlError(f"the flight did not finish within {limit:g} s of wall time")


def read_plant_files(plant: Proc) -> dict | None:
    """The plant's FILES line (what it wrote, what it could not), once it has exited (None: none)."""
    plant._t.join(2.0)  # its stdout is read to the end
    files = None
    for line in plant.all_lines:
        if line.startswith(protocol.FILES):
            files = protocol.parse_files_line(line)
    return files


def wait_plant(plant: Proc, events: list[str]) -> int:
    """The plant's exit code once it has written its files (stopped after 30 s, said in ``events``)."""
    try:
        return plant.p.wait(30.0)
    except subprocess.TimeoutExpired:
        events.append("plant simulator did not exit after the flight; stopped")
        return plant.stop()


def stop_all(plant: Proc | None, fw: Proc | None) -> None:
    """Stop whatever still runs, the plant first (it writes its files on SIGTERM)."""
    for p in (plant, fw):
        if p is not None and p.poll() is None:
            p.stop(10.0 if p is plant else 5.0)


def processes_summary(plant: Proc | None, fw: Proc | None) -> dict:
    """``summary.json`` ``processes``: pid and exit code of each started process."""
    return {k: {"pid": p.pid, "exit_code": p.poll()} for k, p in (("plant", plant), ("firmware", fw)) if p is not None}


def spawn_figures(out: Path, keep_fds: tuple[int, ...]) -> int:
    """Start the detached figure renderer (``python -m fcsitl.sitl.plots OUT``); its pid. OSError if it cannot start."""
    p = subprocess.Popen(
        [sys.executable, "-m", "fcsitl.sitl.plots", str(out)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # outlives this process; no terminal signal reaches it
        pass_fds=keep_fds,  # the folder stays locked until the figures are written
        close_fds=True,
    )
    return p.pid
