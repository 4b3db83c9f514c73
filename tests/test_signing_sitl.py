"""A signed SITL flight (``fcsitl sitl --signing-key``) and a plant with the wrong key.

* the signed flight works, every frame on the plant link is signed (hil.tlog), nothing is
  refused anywhere, and the flight is the same flight: plant.csv byte-identical to an
  unsigned run with the same seed (signing changes the link, never the simulation);
* a plant whose key differs from the firmware's is refused frame by frame: it never gets an
  answer (exit 3) and the firmware counts every bad signature;
* a bad key file is one line before anything starts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from sitl_helpers import assert_no_orphans, sitl

from firmware_model.link import fastpath
from firmware_model.testing import FirmwareProcess, pi_doc

pytestmark = pytest.mark.timeout(300)

SCENARIO = """
[scenario]
name = "signed"
duration_s = 1.5
mode = "rate"
[noise]
gyro_std_rad_s = 0.002
[[events]]
time_s = 0.2
axis = "both"
kind = "step"
amplitude = 0.2
"""


def _key(path, key=None):
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    os.write(fd, key or os.urandom(32))
    os.close(fd)
    return str(path)


@pytest.fixture(scope="module")
def coeffs(tmp_path_factory):
    from fcsitl.design.cache import default_coefficient_files

    files = default_coefficient_files(tmp_path_factory.mktemp("coeffs"))
    return f"{files['pitch']},{files['roll']}"


def _tlog_frames(path):
    data = path.read_bytes()
    i, out = 0, []
    while i < len(data):
        i += 8  # wall/sim stamp
        f = data[i:]
        n = 12 + f[1] + (fastpath.SIGNATURE_LEN if f[2] & fastpath.SIGNED else 0)
        out.append(f[:n])
        i += n
    return out


@pytest.mark.slow
def test_signed_flight_is_the_same_flight(tmp_path, coeffs):
    scn = tmp_path / "s.toml"
    scn.write_text(SCENARIO)
    key = _key(tmp_path / "fw.key")
    common = ("--coeffs", coeffs, "--scenario", scn, "--seed", 3, "--timeout-ms", 2000)
    code, s, err = sitl(*common, "--out", tmp_path / "signed", "--signing-key", key)
    assert code == 0, err
    assert s["ok"] and s["gcs_link"]["signed"] and s["gcs_link"]["refused"] == 0
    assert_no_orphans(s)
    out = tmp_path / "signed"
    fw = json.loads((out / "firmware_stats.json").read_text())
    pl = json.loads((out / "plant_stats.json").read_text())
    assert fw["hil"]["signed"] and fw["gcs"]["signed"] and pl["signed"]
    assert fw["comm_errors"] == 0 and all(v == 0 for v in fw["gcs"]["refused"].values())
    assert pl["refused_answers"] == 0 and pl["resends"] == 0
    frames = _tlog_frames(out / "hil.tlog")
    assert len(frames) > 500 and all(f[2] == fastpath.SIGNED for f in frames)  # both directions signed
    code, s2, err = sitl(*common, "--out", tmp_path / "plain")
    assert code == 0, err
    assert (out / "plant.csv").read_bytes() == (tmp_path / "plain" / "plant.csv").read_bytes()


@pytest.mark.slow
def test_plant_with_another_key_gets_no_answer(tmp_path):
    coeffs = tmp_path / "pi.json"
    coeffs.write_text(json.dumps(pi_doc(0.5, 2.0, axis="pitch")))
    fw_key = _key(tmp_path / "fw.key")
    plant_key = _key(tmp_path / "plant.key")
    stats = tmp_path / "stats.json"
    with FirmwareProcess(["--coeffs", str(coeffs), "--signing-key", fw_key, "--stats-file", str(stats)]) as fw:
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "fcsitl.plant",
                "--firmware",
                f"{fw.hil[0]}:{fw.hil[1]}",
                "--signing-key",
                plant_key,
                "--connect-timeout",
                "1.5",
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert r.returncode == 3, r.stderr  # the firmware never answered
    st = json.loads(stats.read_text())
    assert st["comm"]["hil_refused"]["bad_signature"] > 10 and st["hil"]["lockstep_answers"] == 0


def test_bad_key_file_is_one_line_for_sitl_and_plant(tmp_path):
    loose = tmp_path / "loose.key"
    loose.write_bytes(os.urandom(32))
    os.chmod(loose, 0o644)
    for argv in (
        [sys.executable, "-m", "fcsitl", "sitl", "--signing-key", str(loose), "--out", str(tmp_path / "o")],
        [sys.executable, "-m", "fcsitl.plant", "--signing-key", str(loose)],
    ):
        r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
        assert r.returncode != 0 and "Traceback" not in r.stderr
        assert r.stderr.strip().count("\n") == 0 and str(loose) in r.stderr and "chmod 600" in r.stderr
    assert not (tmp_path / "o").exists()  # refused before anything was created
