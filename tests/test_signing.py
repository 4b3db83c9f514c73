"""MAVLink 2 signing (issue 14 §1): the key file, the parser rules, the fast path, the processes.

* the key file: exactly 32 bytes, a regular file, mode 0600 (``fcsitl keygen`` writes one);
* the firmware's parser (pymavlink's, :class:`firmware_model.link.signing.SecureMAVLink`):
  right key accepted; wrong key, no signature and a replayed frame refused and counted by
  reason; MAVLink 1 refused; a forged far-future timestamp does not lock the real sender out
  (it does with pymavlink's own check, shown);
* the signed struct fast path of the plant link decides exactly like pymavlink and its
  signatures are byte-identical to pymavlink's;
* a firmware process with ``--signing-key`` driven by pymavlink clients with the right key, a
  wrong key, no key and a replay; ``--allow-unsigned-readonly``; a signed plant link.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import subprocess
import sys

import pytest

from firmware_model.interfaces import FirmwareError
from firmware_model.link import contract, fastpath, signing
from firmware_model.link.mavio import Decoder, Encoder
from firmware_model.testing import FirmwareProcess, Peer, pi_doc

mavlink = contract.mavlink
pytestmark = pytest.mark.timeout(120)
KEY = bytes(range(1, 33))
OTHER = bytes(range(101, 133))


def _key_file(path, key=KEY, mode=0o600):
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    os.write(fd, key)
    os.close(fd)
    os.chmod(path, mode)
    return str(path)


# ------------------------------------------------------------------------- key file
def test_key_file_rules(tmp_path):
    assert signing.load_key(_key_file(tmp_path / "ok.key")) == KEY
    cases = {
        "missing": (str(tmp_path / "nope.key"), "cannot open"),
        "short": (_key_file(tmp_path / "short.key", KEY[:31]), "31 bytes"),
        "long": (_key_file(tmp_path / "long.key", KEY + b"\n"), "33 bytes"),
        "world-readable": (_key_file(tmp_path / "open.key", mode=0o644), "chmod 600"),
        "group-readable": (_key_file(tmp_path / "grp.key", mode=0o640), "chmod 600"),
        "directory": (str(tmp_path), "not a regular file"),
    }
    link = tmp_path / "link.key"
    link.symlink_to(tmp_path / "ok.key")
    cases["symlink"] = (str(link), "symbolic link")
    for label, (path, words) in cases.items():
        with pytest.raises(FirmwareError) as e:
            signing.load_key(path)
        msg = str(e.value)
        assert path in msg and "\n" not in msg, label
        assert words in msg, (label, msg)


@pytest.mark.slow
def test_keygen_writes_a_private_key_and_its_passphrase(tmp_path):
    key = tmp_path / "fw.key"
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-m", "fcsitl", "keygen", str(key), "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    passphrase = (tmp_path / "fw.key.passphrase").read_text().strip()
    assert passphrase not in r.stdout and passphrase not in r.stderr  # nothing secret printed
    data = key.read_bytes()
    assert len(data) == signing.KEY_LEN and data == signing.key_from_passphrase(passphrase)
    assert data == hashlib.sha256(passphrase.encode()).digest()  # MAVProxy's passphrase rule
    for p in (key, tmp_path / "fw.key.passphrase"):
        assert p.stat().st_mode & 0o777 == 0o600
    assert out["fingerprint"] == hashlib.sha256(data).hexdigest()[:16]
    assert signing.load_key(key) == data  # the firmware takes it as it is
    again = subprocess.run([sys.executable, "-m", "fcsitl", "keygen", str(key)], capture_output=True, text=True)
    assert again.returncode == 2 and again.stderr.count("\n") == 1 and "--force" in again.stderr
    assert key.read_bytes() == data  # not replaced
    forced = subprocess.run(
        [sys.executable, "-m", "fcsitl", "keygen", str(key), "--force", "--passphrase-stdin"],
        input="my passphrase\n",
        capture_output=True,
        text=True,
        env=env,
    )
    assert forced.returncode == 0, forced.stderr
    assert key.read_bytes() == hashlib.sha256(b"my passphrase").digest()
    assert key.stat().st_mode & 0o777 == 0o600


# ------------------------------------------------------------------------- the parser
def _param_set(enc, value=3.0):
    return enc.pack(enc.mav.param_set_encode(1, 1, b"SP_RATE_MAX", value, mavlink.MAV_PARAM_TYPE_REAL32))


def test_parser_right_wrong_none_replay_and_mavlink1():
    dec = Decoder(key=KEY)
    good = Encoder(contract.GCS_SYSID, contract.GCS_COMPID, key=KEY)
    wrong = Encoder(contract.GCS_SYSID, contract.GCS_COMPID, key=OTHER)
    plain = Encoder(contract.GCS_SYSID, contract.GCS_COMPID)
    frame = _param_set(good)
    assert [m.get_type() for m in dec.decode(frame)] == ["PARAM_SET"]
    assert dec.decode(frame) == [] and dec.replay == 1  # the same bytes again
    assert dec.decode(_param_set(wrong)) == [] and dec.bad_signature == 1
    assert dec.decode(_param_set(plain)) == [] and dec.unsigned == 1
    v1 = plain.mav.param_set_encode(1, 1, b"SP_RATE_MAX", 3.0, 9).pack(plain.mav, force_mavlink1=True)
    assert dec.decode(v1) == [] and dec.mavlink1 == 1
    altered = bytearray(_param_set(good))
    altered[14] ^= 0x01  # a payload byte: CRC recomputed so only the signature catches it
    lay = mavlink.MAVLink_param_set_message
    end = 10 + altered[1]
    crc = fastpath.crc16_extra(bytes(altered[1:end]), bytes((lay.crc_extra,)))
    altered[end], altered[end + 1] = crc & 0xFF, crc >> 8
    assert dec.decode(bytes(altered)) == [] and dec.bad_signature == 2 and dec.bad_data == 0
    assert [m.get_type() for m in dec.decode(_param_set(good, 4.0))] == ["PARAM_SET"]  # still works
    assert dec.errors == dec.refused == 5  # replay 1, bad signature 2, unsigned 1, MAVLink 1 1
    # without a key: signatures ignored (the protocol's rule), MAVLink 1 still refused
    open_dec = Decoder()
    assert [m.get_type() for m in open_dec.decode(_param_set(wrong))] == ["PARAM_SET"]
    assert open_dec.decode(v1) == [] and open_dec.mavlink1 == 1


def test_allow_unsigned_is_per_message_id():
    dec = Decoder(key=KEY, allow_unsigned=signing.READ_ONLY_IDS)
    plain = Encoder(contract.GCS_SYSID, contract.GCS_COMPID)
    read = plain.pack(plain.mav.param_request_read_encode(1, 1, b"SP_RATE_MAX", -1))
    hb = plain.pack(plain.mav.heartbeat_encode(6, 8, 0, 0, 0, 3))
    assert [m.get_type() for m in dec.decode(read + hb)] == ["PARAM_REQUEST_READ", "HEARTBEAT"]
    assert dec.decode(_param_set(plain)) == [] and dec.unsigned == 1
    cmd = plain.pack(plain.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert dec.decode(cmd) == [] and dec.unsigned == 2
    sp = plain.pack(plain.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0))
    assert dec.decode(sp) == [] and dec.unsigned == 3


def test_forged_future_timestamp_does_not_lock_out_the_real_sender():
    """pymavlink records a stream's timestamp before checking the signature; ours does not."""
    good = Encoder(contract.GCS_SYSID, contract.GCS_COMPID, key=KEY)
    forger = Encoder(contract.GCS_SYSID, contract.GCS_COMPID, key=OTHER)
    forger.mav.signing.timestamp = (1 << 48) - 10  # far future, same stream (link 0, sysid, compid)
    forged = forger.mav.param_set_encode(1, 1, b"SP_RATE_MAX", 9.0, 9).pack(forger.mav)
    ours = Decoder(key=KEY)
    plain = mavlink.MAVLink(None)  # pymavlink's own check, for comparison
    plain.robust_parsing = True
    plain.signing.secret_key = KEY
    plain.signing.timestamp = signing.now_timestamp()
    for _ in range(3):
        ours.decode(forged)
        plain.parse_buffer(forged)
    real = _param_set(good)
    assert [m.get_type() for m in ours.decode(real)] == ["PARAM_SET"]
    assert ours.bad_signature == 3 and ours.replay == 0
    got = plain.parse_buffer(real) or []
    assert [m.get_type() for m in got] == ["BAD_DATA"]  # pymavlink: the real sender is locked out


