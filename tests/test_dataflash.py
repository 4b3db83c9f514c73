"""The firmware's ArduPilot DataFlash log: written by firmware_model.dataflash, read back by
pymavlink's DFReader and by ``mavlogdump.py`` (ArduPilot's own reader), in process and from
``python -m firmware_model --dataflash FILE``."""

from __future__ import annotations

import collections
import json
import math
import shutil
import subprocess
import sys

import pytest
from pymavlink import DFReader

from firmware_model import dataflash as df
from firmware_model.flightlog import FlightLog
from firmware_model.link import contract
from firmware_model.link.mavio import Encoder
from firmware_model.params import default_specs
from firmware_model.runtime import Config, Firmware
from firmware_model.testing import pi_doc


def _read(path):
    """Every message of a .bin, by DFReader: (counts by type, list of messages)."""
    r = DFReader.DFReader_binary(str(path), zero_time_base=True)
    msgs = []
    while (m := r.recv_msg()) is not None:
        msgs.append(m)
    return collections.Counter(m.get_type() for m in msgs), msgs, r


def _mavlogdump_counts(path):
    """``mavlogdump.py --format json`` of the file: exit code and message counts by type."""
    exe = shutil.which("mavlogdump.py")
    cmd = [exe] if exe else [sys.executable, "-m", "pymavlink.tools.mavlogdump"]
    p = subprocess.run([*cmd, "--format", "json", str(path)], capture_output=True, text=True, timeout=60)
    counts = collections.Counter(json.loads(line)["meta"]["type"] for line in p.stdout.splitlines() if line.strip())
    return p.returncode, counts, p.stderr


def test_record_encoding_follows_logstructure():
    """FMT is type 128, 89 bytes with the header (BBnNZ: 1+1+4+16+64 + 3); c/C/e/E are x100."""
    assert df.format_struct(df.FMT.fmt).size + 3 == 89
    rec = df.encode_record(70, "Qc", (5, 1.23))
    assert rec[:3] == bytes((0xA3, 0x95, 70)) and len(rec) == 3 + 8 + 2
    assert int.from_bytes(rec[11:13], "little", signed=True) == 123
    for bad in (
        df.LogFormat("TOOLONG", "Q", "TimeUS"),
        df.LogFormat("X", "Qx", "TimeUS,A"),
        df.LogFormat("X", "Qf", "TimeUS"),
        df.LogFormat("X", "Qf", "TimeUS,A", "s", "F-"),
    ):
        with pytest.raises(df.DataFlashError):
            bad.check()


def test_generic_records_and_sysid_formats_read_back(tmp_path):
    """A format defined by another part of the code, and SIDS/SIDD as ArduPilot's mode_systemid
    writes them, come back by name with their units from FMTU/UNIT/MULT."""
    p = tmp_path / "g.bin"
    w = df.DataFlashWriter(str(p))
    w.define(df.LogFormat("XTST", "QfN", "TimeUS,Val,Name", "sE-", "F0-"))
    w.write("XTST", 10, 1.5, "abc")
    w.write("SIDS", 20, 10, 0.2, 0.5, 40.0, 1.0, 2.0, 30.0, 1.0)
    for k in range(5):
        w.write("SIDD", 30 + k, k * 0.0025, 0.1 * k, 0.5, 1.0, 2.0, 3.0, 0.0, 0.0, -9.8)
    with pytest.raises(df.DataFlashError):
        w.write("NOPE", 1)
    assert not p.exists()  # written under a temporary name until closed
    w.close()
    counts, msgs, r = _read(p)
    assert counts["XTST"] == 1 and counts["SIDS"] == 1 and counts["SIDD"] == 5
    x = next(m for m in msgs if m.get_type() == "XTST")
    assert x.Val == 1.5 and x.Name == "abc" and x.TimeUS == 10
    sids = next(m for m in msgs if m.get_type() == "SIDS")
    assert (sids.Ax, sids.FSt, sids.FSp, sids.TR) == (10, pytest.approx(0.5), pytest.approx(40.0), pytest.approx(30.0))
    fmt = r.formats[r.name_to_id["SIDD"]] if hasattr(r, "name_to_id") else None
    if fmt is not None:
        assert fmt.units[fmt.colhash["F"]] == "Hz" and fmt.units[fmt.colhash["Gx"]] == "deg/s"
    code, dumped, err = _mavlogdump_counts(p)
    assert code == 0, err
    assert dumped["SIDD"] == 5 and dumped["SIDS"] == 1 and dumped["XTST"] == 1


def _lockstep(tmp_path, **kw):
    c = tmp_path / "c.json"
    c.write_text(json.dumps(pi_doc(axis="pitch", outer_loop={"attitude_gain_1_s": 4.0, "rate_limit_rad_s": 1.0})))
    fw = Firmware(Config(coeff_files=[str(c)], **kw), log=lambda line: None)
    fw.params.set("HIL_TIMEOUT_S", 10.0)
    fw._apply_all_params()
    return fw, Encoder(1, 51)


