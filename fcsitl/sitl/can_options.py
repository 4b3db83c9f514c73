"""The CAN actuator bus options of a SITL run: their checks and the two processes' arguments.

The rules are the ones every entry point shares (:mod:`firmware_model.link.can_options`); this
module maps a run's options onto them and onto the firmware's and the plant's command lines
(docs/can.md).
"""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Protocol

from firmware_model.link import can_options, contract

from ..plant import protocol


class CanOptions(Protocol):
    """The CAN fields of :class:`fcsitl.sitl.options.SitlOptions` (what this module reads)."""

    actuator_bus: str
    can_bus: str | None
    can_log_format: str
    can_drop_every: int
    can_drop_status_every: int
    can_wait_ms: float | None
    can_status_timeout_s: float | None
    can_status_off_after: int | None


def free_udp_port(host: str = contract.HOST) -> int:
    """A UDP port free right now (a per-run CAN bus: concurrent runs must not share one)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def can_arguments(opts: CanOptions, spec: str, out: Path) -> tuple[list[str], list[str]]:
    """(firmware argv, plant argv) additions for the CAN actuator bus."""
    fmt = opts.can_log_format
    fw = ["--actuator-bus", "can", "--can-bus", spec, "--can-log", str(out / protocol.firmware_can_log(fmt))]
    pl = ["--actuator-bus", "can", "--can-bus", spec, "--can-log", str(out / protocol.plant_can_log(fmt))]
    if opts.can_drop_every:
        fw += ["--can-drop-every", str(opts.can_drop_every)]
    if opts.can_status_timeout_s is not None:
        fw += ["--can-status-timeout", repr(opts.can_status_timeout_s)]
    if opts.can_drop_status_every:
        pl += ["--can-drop-every", str(opts.can_drop_status_every)]
    if opts.can_wait_ms is not None:
        pl += ["--can-wait-ms", repr(opts.can_wait_ms)]
    if opts.can_status_off_after is not None:
        pl += ["--can-status-off-after", str(opts.can_status_off_after)]
    return fw, pl


def check_can_options(opts: CanOptions) -> None:
    """The CAN options, checked by the rules every entry point shares (firmware_model.link.can_options).

    Raises
    ------
    ValueError
        One line naming the option (the caller turns it into its own error type).
    """
    can_only = [
        name
        for name, given in (
            ("--can-bus", opts.can_bus),
            ("--can-drop-every", opts.can_drop_every),
            ("--can-drop-status-every", opts.can_drop_status_every),
            ("--can-status-off-after", opts.can_status_off_after is not None),
        )
        if given
    ]
    can_options.check_can_options(
        opts.actuator_bus,
        bus_spec=opts.can_bus,
        status_timeout_s=opts.can_status_timeout_s,
        log_format=opts.can_log_format,
        drop_every={"--can-drop-every": opts.can_drop_every, "--can-drop-status-every": opts.can_drop_status_every},
        can_only=can_only,
    )
