"""The options of one ``fcsitl sitl`` run and the checks of what the user gave (before anything is created).

:class:`SitlOptions` is what the command line (or a caller such as a campaign replay) hands to
:func:`fcsitl.sitl.run.run_sitl`; the functions here refuse a user mistake in one line
(:class:`SitlError`) and find the coefficient files to fly. The CAN options' checks are in
:mod:`.can_options`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TextIO

from firmware_model.axes import AXES

from ..errors import FcsitlError
from ..plant import protocol
from .can_options import check_can_options


class SitlError(FcsitlError):
    """The SITL run failed (a process died, did not start, or did not answer)."""


#: the adaptive answer time-out's ceiling [ms] (``timeout_ms=None``)
ADAPTIVE_TIMEOUT_MAX_MS = 100.0
FIGURE_MODES = ("wait", "background", "none")


@dataclass
class SitlOptions:
    coeffs: list[str] | None = None
    #: axes flown without a controller on purpose (an axis without a file is refused otherwise)
    open_loop: list[str] = field(default_factory=list)
    scenario: str = "default"
    seed: int = 0
    airframe: str | None = None
    loss_pct: float = 0.0
    out: str | None = None
    force: bool = False  #: replace a finished run in ``out`` (refused otherwise)
    realtime: bool = False
    dataflash: bool = True  #: the firmware writes flight.bin (ArduPilot DataFlash log, docs/firmware.md)
    gcs: str | None = None  #: forward telemetry to this ground station (firmware --gcs-peer)
    progress: bool = True
    #: the plant's lockstep answer time-out [ms]: a number is fixed; None adapts it to the
    #: measured round trip, at most :data:`ADAPTIVE_TIMEOUT_MAX_MS` (docs/sitl.md)
    timeout_ms: float | None = None
    #: figures after summary.json: "wait" (in this process, before returning), "background"
    #: (a detached process adds them to summary.json when complete) or "none"
    figures: str = "wait"
    bundle: bool = True  #: one datagram per cycle (the firmware decodes every frame of a datagram)
    #: where the plant sends the scenario's SET_ATTITUDE_TARGET: "gcs" (with a barrier, works with
    #: every firmware version) or "hil" (first in the cycle's HIL datagram; needs a firmware that
    #: accepts it on the plant link, docs/mavlink.md)
    setpoint_link: str = "hil"  # SET_ATTITUDE_TARGET in the HIL bundle (the firmware accepts it there)
    start_timeout_s: float = 30.0
    flight_timeout_s: float | None = None  #: wall-clock limit of the flight (default from duration)
    extra_plant_args: list[str] = field(default_factory=list)
    #: MAVLink 2 signing key file for both processes and the GCS link (None: unsigned)
    signing_key: str | None = None
    #: where actuator commands travel: "mavlink" (HIL_ACTUATOR_CONTROLS) or "can" (DroneCAN, docs/can.md)
    actuator_bus: str = "mavlink"
    can_bus: str | None = None  #: bus spec; None: udp_multicast on a free port of this run
    can_log_format: str = "asc"  #: frame logs firmware_can.<fmt> and plant_can.<fmt> ("asc" or "blf")
    can_drop_every: int = 0  #: fault injection: the firmware drops every k-th ArrayCommand frame
    can_drop_status_every: int = 0  #: fault injection: the plant drops every k-th Status frame
    can_wait_ms: float | None = None  #: plant's wait for the cycle's command after the MAVLink answer
    can_status_timeout_s: float | None = None  #: firmware's Status silence before its failsafe
    can_status_off_after: int | None = None  #: fault injection: the plant sends no Status from this cycle on
    log: TextIO | None = None  #: stream for progress lines (default stderr)


def check_options(opts: SitlOptions) -> None:
    """The numeric, CAN and signing-key options (one line, before anything is created)."""
    if not 0.0 <= opts.loss_pct < 100.0:
        raise SitlError(f"--loss must be a percentage in [0, 100), got {opts.loss_pct}")
    if opts.timeout_ms is not None and not opts.timeout_ms > 0:
        raise SitlError(f"--timeout-ms must be > 0, got {opts.timeout_ms}")
    try:
        check_can_options(opts)
    except ValueError as e:
        raise SitlError(str(e)) from None
    load_signing_key(opts.signing_key)  # a bad key file: one line before anything is created


def check_figures_mode(figures: str) -> None:
    if figures not in FIGURE_MODES:
        raise SitlError(f"figures must be one of {', '.join(FIGURE_MODES)}, got {figures!r}")


def load_signing_key(path: str | None) -> bytes | None:
    """The run's MAVLink 2 signing key (docs/security.md); SitlError for a bad key file."""
    if not path:
        return None
    from firmware_model.interfaces import FirmwareError
    from firmware_model.link.signing import load_key

    try:
        return load_key(path)
    except FirmwareError as e:
        raise SitlError(str(e)) from None


def check_open_loop_names(open_loop: list[str]) -> None:
    for a in open_loop:
        if a not in AXES:
            raise SitlError(f"--open-loop: unknown axis {a!r} (axes: {', '.join(AXES)})")


def check_axes(files: dict[str, Path], open_loop: list[str]) -> None:
    """Every axis has a controller, or is flown open-loop on purpose (``--open-loop AXIS``)."""
    for a in AXES:
        if a not in files and a not in open_loop:
            raise SitlError(
                f"no controller for {a}: give its coefficient file in --coeffs, "
                f"or fly it without one on purpose with --open-loop {a}"
            )
        if a in files and a in open_loop:
            raise SitlError(f"--open-loop {a}: {a} has a controller ({files[a]}); drop the file or the option")
    if all(a in open_loop for a in AXES):
        raise SitlError("--open-loop: at least one axis needs a controller")


def check_rates(files: dict[str, Path], loop_rate_hz: float) -> None:
    """Every coefficient file is discretized at the airframe's loop rate."""
    from firmware_model import coeffs as schema

    for f in files.values():
        c = schema.load(f)
        if not schema.rates_match(c.sample_rate_hz, loop_rate_hz):
            raise SitlError(
                f"{f} is designed for {c.sample_rate_hz:g} Hz but the airframe's loop rate is {loop_rate_hz:g} Hz"
            )


def default_out_dir(scenario_name: str) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{stamp}-{scenario_name}"
    p, i = base, 1
    while p.exists():
        i += 1
        p = Path(f"{base}-{i}")
    return p


def resolve_coeffs(opts: SitlOptions, af, out: Path) -> dict[str, Path]:
    """The coefficient files to fly: ``--coeffs`` or the shipped default designs."""
    from firmware_model import coeffs as schema

    if opts.coeffs:
        files: dict[str, Path] = {}
        for f in opts.coeffs:
            c = schema.load(f)  # CoefficientFileError (a ValueError) names the problem
            if c.axis in files:
                raise SitlError(f"two coefficient files for axis {c.axis}: {files[c.axis]} and {f}")
            files[c.axis] = Path(f)
        return files
    from ..design.cache import default_coefficient_files  # designs (python-control) only on a cache miss

    return {k: Path(v) for k, v in default_coefficient_files(out / protocol.COEFFS_DIR, airframe=af).items()}
