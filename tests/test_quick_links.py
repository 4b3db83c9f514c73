"""Cheap unit tests of the SITL's ground-station link, the firmware's CAN actuator glue and the
linear cross-check of the SITL, in one process.

The tests proper fly two-process SITL runs over these (tests/test_sitl_e2e.py,
tests/test_can_sitl.py, tests/test_signing_sitl.py); these drive the same classes and functions
directly (a fake firmware socket on loopback, python-can's in-process ``virtual`` bus, a PI
controller), so that the quick subset (``pytest -m "not slow"``) exercises every module.
"""

from __future__ import annotations

import json
import socket
import threading
import time
import uuid

import control as ct
import numpy as np
import pytest

from fcsitl.airframe import load_airframe
from fcsitl.models.rate_dynamics import plant_matrices
from fcsitl.plant.can_servo import ServoBusNode
from fcsitl.sitl.crosscheck import closed_loop_impulses, linear_rate_response
from fcsitl.sitl.gcs_link import TLOG_TS, GcsLink
from firmware_model import coeffs as schema
from firmware_model.link import can_bus, contract, signing
from firmware_model.link import dronecan_codec as dc
from firmware_model.link.can_link import CanLink
from firmware_model.link.contract import mavlink
from firmware_model.testing import pi_doc

KEY = bytes(range(32))
WAIT_S = 5.0  #: the longest a loopback datagram is waited for (a deadline, not a delay)


# ------------------------------------------------------------------------- ground-station link
class FakeFirmware:
    """A UDP socket on loopback that plays the firmware's GCS port: answers every COMMAND_LONG
    with an accepted COMMAND_ACK and sends what the test asks for."""

    def __init__(self, key: bytes | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((contract.HOST, 0))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=contract.FIRMWARE_SYSID, srcComponent=contract.FIRMWARE_COMPID)
        if key is not None:
            signing.setup_sender(self.mav, key)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.gcs = None
        self.received: list[str] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    @property
    def addr(self):
        return self.sock.getsockname()

    def _loop(self):
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            self.gcs = peer
            for m in self.parser.parse_buffer(data) or []:
                self.received.append(m.get_type())
                if m.get_type() == "COMMAND_LONG":
                    self.send(self.mav.command_ack_encode(m.command, mavlink.MAV_RESULT_ACCEPTED))

    def send(self, msg, mav=None):
        mav = mav or self.mav
        if mav.signing.sign_outgoing:
            signing.advance_clock(mav)
        self.sock.sendto(msg.pack(mav), self.gcs)

    def close(self):
        self._stop.set()
        self._t.join(1.0)
        self.sock.close()


def _until(cond, what):
    deadline = time.monotonic() + WAIT_S
    while not cond():
        assert time.monotonic() < deadline, what
        time.sleep(0.002)


def test_gcs_link_counts_heartbeats_statustexts_acks_and_logs_everything(tmp_path):
    fw = FakeFirmware()
    tlog = tmp_path / "gcs.tlog"
    link = GcsLink(fw.addr, tlog)
    try:
        _until(lambda: fw.gcs is not None and "HEARTBEAT" in fw.received, "the link's first heartbeat")
        fw.send(
            fw.mav.heartbeat_encode(
                mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC, 129, 0, mavlink.MAV_STATE_CRITICAL
            )
        )
        fw.send(fw.mav.statustext_encode(mavlink.MAV_SEVERITY_CRITICAL, b"Servo status lost: failsafe"))
        _until(lambda: link.heartbeats == 1 and link.statustexts, "the firmware's heartbeat and text")
        ack = link.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HEARTBEAT, timeout=WAIT_S)
        assert ack is not None and ack.command == mavlink.MAV_CMD_REQUEST_MESSAGE
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert link.last_status == mavlink.MAV_STATE_CRITICAL and link.last_base_mode == 129
        assert link.failsafe_seen and link.statustexts == ["Servo status lost: failsafe"]
        assert link.refused == 0 and link.packets == 3
    finally:
        link.close()
        fw.close()
    assert link.tlog_error is None
    # the .tlog: an 8-byte big-endian µs stamp before each frame, sent and received alike
    raw, parser, types, stamps, i = tlog.read_bytes(), mavlink.MAVLink(None), [], [], 0
    while i < len(raw):
        stamps.append(TLOG_TS.unpack_from(raw, i)[0])
        i += TLOG_TS.size
        n = 12 + raw[i + 1] + (13 if raw[i + 2] & 1 else 0)  # MAVLink 2 frame length
        (m,) = parser.parse_buffer(raw[i : i + n])
        types.append((m.get_srcSystem(), m.get_type()))
        i += n
    assert (contract.GCS_SYSID, "HEARTBEAT") in types and (contract.GCS_SYSID, "COMMAND_LONG") in types
    assert [t for s, t in types if s == contract.FIRMWARE_SYSID] == ["HEARTBEAT", "STATUSTEXT", "COMMAND_ACK"]
    assert stamps == sorted(stamps) and abs(stamps[-1] * 1e-6 - time.time()) < 60


def test_signed_gcs_link_refuses_unsigned_and_foreign_frames(tmp_path):
    fw = FakeFirmware(key=KEY)
    link = GcsLink(fw.addr, tmp_path / "gcs.tlog", key=KEY)
    try:
        _until(lambda: fw.gcs is not None, "the link's first heartbeat")
        hb = fw.mav.heartbeat_encode(mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 4)
        unsigned = mavlink.MAVLink(None, srcSystem=contract.FIRMWARE_SYSID, srcComponent=contract.FIRMWARE_COMPID)
        other = mavlink.MAVLink(None, srcSystem=contract.FIRMWARE_SYSID, srcComponent=contract.FIRMWARE_COMPID)
        signing.setup_sender(other, bytes(32))
        fw.send(hb, unsigned)
        fw.send(hb, other)
        _until(lambda: link.refused == 2, "two refusals")
        assert link.heartbeats == 0
        fw.send(hb)  # signed with the link's key
        _until(lambda: link.heartbeats == 1, "the signed heartbeat")
        assert link.signed and link.refused == 2
    finally:
        link.close()
        fw.close()


