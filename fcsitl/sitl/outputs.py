"""The SITL run folder and its files: the lock, the outputs a run writes, ``summary.json`` on disk.

A run holds its folder with an flock on :data:`LOCK_FILE` (the children inherit it, so it is
held until they exit); a previous run's outputs are removed when a new run takes the folder,
and temporary files left by a writer that died mid-write are removed and listed as incomplete.
Every file is written under a temporary name and renamed when complete (:mod:`fcsitl.plant.protocol`).
"""

from __future__ import annotations

import fcntl
import json
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..plant import protocol
from .options import SitlError

#: the run folder's lock file (flock; the children inherit it, so it is held until they exit)
LOCK_FILE = ".fcsitl-sitl.lock"


def finished_run(out: Path) -> str | None:
    """The state of the finished run in ``out`` (its ``summary.json`` says ``done`` or
    ``interrupted``), or None: no summary, or one still ``running`` (a run that died mid-flight)."""
    doc = read_json(out / protocol.SUMMARY)
    state = doc.get("state") if isinstance(doc, dict) else None
    return state if isinstance(state, str) and state != "running" else None


def lock_folder(out: Path, force: bool = False) -> int:
    """Make and lock the run folder; the lock's file descriptor (holding this process's pid).

    Raises
    ------
    SitlError
        The folder is in use by another run, or holds a finished run and not ``force`` (refused
        before anything starts, nothing touched), or cannot be made.
    """
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise SitlError(f"cannot create the output folder {out}: {e.strerror or e}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = os.read(fd, 64).decode("ascii", "replace").strip() or "?"
        except OSError:
            holder = "?"
        os.close(fd)
        raise SitlError(
            f"--out {out}: another fcsitl sitl run (pid {holder}) is using this folder; "
            "wait for it or choose another --out"
        ) from None
    state = None if force else finished_run(out)
    if state is not None:
        os.close(fd)
        raise SitlError(
            f"--out {out}: a finished run is there (summary.json state {state!r}); choose another --out, "
            "or --force to replace it"
        )
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def write_summary(out: Path, summary: dict) -> tuple[dict, bool]:
    """``summary.json``, written under a temporary name then renamed (never partial).

    Returns the summary as written (NaN and infinities cleaned, :func:`fcsitl.sitl.metrics.clean`)
    and whether it was written: False (said in one line on stderr) when it cannot be.
    """
    from .metrics import clean

    summary = clean(summary)
    text = json.dumps(summary, indent=1) + "\n"
    try:
        protocol.write_atomic(out / protocol.SUMMARY, lambda f: f.write(text))
    except OSError as e:
        print(
            f"fcsitl sitl: cannot write {out / protocol.SUMMARY}: {protocol.oserror_text(e)}",
            file=sys.stderr,
            flush=True,
        )
        return summary, False
    return summary, True


def run_files(out: Path, can_log_format: str) -> dict[str, str]:
    """The files of the run folder that exist, by role."""
    fmt = can_log_format
    return {
        k: str(out / v)
        for k, v in (
            ("firmware_can_log", protocol.firmware_can_log(fmt)),
            ("plant_can_log", protocol.plant_can_log(fmt)),
            ("hil_tlog", protocol.HIL_TLOG),
            ("gcs_tlog", protocol.GCS_TLOG),
            ("csv", protocol.PLANT_CSV),
            ("response_png", protocol.RESPONSE_PNG),
            ("actuators_png", protocol.ACTUATORS_PNG),
            ("plant_stats", protocol.PLANT_STATS),
            ("firmware_stats", protocol.FIRMWARE_STATS),
            ("firmware_log", protocol.FIRMWARE_LOG),
            ("dataflash", protocol.FLIGHT_BIN),
        )
        if (out / v).exists()
    }


#: the outputs a run writes (a previous run's are removed when a new one takes the folder)
def output_names(can_log_format: str) -> tuple[str, ...]:
    fmt = can_log_format
    return (
        protocol.firmware_can_log(fmt),
        protocol.plant_can_log(fmt),
        protocol.HIL_TLOG,
        protocol.GCS_TLOG,
        protocol.PLANT_CSV,
        protocol.RESPONSE_PNG,
        protocol.ACTUATORS_PNG,
        protocol.PLANT_STATS,
        protocol.FIRMWARE_STATS,
        protocol.FIRMWARE_LOG,
        protocol.FIRMWARE_STDERR,
        protocol.FLIGHT_BIN,
        protocol.SUMMARY,
    )


def clear_outputs(out: Path, can_log_format: str) -> None:
    """Remove a previous run's outputs (and their temporary files) from a folder this run now holds."""
    for name in output_names(can_log_format):
        for p in (out / name, Path(protocol.tmp_path(out / name))):
            with suppress_oserror():
                p.unlink()


def remove_leftovers(out: Path, incomplete: dict[str, str], can_log_format: str) -> None:
    """Temporary files a process left when it died mid-write: removed (never mistaken for complete
    files) and listed in ``incomplete`` (name -> why)."""
    for name in output_names(can_log_format):
        tmp = Path(protocol.tmp_path(out / name))
        if tmp.exists():
            with suppress_oserror():
                tmp.unlink()
            incomplete.setdefault(name, "its writer stopped before the file was complete")


@contextmanager
def suppress_oserror() -> Iterator[None]:
    try:
        yield
    except OSError:
        pass


def read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""
