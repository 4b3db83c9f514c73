"""The simulator's own ground-station socket to the firmware's GCS port (setpoints, arming, sweeps).

Part of the plant simulator (:mod:`.sim`): the setpoints of a scenario go to the firmware's GCS
port with a barrier, the arming poll asks for a HEARTBEAT, and a scenario's ``sysid`` event
(:mod:`fcsitl.sysid_sweep`) becomes the SID_* parameters and ``MAV_CMD_DO_SET_MODE`` with its
barrier before the cycle's sensor.
"""

from __future__ import annotations

import hashlib
import select
import socket
import time

from firmware_model.control.sysid import CUSTOM_MODE
from firmware_model.link import contract, fastpath, signing
from firmware_model.link.contract import mavlink

from ..scenario import Sweep
from . import mavfast as mf


class GcsSide:
    """The simulator's own ground-station socket to the firmware's GCS port.

    Used for the scenario setpoints while the firmware takes ``SET_ATTITUDE_TARGET`` only from
    ground stations: the setpoint goes in one datagram with a ``PARAM_REQUEST_READ`` (index 0),
    and the simulator waits for the ``PARAM_VALUE`` answer before it sends the cycle's
    ``HIL_SENSOR`` - the firmware handles a datagram's messages in order, so the setpoint is in
    place for exactly that cycle (deterministic in lockstep).
    """

    def __init__(self, addr: tuple[str, int], bind_host: str = contract.HOST, key: bytes | None = None):
        self.addr = addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((bind_host, 0))
        self.sock.connect(addr)
        self.address = self.sock.getsockname()  #: this side's (host, port), as the firmware sees it
        self.framer = mf.Framer(contract.GCS_SYSID, contract.SIM_COMPID)
        self.mav = mavlink.MAVLink(None, srcSystem=contract.GCS_SYSID, srcComponent=contract.SIM_COMPID)
        self.mav.robust_parsing = True
        self.parser = signing.SecureMAVLink(None)
        self.parser.robust_parsing = True
        self.signer = None
        self.sweep_attempts = 0  #: SID_* datagrams sent (the verdict's planned parameter changes)
        if key is not None:  # sign what goes out (one clock for every frame), take only what is signed
            signing.setup_receiver(self.parser, key)
            self.signer = fastpath.FrameSigner(hashlib.sha256(key), signing.now_timestamp)

    def _pack(self, msg) -> bytes:
        raw = msg.pack(self.mav)
        return raw if self.signer is None else self.signer.sign(raw)

    def close(self) -> None:
        self.sock.close()

    def _send(self, data: bytes) -> None:
        try:
            self.sock.send(data)
        except ConnectionRefusedError:
            pass

    def _wait(self, pred, timeout: float):
        deadline = time.perf_counter() + timeout
        while True:
            rem = deadline - time.perf_counter()
            if rem <= 0:
                return None
            r, _, _ = select.select((self.sock,), (), (), rem)
            if not r:
                return None
            try:
                data = self.sock.recv(65536)
            except ConnectionRefusedError:
                continue
            for m in self.parser.parse_buffer(data) or ():
                if pred(m):
                    return m

    def barrier_request(self) -> bytes:
        msg = self.mav.param_request_read_encode(contract.FIRMWARE_SYSID, contract.FIRMWARE_COMPID, b"", 0)
        return self._pack(msg)

    def send_setpoint(self, frame: bytes, tries: int = 10, timeout: float = 0.2) -> bool:
        """Send a setpoint frame and wait until the firmware has handled it."""
        for _ in range(tries):
            req = self.barrier_request()  # signed afresh on every try (a re-sent frame is a replay)
            self._send((frame if self.signer is None else self.signer.sign(frame)) + req)
            if self._wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == 0, timeout) is not None:
                return True
        return False

    def armed(self, timeout: float = 0.05) -> bool | None:
        """Ask for a HEARTBEAT (MAV_CMD_REQUEST_MESSAGE); its armed flag, or None without answer."""
        msg = self.mav.command_long_encode(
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
        self._send(self._pack(msg))
        hb = self._wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == contract.FIRMWARE_SYSID, timeout)
        if hb is None:
            return None
        return bool(hb.base_mode & contract.MODE_ARMED)

    def start_sweep(self, sw: Sweep, tries: int = 10, timeout: float = 0.2) -> bool:
        """The sweep's SID_* parameters and ``MAV_CMD_DO_SET_MODE`` (custom mode 25) in one
        datagram, then the barrier: True once the firmware has handled them and accepted the
        mode (its COMMAND_ACK), so the sweep starts before this cycle's sensor."""
        from ..sysid_sweep import sweep_params

        ints = {"SID_AXIS"}
        for attempt in range(tries):
            msgs = [
                self.mav.param_set_encode(
                    contract.FIRMWARE_SYSID,
                    contract.FIRMWARE_COMPID,
                    name.encode(),
                    value,
                    mavlink.MAV_PARAM_TYPE_INT32 if name in ints else mavlink.MAV_PARAM_TYPE_REAL32,
                )
                for name, value in sweep_params(sw).items()
            ]
            msgs.append(
                self.mav.command_long_encode(
                    contract.FIRMWARE_SYSID,
                    contract.FIRMWARE_COMPID,
                    mavlink.MAV_CMD_DO_SET_MODE,
                    0,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    CUSTOM_MODE,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
            self._send(b"".join(self._pack(m) for m in msgs) + self.barrier_request())
            self.sweep_attempts += 1
            ack = self._wait(
                lambda m: m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_DO_SET_MODE, timeout
            )
            if ack is None:
                continue
            again = attempt > 0 and ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # on since the last try
            if ack.result != mavlink.MAV_RESULT_ACCEPTED and not again:
                return False
            if self._wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == 0, timeout) is not None:
                return True
        return False


__all__ = ["GcsSide"]