# ------------------------------------------------------------------------- CAN actuator glue
@pytest.fixture
def can_pair():
    """The firmware's CanLink (Status timeout 50 ms, every 3rd frame dropped) and a servo node,
    on one fresh in-process virtual channel."""
    cfg = can_bus.BusConfig("virtual", f"quick-{uuid.uuid4().hex}")
    link = CanLink.open(cfg, log_path=None, status_timeout_s=0.05, drop_every=3, lockstep=True, period_us=2500.0)
    node = ServoBusNode(can_bus.open_bus(cfg))
    yield link, node
    node.close()
    link.close()


def test_can_link_sends_array_order_outputs_and_watches_status(can_pair):
    """Lockstep: the cycle number is the sensor time over the period; the outputs (array order:
    roll, pitch) reach the servos' actuator ids; Status answers make the bus 'connected', silence
    beyond the timeout makes it 'lost' (failsafe, silent ids named); the report counts the
    deliberately dropped frames."""
    link, node = can_pair
    period_s = 2500e-6
    assert link.ids == tuple(dc.ACTUATOR_ID[a] for a in ("roll", "pitch"))
    events, applied = [], []
    for k in range(6):
        u = (0.25 - 0.01 * k, -0.5 + 0.02 * k)  # roll, pitch
        link.send(time_usec=2500 * k, cycles=0, fw_time=0.0, u=u, armed=True)
        got = node.poll(k)
        applied.append((k, got))
        node.send_status(k, got)
        events.append(link.poll(k * period_s))
    assert "connected" in events and not link.failsafe
    full = [(k, got) for k, got in applied if len(got) == 2]
    assert full  # a cycle whose two frames both arrived
    for k, got in full:
        u = (0.25 - 0.01 * k, -0.5 + 0.02 * k)
        if got == {dc.ACTUATOR_ID["roll"]: dc.quantize(u[0]), dc.ACTUATOR_ID["pitch"]: dc.quantize(u[1])}:
            break
    else:
        raise AssertionError(f"no cycle applied its own commands: {applied}")
    # the servos fall silent: lost after the 50 ms timeout, naming both
    t_last = 5 * period_s
    assert link.poll(t_last + 0.04) is None
    assert link.poll(t_last + 0.06) == "lost" and link.failsafe
    assert set(link.lost_ids) == set(dc.ACTUATOR_IDS) and link.timeout_s == 0.05
    rep = link.report()
    assert rep["fault_dropped"] == link.fault.dropped > 0 and rep["log"] is None
    assert json.dumps(rep)  # the run report is JSON


# ------------------------------------------------------------------------- linear cross-check
@pytest.fixture(scope="module")
def pi_pitch():
    return schema.loads(json.dumps(pi_doc(0.6, 4.0, axis="pitch")))


def test_linear_rate_response_is_python_controls_discrete_closed_loop(pi_pitch):
    """sitl.crosscheck.linear_rate_response: the controller's discrete state space around the
    ZOH-sampled pitch plant equals python-control's feedback interconnection of the same two
    discrete systems (the controls of sample k act from sample k on; no delay)."""
    axis = load_airframe().axis("pitch")
    n = 400
    r = np.where(np.arange(n) >= 20, 0.2, 0.0)
    lin = linear_rate_response(pi_pitch, axis, r)
    dt = pi_pitch.dt
    G = ct.sample_system(ct.ss(*plant_matrices(axis)), dt, method="zoh")
    K = ct.ss(pi_pitch.A, pi_pitch.B, pi_pitch.C, pi_pitch.D, dt)
    T = ct.feedback(G * K, 1)
    y = ct.forced_response(T, T=np.arange(n) * dt, U=r).outputs
    np.testing.assert_allclose(lin["y"], y, rtol=0, atol=1e-10)
    assert np.max(lin["y"]) > 0.2  # the PI overshoots the step


def test_impulse_responses_are_the_responses_to_a_one_sample_error(pi_pitch):
    """closed_loop_impulses: a unit sensor error at sample 0 is a rate-error input of -1 (the same
    loop response as a command of -1 for one sample); a unit error on the applied command is
    python-control's feedback(G, K) driven by a unit pulse (its rate appears one sample later)."""
    axis = load_airframe().axis("pitch")
    n = 200
    h = closed_loop_impulses(pi_pitch, axis, n)
    pulse = np.zeros(n)
    pulse[0] = 1.0
    np.testing.assert_allclose(h["h_sensor"], linear_rate_response(pi_pitch, axis, -pulse)["y"], rtol=0, atol=1e-12)
    dt = pi_pitch.dt
    G = ct.sample_system(ct.ss(*plant_matrices(axis)), dt, method="zoh")
    K = ct.ss(pi_pitch.A, pi_pitch.B, pi_pitch.C, pi_pitch.D, dt)
    y = ct.forced_response(ct.feedback(G, K), T=np.arange(n) * dt, U=pulse).outputs
    np.testing.assert_allclose(h["h_input"], y, rtol=0, atol=1e-12)
    assert h["h_input"][0] == 0.0 and h["h_input"][1] > 0.0
