"""Link rules that hold with or without a signing key (issue 14 §1, §2; issue 13 §6 FTP).

* a link on a non-loopback address is refused without a key (one line), accepted with one;
* MAVLink 1 frames are refused on both links and counted;
* the plant link is bound to the first sender of an accepted HIL_SENSOR (or ``--hil-peer``):
  a process that sends one garbage byte after each sensor message gets nothing and does not
  take the actuator outputs over (real time, where the firmware sends to its plant peer);
* FTP is answered with a NAK so a ground station falls back to PARAM_REQUEST_LIST at once;
* PARAM_REQUEST_LIST is answered once per interval per peer and streamed; requests beyond a
  peer's reply budget are counted, not answered; garbage earns no telemetry;
* ``python -m firmware_model --json`` prints the final statistics; ``--help`` has examples.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import time

import pytest

from firmware_model.gcs import admission, ftp
from firmware_model.gcs.param_protocol import PARAM_LIST_INTERVAL_S
from firmware_model.link import contract
from firmware_model.testing import FirmwareProcess, Peer, pi_doc

mavlink = contract.mavlink
pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def pitch_file(tmp_path):
    p = tmp_path / "pi_pitch.json"
    p.write_text(json.dumps(pi_doc(0.5, 2.0, axis="pitch")))
    return str(p)


def _run(args, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "firmware_model", *args], capture_output=True, text=True, timeout=timeout
    )


# ------------------------------------------------------------------------- bind addresses
@pytest.mark.slow
def test_non_loopback_link_needs_a_key(tmp_path, pitch_file):
    for flag in ("--gcs", "--hil"):
        r = _run(["--coeffs", pitch_file, flag, "0.0.0.0:0", "--duration", "0.1"])
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
        assert flag in r.stderr and "--signing-key" in r.stderr
    key = tmp_path / "fw.key"
    fd = os.open(key, os.O_WRONLY | os.O_CREAT, 0o600)
    os.write(fd, os.urandom(32))
    os.close(fd)
    with FirmwareProcess(["--coeffs", pitch_file, "--gcs", "0.0.0.0:0", "--signing-key", str(key)]) as fw:
        assert fw.gcs is not None and fw.gcs[0] == "0.0.0.0"  # explicit address and a key: allowed


# ------------------------------------------------------------------------- MAVLink 1
@pytest.mark.slow
def test_mavlink1_is_refused_on_both_links(tmp_path, pitch_file):
    stats = tmp_path / "stats.json"
    with FirmwareProcess(["--coeffs", pitch_file, "--stats-file", str(stats)]) as fw:
        gcs = Peer(fw.gcs)
        sim = Peer(fw.hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID)
        v1 = gcs.mav.param_request_read_encode(1, 1, b"SP_RATE_MAX", -1).pack(gcs.mav, force_mavlink1=True)
        gcs.send_raw(v1)
        assert gcs.recv("PARAM_VALUE", 0.5) is None
        s = sim.mav.hil_sensor_encode(0, 0, 0, -9.81, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 56, 0)
        sim.send_raw(s.pack(sim.mav, force_mavlink1=True))
        assert sim.recv("HIL_ACTUATOR_CONTROLS", 0.5) is None
        gcs.send(gcs.mav.param_request_read_encode(1, 1, b"SP_RATE_MAX", -1))  # MAVLink 2: answered
        assert gcs.recv("PARAM_VALUE", 5.0) is not None
    st = json.loads(stats.read_text())
    assert st["comm"]["mavlink1"] == 2 and st["gcs"]["refused"]["mavlink1"] == 1


# ------------------------------------------------------------------------- HIL peer binding
@pytest.mark.slow
def test_garbage_after_each_sensor_cannot_hijack_the_plant_link(tmp_path, pitch_file):
    """Issue 14: one garbage byte sent to the HIL port after each sensor message redirected the
    real-time firmware's actuator output to the sender (the plant got 0 of ~800 answers)."""
    stats = tmp_path / "stats.json"
    args = ["--coeffs", pitch_file, "--realtime", "--stats-file", str(stats)]
    with FirmwareProcess(args) as fw:
        plant = Peer(fw.hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID)
        attacker = Peer(fw.hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID)
        for p in (plant, attacker):  # room for every answer even if this process is descheduled
            p.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        got = garbage = 0
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < 1.5:
            plant.hil_sensor(k * 2500)
            plant.hil_state(k * 2500)
            attacker.send_raw(b"\x00")
            garbage += 1
            got += len(plant.collect(0.0025, "HIL_ACTUATOR_CONTROLS"))
            k += 1
    # the firmware has stopped: what it sent is in the two sockets' buffers
    got += len(plant.collect(0.3, "HIL_ACTUATOR_CONTROLS"))
    stolen = attacker.collect(0.3, "HIL_ACTUATOR_CONTROLS")
    st = json.loads(stats.read_text())
    assert stolen == []
    assert st["hil"]["peer"] == f"{plant.sock.getsockname()[0]}:{plant.sock.getsockname()[1]}"
    assert st["comm"]["hil_foreign_datagrams"] == garbage  # every garbage datagram counted
    assert got == st["hil"]["actuator_tx"] > 0  # every answer went to the plant
    assert st["failsafes"] == 0


