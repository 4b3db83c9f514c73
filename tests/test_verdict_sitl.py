"""The verdict of ``fcsitl sitl`` end to end: requirements, open-loop axes, interference, exit codes.

Each test starts the real firmware and plant through the CLI (as a user would); the orchestrator
stops both in ``finally`` and the tests check that no process is left.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import threading
import time

import pytest
from sitl_helpers import assert_no_orphans, sitl

from fcsitl.sitl.exitcodes import EXIT_INTERFERENCE, EXIT_OK, EXIT_REQUIREMENT, EXIT_USAGE

os.environ.setdefault("MAVLINK20", "1")

STEP = """
[scenario]
name = "step"
duration_s = {dur}
mode = "rate"
[[events]]
time_s = 0.5
axis = "both"
kind = "step"
amplitude = 0.2
[[events]]
time_s = 3.0
axis = "both"
kind = "step"
amplitude = -0.2
[[events]]
time_s = 5.0
axis = "both"
kind = "disturbance_step"
amplitude = 0.1
"""


@pytest.fixture(scope="module")
def designs(tmp_path_factory):
    """The shipped H-infinity pair and the dynamic-inversion pair (fcsitl.design.pipeline)."""
    from fcsitl.design.cache import default_coefficient_files

    d = tmp_path_factory.mktemp("designs")
    files = {}
    for method in ("hinf", "di"):
        files.update({f"{method}_{a}": str(p) for a, p in default_coefficient_files(d, method=method).items()})
    return files


def scenario(tmp_path, dur=8.0, extra=""):
    p = tmp_path / "s.toml"
    p.write_text(STEP.format(dur=dur) + extra)
    return p


@pytest.mark.slow
def test_dynamic_inversion_diverges_and_fails_naming_the_divergence_requirement(tmp_path, designs):
    """The user's report: DI on both axes, the default scenario: the attitude runs away after the
    5 s disturbance step (the inversion's integrator-free pole at s = 0). Was ok: true, exit 0."""
    coeffs = f"{designs['di_pitch']},{designs['di_roll']}"
    code, s, err = sitl("--coeffs", coeffs, "--out", tmp_path / "run", timeout=300)
    assert code == EXIT_REQUIREMENT, err
    assert not s["ok"] and s["exit_code"] == EXIT_REQUIREMENT
    assert s["requirements"]["source"] == "default"  # no [requirements] table: divergence is enforced anyway
    failed = s["requirements"]["failed"]
    assert any(line.startswith("stability (divergence) on pitch: ") for line in failed), failed
    st = next(c for c in s["requirements"]["checks"] if c["name"] == "stability")
    p = st["axes"]["pitch"]
    assert p["peak_attitude_rad"] > p["attitude_bound_rad"] and not p["passed"]
    assert "requirement failed: stability (divergence) on pitch" in err
    assert len(err.strip().splitlines()) == 1  # one line (--quiet)
    assert s["interference"] == [] and s["processes"]["plant"]["exit_code"] == 0
    assert_no_orphans(s)


def test_an_axis_without_a_controller_is_refused_before_anything_starts(tmp_path, designs):
    out = tmp_path / "run"
    code, s, err = sitl("--coeffs", designs["hinf_pitch"], "--out", out)
    assert code == EXIT_USAGE and s is None
    assert "no controller for roll" in err and "--open-loop roll" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.slow
def test_open_loop_on_purpose_flies_and_is_not_judged(tmp_path, designs):
    code, s, err = sitl(
        "--coeffs",
        designs["hinf_pitch"],
        "--open-loop",
        "roll",
        "--scenario",
        scenario(tmp_path, extra="[requirements]\ndefaults = false\nsettling_time_s = 2.0\n"),
        "--out",
        tmp_path / "run",
    )
    assert code == EXIT_OK, err
    assert s["ok"] and s["open_loop"] == ["roll"] and set(s["controllers"]) == {"pitch"}
    assert s["requirements"]["not_judged"] == {"roll": "flown open-loop on purpose (--open-loop)"}
    (check,) = s["requirements"]["checks"]
    assert set(check["axes"]) == {"pitch"} and check["passed"]
    assert_no_orphans(s)


@pytest.mark.parametrize(
    "args, message",
    [
        (("--open-loop", "yaw"), "--open-loop: unknown axis 'yaw'"),
        (("--open-loop", "pitch"), "--open-loop pitch: pitch has a controller"),
    ],
)
def test_open_loop_mistakes_are_one_line(tmp_path, designs, args, message):
    code, s, err = sitl("--coeffs", designs["hinf_pitch"], *args, "--out", tmp_path / "run")
    assert code == EXIT_USAGE and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_failed_requirement_has_its_own_exit_code_and_is_named(tmp_path, designs):
    """The shipped H-infinity pair against a 5 % overshoot bound (they fly ~16-22 %)."""
    coeffs = f"{designs['hinf_pitch']},{designs['hinf_roll']}"
    scn = scenario(tmp_path, extra="[requirements]\ndefaults = false\novershoot_pct = 5.0\n")
    code, s, err = sitl("--coeffs", coeffs, "--scenario", scn, "--out", tmp_path / "run")
    assert code == EXIT_REQUIREMENT, err
    (check,) = s["requirements"]["checks"]
    assert check["name"] == "overshoot_pct" and check["enforced"] and not check["passed"]
    for ax in ("pitch", "roll"):
        a = check["axes"][ax]
        assert a["bound"] == 5.0 and a["value"] == pytest.approx(s["axes"][ax]["step"]["overshoot_pct"])
        assert f"overshoot_pct on {ax}: " in err
    assert_no_orphans(s)


@pytest.mark.slow
def test_the_thesis_scenario_enforces_the_thesis_specs(tmp_path, designs):
    """The shipped H-infinity pitch controller as flown misses the thesis's 20 % overshoot
    (thesis 3.10.3): 21.7 % (the servo lag and slew limit; docs/sitl.md, as flown). Tolerance:
    the value is the flight's own (no tolerance); the test pins that the verdict names it."""
    coeffs = f"{designs['hinf_pitch']},{designs['hinf_roll']}"
    code, s, err = sitl("--coeffs", coeffs, "--scenario", "thesis", "--out", tmp_path / "run")
    assert code == EXIT_REQUIREMENT, err
    r = s["requirements"]
    assert r["source"] == "scenario" and all(c["enforced"] for c in r["checks"])
    (line,) = [x for x in r["failed"] if x.startswith("overshoot_pct")]
    assert line.startswith("overshoot_pct on pitch: 21.") and line.endswith("> 20.0 %")
    ov = next(c for c in r["checks"] if c["name"] == "overshoot_pct")
    assert ov["axes"]["pitch"]["value"] == pytest.approx(s["axes"]["pitch"]["step"]["overshoot_pct"])
    assert ov["axes"]["roll"]["passed"]  # roll flies 16.1 %
    assert_no_orphans(s)


@pytest.mark.slow
def test_a_scenario_without_requirements_reports_the_thesis_specs_as_advisory(tmp_path, designs):
    coeffs = f"{designs['hinf_pitch']},{designs['hinf_roll']}"
    code, s, err = sitl("--coeffs", coeffs, "--scenario", scenario(tmp_path), "--out", tmp_path / "run")
    assert code == EXIT_OK, err
    r = s["requirements"]
    assert r["source"] == "default" and r["passed"]
    enforced = {c["name"] for c in r["checks"] if c["enforced"]}
    advisory = {c["name"] for c in r["checks"] if not c["enforced"]}
    assert enforced == {"stability"} and {"overshoot_pct", "settling_time_s", "recovery_s"} <= advisory
    assert_no_orphans(s)


class Intruder:
    """A third-party ground station: once the flight is under way it disarms the vehicle, pushes
    a parameter and sends its own setpoints to the firmware's GCS port."""

    def __init__(self, proc, kinds=("params", "setpoints", "disarm")):
        from pymavlink.dialects.v20 import common as mavlink

        self.kinds = kinds

        self.mavlink = mavlink
        self.proc = proc
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)
        self.lines: list[str] = []
        self.done = threading.Event()

    def run(self):
        gcs = None
        for line in self.proc.stderr:
            self.lines.append(line)
            m = re.search(r"gcs (127\.0\.0\.1):(\d+)", line)
            if m:
                gcs = (m.group(1), int(m.group(2)))
            if gcs and "armed; flying" in line:
                self.attack(gcs)
        self.done.set()

    def attack(self, gcs):
        ml, mav = self.mavlink, self.mav
        time.sleep(0.2)  # well inside the 60 s flight (lockstep: a few seconds of wall time)
        msgs = []
        if "params" in self.kinds:
            msgs.append(mav.param_set_encode(1, 1, b"SP_RATE_MAX", 20.0, ml.MAV_PARAM_TYPE_REAL32))
        if "setpoints" in self.kinds:
            msgs += [mav.set_attitude_target_encode(0, 1, 1, 196, (1, 0, 0, 0), 0.0, 0.5, 0.0, 0.0) for _ in range(5)]
        if "disarm" in self.kinds:
            msgs.append(mav.command_long_encode(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))
        for m in msgs:
            self.sock.sendto(m.pack(mav), gcs)
            time.sleep(0.01)


