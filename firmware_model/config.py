"""What one firmware instance is told to do: the runtime's configuration (the command line fills it).

:class:`firmware_model.runtime.Firmware` takes a :class:`Config`; ``python -m firmware_model``
builds one from its arguments (docs/firmware.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .control.chain import MODE_ATTITUDE
from .interfaces import Addr
from .link import contract
from .link.can_options import STATUS_TIMEOUT_S, BusConfig
from .rtsched import DEFAULT_PRIORITY


@dataclass
class Config:
    """Runtime configuration (what the command line sets)."""

    coeff_files: list[str]
    lockstep: bool = True
    rate_hz: float | None = None
    hil: Addr = (contract.HOST, contract.HIL_PORT)
    gcs: Addr = (contract.HOST, contract.GCS_PORT)
    gcs_peers: list[Addr] = field(default_factory=list)
    params_file: str | None = None
    mode: int = MODE_ATTITUDE
    scenario: str = "hold"
    auto_arm: bool = False
    stats_file: str | None = None
    duration_s: float | None = None
    anti_windup: bool = True
    #: CAN actuator bus (docs/can.md), or None for MAVLink only
    can_bus: BusConfig | None = None
    can_log: str | None = None  #: frame log (``.asc`` default, ``.blf`` by suffix)
    can_status_timeout_s: float = STATUS_TIMEOUT_S  #: servo Status silence [s, firmware clock] -> failsafe
    can_drop_every: int = 0  #: fault injection: drop every k-th ArrayCommand frame sent (0: never)
    #: MAVLink 2 signing key (32 bytes): both links refuse unsigned, wrongly signed and replayed
    #: frames and sign what they send (docs/security.md); None: no signing
    signing_key: bytes | None = None
    #: with a key: accept unsigned read-only GCS messages (signing.READ_ONLY_IDS)
    allow_unsigned_readonly: bool = False
    #: the plant's address; None: the first sender of an accepted HIL_SENSOR (then fixed)
    hil_peer: Addr | None = None
    #: ArduPilot DataFlash log file (``.bin``, firmware_model/dataflash.py); None: no log
    dataflash: str | None = None
    #: real time: SCHED_FIFO priority of the loop (firmware_model/rtsched.py); 0: normal scheduling
    rt_priority: int = DEFAULT_PRIORITY