def test_stale_new_stream_is_refused():
    """A recording older than a minute (a new stream far behind our clock) is a replay."""
    old = Encoder(contract.GCS_SYSID, contract.GCS_COMPID, key=KEY)
    old.signed = False  # keep the encoder's clock where we put it
    old.mav.signing.timestamp = signing.now_timestamp() - 2 * signing.NEW_STREAM_WINDOW
    frame = _param_set(old)
    dec = Decoder(key=KEY)
    assert dec.decode(frame) == [] and dec.replay == 1


# ------------------------------------------------------------------------- fast path
def _hil(enc, t, q=0.01):
    s = enc.mav.hil_sensor_encode(t, 0, 0, -9.81, 0.02, q, 0, 0, 0, 0, 0, 0, 0, 0, contract.HIL_SENSOR_GYRO_BITS, 0)
    a = enc.mav.hil_state_quaternion_encode(t, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    return enc.pack(s) + enc.pack(a)


def test_signed_fast_path_decides_like_pymavlink():
    rnd = random.Random(3)
    good = Encoder(contract.SIM_SYSID, contract.SIM_COMPID, key=KEY)
    wrong = Encoder(contract.SIM_SYSID, contract.SIM_COMPID, key=OTHER)
    plain = Encoder(contract.SIM_SYSID, contract.SIM_COMPID)
    fast, ref = Decoder(key=KEY), Decoder(key=KEY)
    counters = ("datagrams", "messages", "bad_data", "unsigned", "bad_signature", "replay", "mavlink1")
    taken = 0
    history = []
    for k in range(400):
        kind = rnd.randrange(6)
        if kind <= 2:
            data = _hil(good, 2500 * k)
        elif kind == 3:
            data = _hil(wrong, 2500 * k)
        elif kind == 4:
            data = _hil(plain, 2500 * k)
        else:
            data = rnd.choice(history) if history else _hil(good, 0)  # a replay
        history.append(data)
        got = fast.decode_hil(data)
        if got is None:
            fm = [m.get_type() for m in fast.decode(data)]
        else:
            taken += 1
            fm = [{fastpath.SENSOR_ID: "HIL_SENSOR", fastpath.STATE_ID: "HIL_STATE_QUATERNION"}[i] for i, _ in got]
        rm = [m.get_type() for m in ref.decode(data)]
        assert fm == rm, (k, kind)
        assert {c: getattr(fast, c) for c in counters} == {c: getattr(ref, c) for c in counters}, (k, kind)
        assert fast.mav.signing.stream_timestamps == ref.mav.signing.stream_timestamps
    assert taken > 150 and ref.replay > 20 and ref.bad_signature > 20 and ref.unsigned > 20


def test_signatures_are_byte_identical_to_pymavlink():
    rnd = random.Random(8)
    kh = hashlib.sha256(KEY)
    for _ in range(200):
        link, ts = rnd.randrange(256), rnd.randrange(1 << 48)
        ref = mavlink.MAVLink(None, contract.SIM_SYSID, contract.SIM_COMPID)
        ref.signing.secret_key, ref.signing.sign_outgoing = KEY, True
        ref.signing.link_id, ref.signing.timestamp = link, ts
        ref.seq = rnd.randrange(256)
        plain = mavlink.MAVLink(None, contract.SIM_SYSID, contract.SIM_COMPID)
        plain.seq = ref.seq
        msg_args = (rnd.randrange(1 << 60), 0, 0, -9.81, rnd.uniform(-1, 1), 0.0, 0, 0, 0, 0, 0, 0, 0, 0, 7, 0)
        want = ref.hil_sensor_encode(*msg_args).pack(ref)
        got = fastpath.sign_frame(plain.hil_sensor_encode(*msg_args).pack(plain), kh, link, ts)
        assert got == want
    # the pre-framed, signed HIL_ACTUATOR_CONTROLS
    fr = fastpath.ActuatorFramer()
    clock = [signing.now_timestamp()]
    fr.enable_signing(kh, lambda: clock[0], link_id=0)
    ref = mavlink.MAVLink(None, contract.FIRMWARE_SYSID, contract.FIRMWARE_COMPID)
    ref.signing.secret_key, ref.signing.sign_outgoing = KEY, True
    for k in range(300):
        ctl = [rnd.uniform(-1, 1) if rnd.random() < 0.5 else 0.0 for _ in range(16)]
        mode = rnd.choice([0, contract.MODE_HIL, contract.MODE_HIL | contract.MODE_ARMED])
        t = rnd.randrange(1 << 40)
        if k % 7 == 0:
            clock[0] += 1000  # the wall clock moves on; otherwise +1 per frame
        got = bytes(fr.pack(t, ctl, mode, contract.FLAG_LOCKSTEP))
        ref.signing.timestamp = fr.timestamp
        ref.seq = k % 256
        want = ref.hil_actuator_controls_encode(t, ctl, mode, contract.FLAG_LOCKSTEP).pack(ref)
        assert got == want, k
    assert Decoder(own_sysid=contract.SIM_SYSID, key=KEY).decode(got)  # and it verifies


# ------------------------------------------------------------------------- the firmware process
@pytest.fixture
def pitch_file(tmp_path):
    p = tmp_path / "pi_pitch.json"
    p.write_text(json.dumps(pi_doc(0.5, 2.0, axis="pitch")))
    return str(p)


def _value(peer, name, timeout=2.0):
    m = peer.recv("PARAM_VALUE", timeout, where=lambda m: m.param_id in (name, name.encode()))
    return None if m is None else m.param_value


@pytest.mark.slow
def test_firmware_refuses_wrong_key_no_key_and_replay(tmp_path, pitch_file):
    key = _key_file(tmp_path / "fw.key")
    stats = tmp_path / "stats.json"
    with FirmwareProcess(["--coeffs", pitch_file, "--signing-key", key, "--stats-file", str(stats)]) as fw:
        good = Peer(fw.gcs, key=KEY)
        wrong = Peer(fw.gcs, key=OTHER)
        none = Peer(fw.gcs)
        for p, v in ((wrong, 7.0), (none, 8.0)):
            p.send(p.mav.param_set_encode(1, 1, b"SP_RATE_MAX", v, mavlink.MAV_PARAM_TYPE_REAL32))
            p.send(p.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0))
        frame = _param_set(good.enc, 3.0)
        good.send_raw(frame)
        assert _value(good, "SP_RATE_MAX") == 3.0  # the signed write is taken (and answered signed)
        good.send_raw(_param_set(good.enc, 4.0))
        assert _value(good, "SP_RATE_MAX") == 4.0
        good.send_raw(frame)  # the recorded 3.0 write, replayed
        ack = good.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HEARTBEAT)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        good.send(good.mav.param_request_read_encode(1, 1, b"SP_RATE_MAX", -1))
        assert _value(good, "SP_RATE_MAX") == 4.0  # the replay changed nothing
        assert wrong.recv(None, 0.5) is None and none.recv(None, 0.5) is None  # no answer, no telemetry
        # a signed plant link: lockstep answers are signed and verify with the key
        sim = Peer(fw.hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID, key=KEY)
        sim.hil_sensor(0)
        sim.hil_state(0)
        ans = sim.recv("HIL_ACTUATOR_CONTROLS", 5.0)
        assert ans is not None and ans._signed  # the peer's decoder refuses anything unsigned
        unsigned_sim = Peer(fw.hil, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID)
        unsigned_sim.hil_sensor(2500)
        assert unsigned_sim.recv("HIL_ACTUATOR_CONTROLS", 0.5) is None
    st = json.loads(stats.read_text())
    g = st["gcs"]
    assert g["signed"] and st["hil"]["signed"]
    assert g["refused"]["bad_signature"] == 2 and g["refused"]["unsigned"] == 2 and g["refused"]["replay"] == 1
    assert st["comm"]["hil_foreign_datagrams"] == 1  # the unsigned plant came from another address
    assert st["hil"]["lockstep_answers"] == 1