def test_hil_peer_option_fixes_the_plant_address(tmp_path, pitch_file):
    with Peer(("127.0.0.1", 9), sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID) as plant:
        host, port = plant.sock.getsockname()
        with FirmwareProcess(["--coeffs", pitch_file, "--hil-peer", f"{host}:{port}"]) as fw:
            plant.target = fw.hil
            first = Peer(fw.hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID)
            first.hil_sensor(0)  # an impostor speaking first is not heard
            first.hil_state(0)
            assert first.recv("HIL_ACTUATOR_CONTROLS", 0.5) is None
            plant.hil_sensor(0)
            plant.hil_state(0)
            assert plant.recv("HIL_ACTUATOR_CONTROLS", 5.0) is not None


# ------------------------------------------------------------------------- FTP
def _ftp_request(seq, opcode, name=b""):
    hdr = struct.pack("<HBBBBBBI", seq, 0, opcode, len(name), 0, 0, 0, 0)
    return list(hdr + name + bytes(251 - len(hdr) - len(name)))


def test_ftp_is_answered_with_a_nak_then_the_parameter_list_works(pitch_file):
    with FirmwareProcess(["--coeffs", pitch_file]) as fw:
        gcs = Peer(fw.gcs)
        t0 = time.monotonic()
        gcs.send(gcs.mav.file_transfer_protocol_encode(0, 1, 1, _ftp_request(41, 4, b"@PARAM/param.pck")))
        m = gcs.recv("FILE_TRANSFER_PROTOCOL", 5.0)
        assert m is not None
        seq, _session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(m.payload))
        assert (seq, opcode, size, req_opcode) == (42, ftp.OP_NAK, 1, 4)
        assert m.payload[12] == ftp.ERR_UNKNOWN_COMMAND
        assert m.target_system == contract.GCS_SYSID and m.target_component == contract.GCS_COMPID
        # the fallback a ground station then takes: every parameter, streamed
        gcs.send(gcs.mav.param_request_list_encode(1, 1))
        got = {}
        while True:
            v = gcs.recv("PARAM_VALUE", 5.0)
            assert v is not None, f"{len(got)} parameters"
            got[v.param_index] = v
            if len(got) == v.param_count:
                break
        assert time.monotonic() - t0 < 5.0
        # responses from a peer (ACK / NAK opcodes) are never answered
        gcs.send(gcs.mav.file_transfer_protocol_encode(0, 1, 1, _ftp_request(7, ftp.OP_NAK)))
        assert gcs.recv("FILE_TRANSFER_PROTOCOL", 0.5) is None


def test_nak_payload_layout():
    assert ftp.nak_payload(bytes(5)) is None  # shorter than the FTP header
    p = ftp.nak_payload(_ftp_request(0xFFFF, 15))
    assert len(p) == ftp.PAYLOAD_LEN and struct.unpack_from("<HBBBB", bytes(p)) == (0, 0, ftp.OP_NAK, 1, 15)


