"""The plant simulator's process protocol: its stdout status lines and the run folder's files.

The plant process (:mod:`fcsitl.plant.app`) writes these and the SITL orchestrator
(:mod:`fcsitl.sitl.run`) reads them; both import the names from here (the orchestrator may
import the plant, never the reverse).

Status lines on the plant's stdout, one per event, ``KEYWORD key=value ...``:

* ``READY sim=HOST:PORT firmware=HOST:PORT mode=lockstep|realtime rate_hz=R cycles=N`` once its
  socket is bound;
* ``HOLD waiting for arming`` when it holds at t = 0 until the firmware reports armed;
* ``DONE exit=N cycles=N sim_s=S wall_s=S resends=N lost=N`` when the flight ends (before it
  writes its files);
* ``FILES {"written": [...], "failed": {name: reason}}`` (JSON after the keyword) once its files
  are written (each to a temporary name, renamed when complete: :func:`write_atomic`).

:func:`parse_status_line` reads the ``key=value`` pairs of any of them (and of the firmware's
own ``READY`` line, which has the same shape). The process's exit codes (``EXIT_*``) and the
file names of a run folder are defined here too.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from typing import IO, Any

# --- status lines -------------------------------------------------------------------------

READY = "READY"
HOLD = "HOLD"
DONE = "DONE"
FILES = "FILES"
HOLD_LINE = f"{HOLD} waiting for arming"


def ready_line(sim: tuple[str, int], firmware: tuple[str, int], lockstep: bool, rate_hz: float, cycles: int) -> str:
    """The plant's ``READY`` line: its socket, the firmware's HIL address, the mode and the flight length."""
    return (
        f"{READY} sim={sim[0]}:{sim[1]} firmware={firmware[0]}:{firmware[1]} "
        f"mode={'lockstep' if lockstep else 'realtime'} rate_hz={rate_hz:g} cycles={cycles}"
    )


def done_line(exit_code: int, cycles: int, sim_s: float, wall_s: float, resends: int, lost: int) -> str:
    """The plant's ``DONE`` line: exit code, cycles flown, simulated and wall time [s], link counters."""
    return (
        f"{DONE} exit={exit_code} cycles={cycles} sim_s={sim_s:.3f} wall_s={wall_s:.3f} resends={resends} lost={lost}"
    )


def files_line(written: list[str], failed: dict[str, str]) -> str:
    """The plant's ``FILES`` line: the files it completed and the ones it could not write (why)."""
    return f"{FILES} " + json.dumps({"written": written, "failed": failed})


def parse_files_line(line: str) -> dict[str, Any]:
    """``{"written": [...], "failed": {...}}`` of a ``FILES`` line (empty lists on a malformed one)."""
    try:
        d = json.loads(line[len(FILES) :])
        return {"written": list(d.get("written", [])), "failed": dict(d.get("failed", {}))}
    except (ValueError, AttributeError, TypeError):
        return {"written": [], "failed": {}}


def parse_status_line(line: str) -> dict[str, str]:
    """The ``key=value`` fields of a status line (the keyword and bare words are skipped)."""
    return dict(kv.split("=", 1) for kv in line.split()[1:] if "=" in kv)


# --- exit codes of the plant process ------------------------------------------------------
EXIT_OK = 0
EXIT_USAGE = 2  #: a user mistake on the command line (one line on stderr)
EXIT_NO_FIRMWARE = 3  #: the firmware never answered
EXIT_FIRMWARE_LOST = 4  #: the firmware stopped answering mid-flight
EXIT_ARM_TIMEOUT = 5  #: waited for arming in vain
EXIT_FILES = 6  #: flown, but an output file could not be written (disk full, file size limit)
EXIT_INTERRUPTED = 130  #: SIGINT / SIGTERM (the files are still written)
#: what each failure exit code means, for the orchestrator's report
EXIT_REASONS = {
    EXIT_NO_FIRMWARE: "the firmware never answered",
    EXIT_FIRMWARE_LOST: "the firmware stopped answering",
    EXIT_ARM_TIMEOUT: "arming timed out",
    EXIT_FILES: "could not write its output files",
    EXIT_INTERRUPTED: "stopped",
}


# --- the run folder -------------------------------------------------------------------------
# written by the plant
PLANT_CSV = "plant.csv"  #: time series, one row per cycle (columns: plant.core.COLUMNS)
PLANT_STATS = "plant_stats.json"  #: link statistics and run metadata
HIL_TLOG = "hil.tlog"  #: every HIL packet, timestamped


def plant_can_log(fmt: str) -> str:
    """The plant's CAN frame log (``fmt``: ``asc`` or ``blf``)."""
    return f"plant_can.{fmt}"


# written by the firmware (the orchestrator passes these names on its command line)
FIRMWARE_STATS = "firmware_stats.json"
FIRMWARE_LOG = "firmware.log"
FIRMWARE_STDERR = "firmware.stderr"
FLIGHT_BIN = "flight.bin"  #: the firmware's ArduPilot DataFlash log (--dataflash)


def firmware_can_log(fmt: str) -> str:
    """The firmware's CAN frame log (``fmt``: ``asc`` or ``blf``)."""
    return f"firmware_can.{fmt}"


# written by the orchestrator
GCS_TLOG = "gcs.tlog"
SUMMARY = "summary.json"
RESPONSE_PNG = "response.png"
ACTUATORS_PNG = "actuators.png"
COEFFS_DIR = "coeffs"  #: the default designs, when no coefficient file is given


# --- writing a run folder's files ---------------------------------------------------------
TMP_SUFFIX = ".tmp"  #: a file being written carries this suffix until it is complete


def tmp_path(path: str | os.PathLike) -> str:
    """The temporary name ``path`` is written under until it is complete."""
    return os.fspath(path) + TMP_SUFFIX


def write_atomic(path: str | os.PathLike, write: Callable[[IO], object], *, binary: bool = False) -> None:
    """Write a file under its temporary name with ``write(f)``, then rename it to ``path``.

    Readers see the whole file or none: on any error (a full disk, a file size limit, an
    interrupt) the temporary file is removed and the error raised; an older ``path`` stays.
    """
    tmp = tmp_path(path)
    try:
        with open(tmp, "wb" if binary else "w") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def oserror_text(e: OSError) -> str:
    """A short reason for a failed write (``No space left on device``, ``File too large``)."""
    return e.strerror or str(e)