def _sample(fw, enc, t_us, pitch, q):
    m = enc.mav
    data = enc.pack(
        m.hil_sensor_encode(t_us, 0, 0, 0, 0.0, q, 0, 0, 0, 0, 0, 0, 0, 0, contract.HIL_SENSOR_GYRO_BITS, 0)
    )
    q4 = contract.quaternion_from_euler(0.0, pitch)
    data += enc.pack(m.hil_state_quaternion_encode(t_us, q4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    fw.on_hil_datagram(data, ("127.0.0.1", 9))


def test_firmware_flight_log_in_process(tmp_path):
    """Lockstep cycles with a pitch rate: PARM for every parameter at the start and again on a
    change, MSG for each STATUSTEXT, ARM on arming, one ATT/RATE/PIDR/PIDP per cycle, with
    the cycle's values (degrees in ATT/RATE, rad/s in PIDP as ArduPilot logs them) and the
    firmware clock (simulation time) as TimeUS."""
    path = tmp_path / "flight.bin"
    fw, enc = _lockstep(tmp_path)
    fw.flight_log = FlightLog(str(path), commander=fw.commander, state=fw.state, chain=fw.chain)
    fw.flight_log.start("lockstep", fw.rate_hz)
    _sample(fw, enc, 0, 0.0, 0.0)
    assert fw.arm("test") == contract.mavlink.MAV_RESULT_ACCEPTED
    n = 200
    for k in range(1, n):
        _sample(fw, enc, 2500 * k, 0.01, 0.05)
    ok, msg = fw.set_param("SCN_AMP", 0.2)
    assert ok, msg
    last_rate_cmd, last_u = float(fw.chain.rate_cmd[1]), float(fw.chain.u[1])
    fw.close()
    counts, msgs, _ = _read(path)
    assert counts["ATT"] == counts["RATE"] == counts["PIDR"] == counts["PIDP"] == n == fw.cycles
    assert counts["PARM"] == len(fw.params) + 1
    assert counts["ARM"] == 1
    texts = [m.Message for m in msgs if m.get_type() == "MSG"]
    assert texts[0].startswith("firmware_model V") and "Armed" in texts and "HIL link up" in texts
    parm = [m for m in msgs if m.get_type() == "PARM" and m.Name == "SCN_AMP"]
    assert parm[0].Value == pytest.approx(0.1) and parm[-1].Value == pytest.approx(0.2)
    assert parm[-1].Default == pytest.approx(0.1) and parm[-1].TimeUS == 2500 * (n - 1)
    pidp = [m for m in msgs if m.get_type() == "PIDP"]
    rate = [m for m in msgs if m.get_type() == "RATE"]
    assert [m.TimeUS for m in pidp] == [2500 * k for k in range(n)]
    assert pidp[-1].Tar == pytest.approx(last_rate_cmd, rel=1e-6) and pidp[-1].P == pytest.approx(last_u, rel=1e-6)
    assert pidp[-1].Act == pytest.approx(0.05, rel=1e-6) and pidp[-1].Err == pytest.approx(
        last_rate_cmd - 0.05, rel=1e-5
    )
    assert rate[-1].P == pytest.approx(math.degrees(0.05), rel=1e-6)
    assert rate[-1].PDes == pytest.approx(math.degrees(last_rate_cmd), rel=1e-6) and rate[-1].POut == pidp[-1].P
    att = [m for m in msgs if m.get_type() == "ATT"]
    assert att[-1].Pitch == pytest.approx(math.degrees(0.01), rel=1e-4)
    code, dumped, err = _mavlogdump_counts(path)
    assert code == 0, err
    for name in ("PARM", "MSG", "ATT", "RATE", "PIDR", "PIDP", "FMT", "FMTU", "UNIT", "MULT"):
        assert dumped[name] == counts[name], name


_TWO = {"pitch": 1.0, "roll": 1.0}


@pytest.mark.slow
def test_python_m_firmware_model_dataflash(tmp_path):
    """``python -m firmware_model --dataflash FILE`` alone (real time, no plant: disarmed cycles):
    the file is there at exit under its name, whole, one RATE per cycle of the stats file."""
    c = tmp_path / "c.json"
    c.write_text(json.dumps(pi_doc(axis="pitch")))
    out, stats = tmp_path / "fw.bin", tmp_path / "s.json"
    p = subprocess.run(
        [sys.executable, "-m", "firmware_model", "--coeffs", str(c), "--realtime", "--hil", "127.0.0.1:0"]
        + ["--gcs", "127.0.0.1:0", "--duration", "0.5", "--dataflash", str(out), "--stats-file", str(stats)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0, p.stderr
    assert out.exists() and not (tmp_path / "fw.bin.tmp").exists()
    cycles = json.loads(stats.read_text())["cycles"]
    # one PARM per parameter of the table (the pitch file alone: CTRL_ROLL still listed)
    n_params = len(default_specs(gains=_TWO, rate_limits=_TWO, n_ctrl={"pitch": 1}, mode=1))
    code, dumped, err = _mavlogdump_counts(out)
    assert code == 0, err
    assert dumped["RATE"] == dumped["PIDP"] == cycles, (dict(dumped), cycles)
    assert cycles > 50 and dumped["PARM"] == n_params, (dict(dumped), cycles, n_params)
    bad = subprocess.run(
        [sys.executable, "-m", "firmware_model", "--coeffs", str(c), "--hil", "127.0.0.1:0", "--gcs", "127.0.0.1:0"]
        + ["--duration", "0.1", "--dataflash", str(tmp_path / "no" / "such" / "dir.bin")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "cannot write the DataFlash log" in bad.stderr and "Traceback" not in bad.stderr
