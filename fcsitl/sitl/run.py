"""``fcsitl sitl``: start the firmware and the plant simulator, fly a scenario, judge it (thin shell).

Sequence (docs/sitl.md); :func:`run_sitl` calls one :class:`SitlRun` step for each, and times
each phase into ``summary.json`` ``run.phases``:

0. ``prepare``: validate the options, load airframe, scenario and user coefficient files (user
   mistakes are refused here, in one line, before anything is created);
   ``open_folder``: make the run folder and lock it (a second run with the same ``--out`` is
   refused in one line), remove a previous run's outputs, write a first ``summary.json``
   (``state: running``); ``load_controllers``: the default designs when no file is given;
1. ``start`` (phase *start*): start ``python -m firmware_model`` and ``python -m fcsitl.plant``
   at once (both import and build in parallel; the plant then reads the firmware's addresses
   from its stdin) and wait for their ``READY`` lines;
2. ``handshake``: open the GCS link (HEARTBEATs, logged to ``gcs.tlog``) and wait for the
   firmware's HEARTBEAT; the plant answers the first lockstep cycle and holds at t = 0 (``HOLD``);
3. ``arm`` with ``MAV_CMD_COMPONENT_ARM_DISARM`` over the GCS link (re-tried while the firmware
   says TEMPORARILY_REJECTED, i.e. its HIL link is not healthy yet);
4. ``fly``: wait for the plant's ``DONE`` line;
5. ``stop``: disarm, stop the firmware with SIGTERM (it writes its stats), wait for the plant's
   files (its ``FILES`` line) - killing either process on a time-out;
6. ``teardown`` (always: both processes stopped) and ``report`` (always): the flight's figures,
   the verdict (:mod:`.verdict`: requirements and interference, the exit code), ``summary.json``;
7. ``figures``: ``response.png`` and ``actuators.png`` (:mod:`.plots`), after ``summary.json``:
   in this process (``figures="wait"``) or in a detached process (``"background"``, the CLI's
   default) that adds them to ``summary.json`` when they are complete.

Every file of the run folder is written under a temporary name and renamed when complete (the
plant's and the firmware's too); a file that cannot be written (full disk) is one line naming
it, and the others stay. SIGINT, SIGTERM and SIGHUP end the run in order: both processes are
stopped (they finish their files), and ``summary.json`` says ``ok: false``, why, and which files
are complete; a second signal while stopping is recorded, not raised. The children run in their
own process groups (a terminal's ^C reaches only this process, which stops them) and get SIGTERM
if this process dies (PR_SET_PDEATHSIG); they hold the folder's lock until they exit.

This module only sequences the steps; each job has its own module (the PX4 module/library
split): :mod:`.options` (the options and their checks; :mod:`.can_options` the CAN bus's),
:mod:`.processes` (starting, watching and stopping the two processes), :mod:`.handshake` (the GCS
link: heartbeat, arming, disarming, the failsafe watch), :mod:`.outputs` (the run folder: lock,
files, ``summary.json`` on disk) and :mod:`.summary` (what goes into ``summary.json``: the
flight's and the run's figures, the verdict).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING

from firmware_model.link import contract

from ..plant import protocol
from ..plant.protocol import parse_status_line
from ..scenario import Scenario
from ..sysid_sweep import planned_sweep_params
from . import handshake, outputs, processes, summary, verdict
from .can_options import can_arguments, free_udp_port
from .gcs_link import TLOG_TS, GcsLink  # noqa: F401 - TLOG_TS re-exported: the .tlog stamp format
from .options import (
    ADAPTIVE_TIMEOUT_MAX_MS,
    FIGURE_MODES,
    SitlError,
    SitlOptions,
    check_axes,
    check_figures_mode,
    check_open_loop_names,
    check_options,
    check_rates,
    default_out_dir,
    resolve_coeffs,
)
from .outputs import LOCK_FILE
from .processes import Proc
from .signals import StopSignals, stop_signals
from .summary import PHASES

if TYPE_CHECKING:
    from ..airframe import Airframe

__all__ = [
    "ADAPTIVE_TIMEOUT_MAX_MS",
    "FIGURE_MODES",
    "LOCK_FILE",
    "PHASES",
    "SitlError",
    "SitlOptions",
    "SitlRun",
    "run_sitl",
]


def run_sitl(opts: SitlOptions) -> tuple[int, dict]:
    """Fly one SITL run. Returns ``(exit_code, summary)``; the summary is also in ``summary.json``.

    The steps are methods of :class:`SitlRun` (module docstring). User mistakes raise
    :class:`SitlError` before anything is created; from the moment the run folder exists a
    ``summary.json`` is always written, even after SIGINT/SIGTERM or a crash of either process.
    """
    check_figures_mode(opts.figures)
    with stop_signals() as sig:
        sig.check()  # a ^C while this was imported
        with sig.deferred():
            run = SitlRun.prepare(opts)
        sig.check()
        run.sig = sig
        with sig.deferred():  # folder, lock and the first summary.json: all or nothing
            run.open_folder()
        try:
            try:
                sig.check()
                with run.phase("start"):
                    run.load_controllers()
                    run.start()
                with run.phase("handshake"):
                    run.handshake()
                with run.phase("arm"):
                    run.arm()
                with run.phase("fly"):
                    run.fly()
                with run.phase("stop"):
                    run.stop()
                sig.check()
            except SitlError as e:
                run.fail(e)
            except KeyboardInterrupt:
                run.interrupt(sig.first or "SIGINT")
            except Exception as e:  # a bug here must not lose the run: report it, then re-raise
                run.crash(e)
                raise
            finally:
                with sig.deferred():
                    run.teardown()
        finally:
            with sig.deferred():
                if sig.received and run.interrupted is None:  # a signal after the flight, while stopping
                    run.interrupt(sig.first or "SIGINT")
                run.close_files()
                run.report()  # (times itself: its phase ends when summary.json is written)
            try:  # after summary.json: a signal now only costs the figures
                sig.check()
                run.figures()
            except KeyboardInterrupt:
                with sig.deferred():
                    run.figures_interrupted()
            finally:
                run.release()
    return run.code, run.summary


@dataclass
class SitlRun:
    """The state of one SITL run, filled in step by step (see :func:`run_sitl`); each step
    calls the module that does its job (module docstring)."""

    opts: SitlOptions
    af: Airframe
    scn: Scenario
    out: Path
    files: dict[str, Path]  #: coefficient file per axis
    gcs_fwd: tuple[str, int] | None = None  #: ground station to forward telemetry to
    summary: dict = field(default_factory=dict)
    #: what went wrong, in order (empty: the run succeeded)
    events: list[str] = field(default_factory=list)
    code: int = 1
    fw: Proc | None = None
    plant: Proc | None = None
    gcs: GcsLink | None = None
    fw_err: IO[str] | None = None
    can_fw_args: list[str] = field(default_factory=list)
    can_plant_args: list[str] = field(default_factory=list)
    ready: dict[str, str] = field(default_factory=dict)  #: the firmware's READY line
    done: dict[str, str] | None = None  #: the plant's DONE line (None: no complete flight)
    fw_cpu0: float | None = None
    t_run: float = 0.0
    req_plan: verdict.RequirementPlan | None = None  #: which requirements judge the flight
    interrupted: str | None = None  #: the signal that interrupted the run (None: not interrupted)
    metrics: dict | None = None  #: axis -> metric arrays of the flown flight (fcsitl.requirements)
    sig: StopSignals | None = None
    lock_fd: int | None = None  #: the run folder's lock (held until this process and the children exit)
    phases: dict[str, float] = field(default_factory=dict)  #: phase -> wall time [s]
    ctl_info: dict = field(default_factory=dict)
    plant_files: dict | None = None  #: the plant's FILES line (written, failed)
    incomplete: dict[str, str] = field(default_factory=dict)  #: file -> why it is not there

    def say(self, msg: str) -> None:
        if self.opts.progress:
            print(f"sitl: {msg}", file=self.opts.log or sys.stderr, flush=True)

    # --- prepare ----------------------------------------------------------------------------

    @classmethod
    def prepare(cls, opts: SitlOptions) -> SitlRun:
        """Validate the options, load airframe, scenario and the user's coefficient files.

        Creates nothing: a user mistake raises :class:`SitlError` (one line) with no folder made.
        """
        from ..airframe import load_airframe
        from ..scenario import check_gyro_range, load_scenario

        age = processes.process_age_s()
        t_run = time.perf_counter()
        check_options(opts)
        af = load_airframe(opts.airframe)
        scn = load_scenario(opts.scenario)
        check_gyro_range(scn, contract.MAX_RATE_RAD_S)
        from ..plant.model import check_plant

        check_plant(af, scn)  # the plant's data (rotor, servo, gyro path) before any process starts
        out = Path(opts.out) if opts.out else default_out_dir(scn.name)
        check_open_loop_names(opts.open_loop)
        files: dict[str, Path] = {}
        if opts.coeffs:
            files = resolve_coeffs(opts, af, out)  # user files: refuse bad ones before creating anything
            check_rates(files, af.loop_rate_hz)  # what is wrong with a file first, then what is missing
            check_axes(files, opts.open_loop)
        elif opts.open_loop:
            raise SitlError(
                f"--open-loop {','.join(opts.open_loop)}: the default controllers fly both axes; "
                "give --coeffs without the open-loop axis's file"
            )
        req_plan = verdict.requirement_plan(scn.requirements_table, opts.open_loop)
        gcs_fwd = None
        if opts.gcs:
            try:
                gcs_fwd = contract.parse_address(opts.gcs)
            except ValueError as e:
                raise SitlError(f"--gcs: {e}") from None
        run = cls(
            opts=opts,
            af=af,
            scn=scn,
            out=out,
            files=files,
            gcs_fwd=gcs_fwd,
            t_run=t_run,
            req_plan=req_plan,
        )
        if age is not None:
            run.phases["launch"] = age  # interpreter start and the orchestrator's imports
        run.summary = summary.initial_summary(opts, af, scn, out, req_plan)
        return run

    # --- the run folder -----------------------------------------------------------------------

    def open_folder(self) -> None:
        """Make and lock the run folder, clear a previous run's outputs, write the first summary.json.

        Raises
        ------
        SitlError
            The folder is in use by another run (refused before anything starts), or cannot be made.
        """
        out = self.out
        self.lock_fd = outputs.lock_folder(out, force=self.opts.force)
        outputs.clear_outputs(out, self.opts.can_log_format)
        self.write_summary()
        self.fw_err = open(out / protocol.FIRMWARE_STDERR, "w")
        if self.opts.actuator_bus == "can":
            can_spec = self.opts.can_bus or f"udp_multicast::{free_udp_port()}"
            self.can_fw_args, self.can_plant_args = can_arguments(self.opts, can_spec, out)
            self.summary["can"] = {"bus": can_spec}

    def release(self) -> None:
        """Give up the folder's lock (the children, if any still run, keep holding it)."""
        if self.lock_fd is not None:
            os.close(self.lock_fd)
            self.lock_fd = None

    def load_controllers(self) -> None:
        """The default designs when no file was given (into ``OUT/coeffs``); the controllers' summary."""
        if not self.opts.coeffs:
            self.files = resolve_coeffs(self.opts, self.af, self.out)
            check_rates(self.files, self.af.loop_rate_hz)
        self.ctl_info.update(summary.controllers_info(self.files))
        self.summary["controllers"] = self.ctl_info

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Time one phase into ``run.phases`` (also when it fails); a signal recorded but not acted
        on (swallowed inside an import) is raised at its end."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.phases[name] = time.perf_counter() - t0
        if self.sig is not None:
            self.sig.check()

    # --- start, handshake, arm, fly ---------------------------------------------------------

    def start(self) -> None:
        """Start the firmware and the plant at once; wait for both READY lines.

        The plant imports and builds its model while the firmware starts; it learns the
        firmware's HIL and GCS addresses on its stdin once the firmware printed them.
        """
        fw_argv = processes.firmware_argv(
            self.opts, self.files, self.scn.mode, self.out, self.gcs_fwd, self.can_fw_args
        )
        plant_argv = processes.plant_argv(self.opts, self.af.loop_rate_hz, self.out, self.can_plant_args)
        with self.sig.deferred() if self.sig is not None else nullcontext():  # a ^C now: after both are known
            self.fw = Proc("firmware", fw_argv, self.fw_err, keep_fds=self._lock_fds())
            self.plant = Proc("plant simulator", plant_argv, None, stdin_pipe=True, keep_fds=self._lock_fds())
        self.say(f"started firmware (pid {self.fw.pid})")
        self.say(f"started plant simulator (pid {self.plant.pid})")
        if self.sig is not None:
            self.sig.check()
        self.ready = parse_status_line(self.fw.wait_line(protocol.READY, self.opts.start_timeout_s))
        self.plant.send_line(f"firmware={self.ready['hil']} firmware_gcs={self.ready['gcs']}")
        self.gcs = handshake.open_gcs(self.out, contract.parse_address(self.ready["gcs"]), self.opts.signing_key)
        self.plant.wait_line(protocol.READY, self.opts.start_timeout_s)

    def handshake(self) -> None:
        """The firmware's first HEARTBEAT on the GCS link, and the plant holding at t = 0 after
        the first cycle."""
        handshake.await_heartbeat(self._fw(), self._gcs(), self.opts.start_timeout_s)
        self.say(f"firmware ready: hil {self.ready['hil']}, gcs {self.ready['gcs']}, heartbeat received")
        self._plant().wait_line(protocol.HOLD, self.opts.start_timeout_s)

    def _lock_fds(self) -> tuple[int, ...]:
        return () if self.lock_fd is None else (self.lock_fd,)

    def arm(self) -> None:
        """Arm over the GCS link, re-tried while the firmware's HIL link is not healthy yet."""
        handshake.arm(self._fw(), self._plant(), self._gcs(), self.opts.start_timeout_s)
        self.say("armed; flying")

    def fly(self) -> None:
        """Wait for the plant's DONE line (or its exit, or the firmware's death)."""
        fw, plant = self._fw(), self._plant()
        self.fw_cpu0 = processes.proc_cpu_s(fw.pid)
        self.done, event = processes.wait_done(fw, plant, processes.flight_limit_s(self.opts, self.scn.duration_s))
        if event is not None:
            self.events.append(event)

    # --- stop -------------------------------------------------------------------------------

    def stop(self) -> None:
        """Disarm and stop the firmware after a complete flight, collect the plant's exit, and
        after a plant failure check that the firmware failed safe. Sets :attr:`code`."""
        fw, plant, gcs = self._fw(), self._plant(), self._gcs()
        if self.done is not None:
            fw_cpu1 = processes.proc_cpu_s(fw.pid)
            if self.fw_cpu0 is not None and fw_cpu1 is not None:
                self.summary["firmware_cpu_s"] = fw_cpu1 - self.fw_cpu0
            if not handshake.disarm(gcs):
                self.events.append("disarm was not acknowledged")
            else:
                self.say("disarmed")
            # stop the firmware now, before its link-loss timeout sees the finished plant
            fw.stop(10.0)
        if self.done is None and fw.poll() is not None and plant.poll() is None:
            plant.stop(10.0)  # the firmware is gone: end the flight now (the plant writes its files)
        pcode = processes.wait_plant(plant, self.events)
        plant_died = self.done is None and not self.events
        self.plant_files = processes.read_plant_files(plant)
        if pcode != 0:
            reason = protocol.EXIT_REASONS.get(pcode, "")
            failed = (self.plant_files or {}).get("failed") or {}
            if pcode == protocol.EXIT_FILES and failed:
                reason = "could not write " + ", ".join(f"{n} ({why})" for n, why in failed.items())
            self.events.append(
                f"plant simulator {'died' if pcode < 0 or plant_died else 'failed'} with exit code {pcode}"
                + (f" ({reason})" if reason else "")
            )
        if (plant_died or pcode != 0) and fw.poll() is None:
            self.events.append(handshake.await_failsafe(fw, gcs))
        fcode = fw.stop(10.0)  # no-op when already stopped
        if fcode not in (0, None):
            self.events.append(f"firmware exited with code {fcode}")
        self.code = 0 if not self.events else 1

    # --- failure and teardown -----------------------------------------------------------------

    def fail(self, e: SitlError) -> None:
        """Record a failed step (with the firmware's last stderr line when it died)."""
        msg = str(e)
        if self.fw is not None and self.fw.poll() not in (None, 0):
            if self.fw_err is not None:
                self.fw_err.flush()
            why = outputs.last_line(self.out / protocol.FIRMWARE_STDERR)
            if why:
                msg += f" ({why})"
        self.events.append(msg)
        self.code = 1

    def interrupt(self, why: str) -> None:
        """Record an interrupt (SIGINT / SIGTERM): the run ends, everything is still reported."""
        self.interrupted = why
        if self.sig is not None:
            self.sig.acknowledge()
        self.say(f"interrupted ({why}); stopping both processes")

    def crash(self, e: BaseException) -> None:
        """An unexpected error of the orchestrator itself: recorded, so the report still says so."""
        self.events.append(f"internal error of fcsitl sitl: {type(e).__name__}: {e}")

    def teardown(self) -> None:
        """Stop whatever still runs (the plant first: it writes its files on SIGTERM), close the
        GCS link and give its .tlog its final name (always, even after an exception)."""
        processes.stop_all(self.plant, self.fw)
        if self.plant is not None and self.plant_files is None:
            self.plant_files = processes.read_plant_files(self.plant)
        self.summary["processes"] = processes.processes_summary(self.plant, self.fw)
        if self.gcs is not None:
            self.summary["gcs_link"] = handshake.gcs_summary(self.gcs)
            self.gcs.close()
            err = handshake.finish_gcs_tlog(self.out, self.gcs)
            if err is not None:
                self.incomplete[protocol.GCS_TLOG] = f"could not be written: {err}"
                self.events.append(f"cannot write {protocol.GCS_TLOG}: {err}")

    def close_files(self) -> None:
        if self.fw_err is not None:
            with outputs.suppress_oserror():
                self.fw_err.close()

    # --- report -----------------------------------------------------------------------------

    def report(self) -> None:
        """The flight's figures, the verdict (requirements, interference), then ``summary.json``."""
        if self.lock_fd is None:  # the folder was never opened: nothing to report into
            return
        t_report = time.perf_counter()
        opts, s = self.opts, self.summary
        outputs.remove_leftovers(self.out, self.incomplete, opts.can_log_format)
        for name, why in ((self.plant_files or {}).get("failed") or {}).items():
            self.incomplete.setdefault(name, f"could not be written: {why}")
        pstats = outputs.read_json(self.out / protocol.PLANT_STATS)
        fstats = outputs.read_json(self.out / protocol.FIRMWARE_STATS)
        try:
            self.metrics = summary.flight_figures(s, self.out, self.af, self.scn, self.files)
        except Exception as e:  # noqa: BLE001 - a broken time series must not lose the report
            self.events.append(f"cannot evaluate {protocol.PLANT_CSV}: {type(e).__name__}: {e}")
        s["run"] = summary.run_figures(pstats, fstats, s.pop("firmware_cpu_s", None))
        if opts.actuator_bus == "can":
            s["can"]["firmware"] = fstats.get("can")
            s["can"]["plant"] = pstats.get("can")
        self.code = summary.judge(
            s,
            req_plan=self.req_plan,
            metrics=self.metrics if self.done is not None else None,
            scn=self.scn,
            run_plan=verdict.RunPlan(
                setpoint_link=opts.setpoint_link,
                planned_servo_failsafe=opts.can_status_off_after is not None,
                planned_params=planned_sweep_params(self.scn, pstats.get("sysid_attempts")),  # a sweep's SID_*
            ),
            pstats=pstats,
            fstats=fstats,
            events=self.events,
            interrupted=self.interrupted,
        )
        s["state"] = "interrupted" if self.interrupted else "done"
        s["files"] = outputs.run_files(self.out, opts.can_log_format)
        s["incomplete"] = dict(self.incomplete)
        s["figures"] = summary.figures_state(opts.figures, self.interrupted, s["files"])
        self.phases["report"] = time.perf_counter() - t_report
        summary.stamp_times(s, self.phases, self.t_run)
        if not self.write_summary():
            self.code = verdict.EXIT_RUN_FAILED
        if self.code in (verdict.EXIT_OK, verdict.EXIT_REQUIREMENT, verdict.EXIT_INTERFERENCE):
            for line in summary.verdict_lines(self.summary, self.code, self.out):
                self.say(line)

    def figures(self) -> None:
        """``response.png`` and ``actuators.png`` after ``summary.json`` (:attr:`SitlOptions.figures`)."""
        if self.lock_fd is None or self.summary.get("figures", {}).get("state") != "pending":
            return
        if self.opts.figures == "wait":
            from .plots import render_run_figures

            t0 = time.perf_counter()
            self.summary = render_run_figures(self.out, self.summary, t0)
            if self.summary["figures"]["state"] != "done":
                self.say(f"figures failed: {self.summary['figures'].get('error')}")
            return
        try:  # background: a detached process adds the figures to summary.json when they are complete
            pid = processes.spawn_figures(self.out, self._lock_fds())
        except OSError as e:
            self.say(f"figures not rendered: {e}")
            return
        self.say(f"figures: rendering in the background (pid {pid}); summary.json lists them when complete")

    def figures_interrupted(self) -> None:
        self.summary["figures"] = {"state": "skipped", "reason": "interrupted while rendering"}
        self.write_summary()

    def write_summary(self) -> bool:
        """``summary.json`` (never partial); False (said on stderr) when it cannot be written."""
        self.summary, ok = outputs.write_summary(self.out, self.summary)
        return ok

    # --- the processes, once started ------------------------------------------------------------

    def _fw(self) -> Proc:
        assert self.fw is not None, "the firmware is not started"
        return self.fw

    def _plant(self) -> Proc:
        assert self.plant is not None, "the plant is not started"
        return self.plant

    def _gcs(self) -> GcsLink:
        assert self.gcs is not None, "the GCS link is not open"
        return self.gcs