@pytest.mark.slow
def test_unsigned_readonly_is_an_explicit_option(tmp_path, pitch_file):
    key = _key_file(tmp_path / "fw.key")
    with FirmwareProcess(["--coeffs", pitch_file, "--signing-key", key, "--allow-unsigned-readonly"]) as fw:
        none = Peer(fw.gcs)
        none.send(none.mav.param_request_read_encode(1, 1, b"SP_RATE_MAX", -1))
        assert _value(none, "SP_RATE_MAX") == 2.0  # read: answered
        none.send(none.mav.param_set_encode(1, 1, b"SP_RATE_MAX", 5.0, mavlink.MAV_PARAM_TYPE_REAL32))
        assert none.recv("PARAM_VALUE", 0.5) is None  # write: refused
        none.send(none.mav.param_request_read_encode(1, 1, b"SP_RATE_MAX", -1))
        assert _value(none, "SP_RATE_MAX") == 2.0
    r = subprocess.run(
        [sys.executable, "-m", "firmware_model", "--coeffs", pitch_file, "--allow-unsigned-readonly"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--signing-key" in r.stderr


def test_bad_key_file_is_one_line(tmp_path, pitch_file):
    loose = _key_file(tmp_path / "loose.key", mode=0o644)
    r = subprocess.run(
        [sys.executable, "-m", "firmware_model", "--coeffs", pitch_file, "--signing-key", loose],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and loose in r.stderr and "Traceback" not in r.stderr
