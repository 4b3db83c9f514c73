"""The SITL run's GCS link: the handshake, arming and disarming, and the failsafe watch.

The orchestrator talks to the firmware only here, over MAVLink on the GCS port (:class:`GcsLink`,
its ``gcs.tlog``): the first HEARTBEAT asked for, ``MAV_CMD_COMPONENT_ARM_DISARM`` re-tried while
the firmware's HIL link is not healthy yet, the disarm after the flight, and the firmware's
link-loss failsafe awaited when the plant is gone. At the end: the link's figures for
``summary.json`` and the ``.tlog`` renamed once complete.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from firmware_model.link import contract
from firmware_model.link.contract import mavlink

from ..plant import protocol
from .gcs_link import GcsLink
from .options import SitlError, load_signing_key
from .outputs import suppress_oserror
from .processes import Proc


def open_gcs(out: Path, gcs_addr: tuple[str, int], signing_key: str | None) -> GcsLink:
    """Open the GCS link to the firmware at ``gcs_addr`` (its .tlog under a temporary name until it closes)."""
    tlog = protocol.tmp_path(out / protocol.GCS_TLOG)
    return GcsLink(gcs_addr, tlog, key=load_signing_key(signing_key))


def await_heartbeat(fw: Proc, gcs: GcsLink, timeout_s: float) -> None:
    """The firmware's first HEARTBEAT on the GCS link, asked for (MAV_CMD_REQUEST_MESSAGE)
    rather than awaited: its 1 Hz heartbeat would hold the plant at t = 0 that long."""
    deadline = time.monotonic() + timeout_s
    next_ask = 0.0
    while gcs.heartbeats == 0:
        if fw.poll() is not None:
            raise SitlError(f"firmware exited with code {fw.poll()} before its first HEARTBEAT")
        now = time.monotonic()
        if now > deadline:
            raise SitlError("no HEARTBEAT from the firmware on the GCS link")
        if now >= next_ask:
            next_ask = now + 0.2
            gcs.send(
                gcs.mav.command_long_encode(
                    contract.FIRMWARE_SYSID,
                    contract.FIRMWARE_COMPID,
                    mavlink.MAV_CMD_REQUEST_MESSAGE,
                    0,
                    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
        time.sleep(0.005)


def arm(fw: Proc, plant: Proc, gcs: GcsLink, timeout_s: float) -> None:
    """Arm over the GCS link, re-tried while the firmware's HIL link is not healthy yet."""
    deadline = time.monotonic() + timeout_s
    while True:
        a = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, timeout=0.5)
        if a is not None and a.result == mavlink.MAV_RESULT_ACCEPTED:
            break
        if a is not None and a.result not in (mavlink.MAV_RESULT_TEMPORARILY_REJECTED,):
            raise SitlError(
                f"the firmware refused to arm (MAV_RESULT {a.result}): "
                f"{gcs.statustexts[-1] if gcs.statustexts else 'no reason given'}"
            )
        for p in (fw, plant):
            if p.poll() is not None:
                raise SitlError(f"{p.name} died with exit code {p.poll()} before arming")
        if time.monotonic() > deadline:
            raise SitlError("arming timed out")
        time.sleep(0.05)


def disarm(gcs: GcsLink) -> bool:
    """Disarm over the GCS link; whether the firmware acknowledged it."""
    a = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, timeout=1.0)
    return a is not None and a.result == mavlink.MAV_RESULT_ACCEPTED


def await_failsafe(fw: Proc, gcs: GcsLink) -> str:
    """The plant is gone: the firmware must fail safe (link-loss timeout, wall clock). The event line."""
    t_wait = time.monotonic() + contract.HIL_LINK_TIMEOUT_S * 4 + 2.0
    while not gcs.failsafe_seen and time.monotonic() < t_wait and fw.poll() is None:
        time.sleep(0.05)
    return "firmware entered its link-loss failsafe" if gcs.failsafe_seen else "firmware did NOT report a failsafe"


def gcs_summary(gcs: GcsLink) -> dict:
    """``summary.json`` ``gcs_link``: what the link saw."""
    return {
        "packets_rx": gcs.packets,
        "heartbeats": gcs.heartbeats,
        "failsafe_seen": gcs.failsafe_seen,
        "signed": gcs.signed,
        "refused": gcs.refused,
        "statustexts": gcs.statustexts[-20:],
    }


def finish_gcs_tlog(out: Path, gcs: GcsLink) -> str | None:
    """``gcs.tlog`` was written under its temporary name: rename it now that it is complete (the
    link closed). Returns why it could not be written (its temporary file removed), or None."""
    tmp, final = protocol.tmp_path(out / protocol.GCS_TLOG), out / protocol.GCS_TLOG
    err = getattr(gcs, "tlog_error", None)
    if err:
        with suppress_oserror():
            os.unlink(tmp)
        return str(err)
    with suppress_oserror():
        os.replace(tmp, final)
    return None