def fly_with_intruder(tmp_path, designs, kinds=("params", "setpoints", "disarm"), dur=60.0):
    """``fcsitl sitl --json`` with an :class:`Intruder` on its GCS port; (exit code, summary, stderr)."""
    coeffs = f"{designs['hinf_pitch']},{designs['hinf_roll']}"
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "fcsitl", "sitl", "--json", "--coeffs", coeffs, "--out", str(out)]
    # no figures (not read here; the default would draw them in a detached process after the test)
    argv += ["--scenario", str(scenario(tmp_path, dur=dur)), "--figures", "none"]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    intruder = Intruder(p, kinds)
    t = threading.Thread(target=intruder.run, daemon=True)
    t.start()
    try:
        stdout = p.stdout.read()
        p.wait(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        intruder.sock.close()
    t.join(10)
    return p.returncode, json.loads(stdout), "".join(intruder.lines)


@pytest.mark.slow
def test_interference_by_a_third_party_is_named_and_fails_the_run(tmp_path, designs):
    code, s, err = fly_with_intruder(tmp_path, designs)
    assert code == EXIT_INTERFERENCE, err
    assert not s["ok"]
    found = {f["name"]: f for f in s["interference"]}
    assert {"disarmed", "foreign_setpoints", "params_changed"} <= set(found), found
    assert found["params_changed"]["params"] == {"SP_RATE_MAX": 1}
    (src,) = found["foreign_setpoints"]["sources"]
    assert src.startswith("gcs 127.0.0.1:") and found["foreign_setpoints"]["count"] == 5
    assert found["disarmed"]["count"] > 0
    assert "fcsitl sitl: interference: " in err
    assert_no_orphans(s)


@pytest.mark.parametrize(
    "kind, name",
    [("disarm", "disarmed"), ("params", "params_changed"), ("setpoints", "foreign_setpoints")],
)
@pytest.mark.slow
def test_each_interference_alone_is_named_and_fails_the_run(tmp_path, designs, kind, name):
    """One pymavlink client, one kind of interference: that kind alone is named, exit 4."""
    code, s, err = fly_with_intruder(tmp_path, designs, kinds=(kind,), dur=30.0)
    assert code == EXIT_INTERFERENCE, err
    assert not s["ok"] and [f["name"] for f in s["interference"]] == [name], s["interference"]
    (line,) = [ln for ln in err.splitlines() if ln.startswith("fcsitl sitl: ")]
    assert line.startswith("fcsitl sitl: interference: ")
    assert_no_orphans(s)