# ------------------------------------------------------------------------- reply budgets
def _one_list(gcs, timeout):
    """Every PARAM_VALUE of one list answer (None if none starts within ``timeout``) and when
    its first one arrived [s, monotonic]."""
    first = gcs.recv("PARAM_VALUE", timeout)
    if first is None:
        return None, None
    t = time.monotonic()
    got = {first.param_index}
    while len(got) < first.param_count:
        m = gcs.recv("PARAM_VALUE", 5.0)
        assert m is not None, f"the list stopped after {len(got)} of {first.param_count}"
        got.add(m.param_index)
    return got, t


@pytest.mark.slow
def test_parameter_list_once_per_interval_and_streamed(tmp_path, pitch_file):
    stats = tmp_path / "stats.json"
    with FirmwareProcess(["--coeffs", pitch_file, "--stats-file", str(stats)]) as fw:
        gcs = Peer(fw.gcs)
        req = gcs.enc.pack(gcs.mav.param_request_list_encode(1, 1))
        t_sent = time.monotonic()
        gcs.send_raw(req * 10)  # ten requests in one datagram: one list
        got, _ = _one_list(gcs, 5.0)
        assert got is not None and sorted(got) == list(range(len(got)))
        assert gcs.recv("PARAM_VALUE", 0.3) is None  # and only one
        tries = 0
        second = t_second = None
        while second is None and tries < 20:  # ask again until the interval has passed
            gcs.send_raw(req)
            tries += 1
            second, t_second = _one_list(gcs, 0.3)
        assert second == got
        # causality, not timing luck: the firmware started list 1 after t_sent and list 2 at
        # least PARAM_LIST_INTERVAL_S after list 1
        assert t_second - t_sent >= PARAM_LIST_INTERVAL_S
    st = json.loads(stats.read_text())
    assert st["gcs"]["param_lists_answered"] == 2
    assert st["gcs"]["param_lists_limited"] == 9 + (tries - 1)


@pytest.mark.slow
def test_requests_beyond_the_reply_budget_are_counted_not_answered(tmp_path, pitch_file):
    stats = tmp_path / "stats.json"
    n = 3 * admission.REQUEST_BURST
    with FirmwareProcess(["--coeffs", pitch_file, "--stats-file", str(stats)]) as fw:
        gcs = Peer(fw.gcs)
        read = gcs.mav.param_request_read_encode(1, 1, b"SP_RATE_MAX", -1)
        data = b"".join(gcs.enc.pack(read) for _ in range(n))
        gcs.send_raw(data)
        answers = gcs.collect(1.0, "PARAM_VALUE")
    st = json.loads(stats.read_text())
    limited = st["gcs"]["rate_limited"]
    # the burst plus what the rate refilled while the datagram was worked off
    assert admission.REQUEST_BURST <= len(answers) < n and len(answers) + limited == n


@pytest.mark.slow
def test_garbage_earns_no_telemetry(pitch_file):
    with FirmwareProcess(["--coeffs", pitch_file]) as fw:
        noise = Peer(fw.gcs)
        noise.send_raw(b"\x01\x02\x03" * 20)
        assert noise.recv(None, 1.5) is None  # heartbeats go to peers that sent a valid message
        talker = Peer(fw.gcs)
        talker.send(talker.mav.heartbeat_encode(6, 8, 0, 0, 0, 3))
        assert talker.recv("HEARTBEAT", 3.0) is not None


# ------------------------------------------------------------------------- command line
def test_json_output_and_help_examples(pitch_file):
    r = _run(["--coeffs", pitch_file, "--duration", "0.3", "--json"])
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("READY ")
    st = json.loads("\n".join(lines[1:]))
    assert st["schema"] == "firmware_model.stats" and st["exit"] == "duration"
    assert " stop " in r.stderr  # the event log went to stderr
    h = _run(["--help"])
    assert h.returncode == 0 and "examples:" in h.stdout
    for opt in ("--json", "--signing-key", "--allow-unsigned-readonly", "--hil-peer"):
        assert opt in h.stdout
