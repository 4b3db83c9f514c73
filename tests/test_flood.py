"""A loop no input can stall (issue 14 §2): the issue's floods against an armed firmware.

Each port is flooded while the firmware flies, armed, in lockstep and in real time:

* GCS port: five 65 KB UDP datagrams, each packed with as many PARAM_REQUEST_LIST frames as
  fit (~4680; the issue's 4642 with its framing) - before the fix one such datagram stalled
  the armed loop ~2.9 s (five: > 8 s) and tripped the link-loss failsafe after the stall;
* HIL port: one garbage byte from another socket after every sensor bundle.

Asserted: no failsafe (the loop kept its cycle deadline: the plant never waited as long as
the link-loss timeout, ``HIL_LINK_TIMEOUT_S`` = 0.5 s, for an answer), the vehicle stayed
armed, and every flood message is counted (requests beyond the sender's reply budget,
parameter lists refused within their interval, the one list answered, kernel drops; every
HIL garbage datagram). The bound is the failsafe timeout, far above a normal answer (~ms) and
far below the stall the issue measured, so no assertion rides on the machine's load.
"""

from __future__ import annotations

import json
import time

import pytest

from firmware_model.link import contract
from firmware_model.testing import FirmwareProcess, Peer, PlantDriver, pi_doc

mavlink = contract.mavlink
pytestmark = pytest.mark.timeout(180)
DATAGRAMS = 5
MAX_UDP = 65507  # the largest UDP payload over IPv4


def flood_datagram(peer: Peer) -> tuple[bytes, int]:
    """One maximal datagram of PARAM_REQUEST_LIST frames and the number of frames in it."""
    frames = []
    size = 0
    while True:
        f = peer.enc.pack(peer.mav.param_request_list_encode(contract.FIRMWARE_SYSID, contract.FIRMWARE_COMPID))
        if size + len(f) > MAX_UDP:
            return b"".join(frames), len(frames)
        frames.append(f)
        size += len(f)


def _arm(gcs: Peer, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ack = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0)
        if ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED:
            return
        time.sleep(0.05)
    raise AssertionError("the firmware did not arm")


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_floods_do_not_stall_the_armed_loop_and_are_counted(tmp_path, mode):
    coeffs = tmp_path / "pi_pitch.json"
    coeffs.write_text(json.dumps(pi_doc(0.5, 2.0, axis="pitch")))
    stats = tmp_path / "stats.json"
    args = ["--coeffs", str(coeffs), "--stats-file", str(stats), f"--{mode}"]
    with FirmwareProcess(args) as fw:
        gcs = Peer(fw.gcs)
        attacker = Peer(fw.gcs)
        with PlantDriver(fw.hil, lockstep=mode == "lockstep", after_each=b"\x00") as plant:
            _arm(gcs)
            deadline = time.monotonic() + 10.0
            while plant.armed_answers < 50:  # flying, armed
                assert time.monotonic() < deadline, "no armed answers"
                time.sleep(0.01)
            t_flood = time.monotonic()
            data, per = flood_datagram(attacker)
            assert len(data) > 65000 and per > 4600
            for _ in range(DATAGRAMS):
                attacker.send_raw(data)
            # a barrier behind the flood: answered once the firmware has worked the backlog off
            gcs.send(gcs.mav.param_request_read_encode(1, 1, b"SP_RATE_MAX", -1))
            assert gcs.recv("PARAM_VALUE", 60.0) is not None
            time.sleep(0.3)  # the loop keeps flying after the flood
            gap = plant.max_gap_s(since=t_flood)
            stolen = plant.intruder_answers()
        intruded = plant.intruder_sent  # the plant thread has stopped
        time.sleep(0.3)  # the firmware reads the last of them before it is stopped
        assert stolen == 0
    st = json.loads(stats.read_text())
    g = st["gcs"]
    assert st["failsafes"] == 0 and st["armed"], st
    assert gap < contract.HIL_LINK_TIMEOUT_S, f"the plant waited {gap:.3f} s for an answer"
    counted = g["rate_limited"] + g["param_lists_limited"] + g["param_lists_answered"]
    assert counted + g["kernel_dropped_datagrams"] * per == DATAGRAMS * per, g
    assert g["backlog_dropped_datagrams"] == 0
    assert st["comm"]["hil_foreign_datagrams"] == intruded > 0


# ------------------------------------------------------------------------- the decoder's cost per item
def _pymavlink_counts(data: bytes) -> tuple[int, int, int, int]:
    """(bad, unknown, valid MAVLink 1, valid MAVLink 2) as pymavlink's robust parser sees ``data``."""
    m = mavlink.MAVLink(None)
    m.robust_parsing = True
    out = m.parse_buffer(data) or []
    bad = sum(isinstance(x, mavlink.MAVLink_bad_data) for x in out) + (1 if m.buf_len() > 0 else 0)
    unknown = sum(isinstance(x, mavlink.MAVLink_unknown) for x in out)
    good = [x for x in out if not isinstance(x, (mavlink.MAVLink_bad_data, mavlink.MAVLink_unknown))]
    v1 = sum(1 for x in good if x.get_msgbuf()[0] == 0xFE)
    return bad, unknown, v1, len(good) - v1


def test_decoder_delimits_frames_like_pymavlink():
    """The firmware's decoder hands pymavlink one frame at a time and skips garbage with
    bytes.find: every datagram is split and counted exactly as pymavlink's robust parser does
    (valid MAVLink 1 frames counted as refused ``mavlink1``)."""
    import random

    from firmware_model.link.mavio import Decoder, Encoder

    rnd = random.Random(1)
    enc = Encoder(contract.GCS_SYSID, contract.GCS_COMPID)
    good = enc.pack(enc.mav.param_request_list_encode(1, 1))
    v1 = enc.mav.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(enc.mav, force_mavlink1=True)
    kinds = {"bad": 0, "v1": 0, "good": 0}
    for _ in range(3000):
        parts = []
        for _ in range(rnd.randrange(1, 6)):
            r = rnd.random()
            if r < 0.3:
                parts.append(good)
            elif r < 0.4:
                parts.append(v1)
            elif r < 0.6:
                parts.append(rnd.randbytes(rnd.randrange(1, 60)))
            elif r < 0.8:
                g = bytearray(good)
                g[rnd.randrange(len(g))] ^= 0xFF
                parts.append(bytes(g))
            else:
                parts.append(good[: rnd.randrange(1, len(good))])
        data = b"".join(parts)
        dec = Decoder()
        msgs = dec.decode(data)
        want = _pymavlink_counts(data)
        assert (dec.bad_data, dec.unknown_id, dec.mavlink1, len(msgs) + dec.foreign_target) == want, data.hex()
        kinds["bad"] += want[0]
        kinds["v1"] += want[2]
        kinds["good"] += want[3]
    assert min(kinds.values()) > 500  # every kind was exercised


def test_a_datagram_of_garbage_is_one_item():
    """pymavlink scans a run of non-start bytes in a Python loop (a 65 KB datagram of zeros:
    ~0.1 s, more than the link-loss budget of several cycles); the decoder skips it in C and
    counts it as the one bad item pymavlink reports, so the per-wake item budget bounds the work."""
    from firmware_model.link.mavio import Decoder

    dec = Decoder()
    assert dec.decode(bytes(MAX_UDP)) == [] and dec.bad_data == 1 and dec.items == 1
    assert dec.decode(b"\x01" * 30000 + b"\xfd") == [] and dec.bad_data == 3  # run + truncated start
