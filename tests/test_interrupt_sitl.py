"""``fcsitl sitl`` interrupted at 20 seeded instants never loses or corrupts data (issue 14 §4).

Each instant is (what, when): SIGINT to the orchestrator's process group (what a terminal's ^C
does), SIGTERM to the orchestrator, SIGKILL of the firmware, of the plant, or of the orchestrator
itself; at a random delay after one of the run's progress lines (or after the start). After each
run: no process is left; every file under its final name is complete (JSON parses, plant.csv has
whole rows and as many as the plant's stats say, every .tlog record is a whole MAVLink frame with a
good CRC, every PNG ends with its IEND chunk); no temporary file is left except the orchestrator's
own after it was SIGKILLed; summary.json exists (except after the orchestrator's own SIGKILL, where
the children still finish their files), lists only files that exist, and says ok: false with the
reason when the run was interrupted; no traceback on stderr.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fcsitl.plant import protocol
from fcsitl.plant.core import COLUMNS

pytestmark = pytest.mark.slow  # 20 SITL runs: ~3-6 min on a loaded 2-core machine

SEED = 20241215
N_INSTANTS = 20
KINDS = ("sigint_group", "sigterm", "kill_firmware", "kill_plant", "kill_orchestrator")
#: the progress lines an instant is anchored to ("" = the process start)
ANCHORS = ("", "started firmware", "started plant simulator", "firmware ready", "armed; flying", "flown:", "verdict:")
SCENARIO = """
[scenario]
name = "interrupt"
duration_s = 3.0
[[events]]
time_s = 0.3
axis = "both"
kind = "step"
amplitude = 0.1
[[events]]
time_s = 1.5
axis = "both"
kind = "disturbance_step"
amplitude = 0.05
"""
#: files the orchestrator itself writes (after its SIGKILL their temporary names may stay)
ORCHESTRATOR_FILES = (protocol.GCS_TLOG, protocol.SUMMARY, protocol.RESPONSE_PNG, protocol.ACTUATORS_PNG)


def instants():
    rng = random.Random(SEED)
    return [(KINDS[i % len(KINDS)], rng.choice(ANCHORS), rng.uniform(0.0, 0.4)) for i in range(N_INSTANTS)]


def sitl_inputs(d: Path) -> tuple[str, Path]:
    """The default H∞ pair (``--coeffs`` value) and the short scenario file, written into ``d``."""
    from fcsitl.design.cache import default_coefficient_files

    files = default_coefficient_files(d / "coeffs")
    scn = d / "s.toml"
    scn.write_text(SCENARIO)
    return f"{files['pitch']},{files['roll']}", scn


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    return sitl_inputs(tmp_path_factory.mktemp("interrupt"))


def processes_using(path: Path) -> list[int]:
    """Live processes whose command line names ``path`` (the run's three processes, the renderer)."""
    key = str(path).encode()
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes()
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if key in cmd and state != "Z":
            pids.append(int(d.name))
    return pids


def tlog_complete(path: Path) -> bool:
    """Every record: an 8-byte stamp and a whole MAVLink 2 frame whose CRC checks."""
    from pymavlink.dialects.v20 import common as mavlink

    data = path.read_bytes()
    i = 0
    parser = mavlink.MAVLink(None)
    while i < len(data):
        if len(data) - i < 8 + 12:
            return False
        j = i + 8
        if data[j] != 0xFD:
            return False
        n = 12 + data[j + 1] + (13 if data[j + 2] & 1 else 0)
        frame = data[j : j + n]
        if len(frame) < n:
            return False
        try:
            msgs = parser.parse_buffer(frame)
        except mavlink.MAVError:
            return False
        if not msgs:
            return False
        i = j + n
    return True


def check_folder(out: Path, kind: str) -> dict | None:
    """The data checks of one interrupted run; the summary (None when there is none)."""
    names = {p.name for p in out.iterdir()}
    tmps = {n for n in names if n.endswith(protocol.TMP_SUFFIX)}
    allowed = {protocol.tmp_path(n) for n in ORCHESTRATOR_FILES} if kind == "kill_orchestrator" else set()
    assert tmps <= allowed, f"temporary files left: {tmps - allowed}"
    stats = None
    for n in names - tmps:
        p = out / n
        if n.endswith(".json"):
            d = json.loads(p.read_text())  # complete JSON
            if n == protocol.PLANT_STATS:
                stats = d
        elif n.endswith(".png"):
            b = p.read_bytes()
            assert b[:8] == b"\x89PNG\r\n\x1a\n" and b.endswith(b"IEND\xaeB`\x82"), n
        elif n.endswith(".tlog"):
            assert tlog_complete(p), n
    if protocol.PLANT_CSV in names:
        lines = (out / protocol.PLANT_CSV).read_text().splitlines()
        assert lines[0].split(",") == list(COLUMNS)
        assert all(len(row.split(",")) == len(COLUMNS) for row in lines[1:])
        if stats is not None:
            assert len(lines) - 1 == stats["cycles"], (len(lines) - 1, stats["cycles"])
    if protocol.SUMMARY not in names:
        return None
    s = json.loads((out / protocol.SUMMARY).read_text())
    for role, f in (s.get("files") or {}).items():
        assert Path(f).exists(), f"summary lists {role} {f}, which is not there"
    return s


class Watcher:
    """Reads the orchestrator's stderr: the lines, when each came, the children's pids."""

    def __init__(self, p):
        self.p = p
        self.lines: list[tuple[float, str]] = []
        self.pids: dict[str, int] = {}
        self.cv = threading.Condition()
        self.t = threading.Thread(target=self._read, daemon=True)
        self.t.start()

    def _read(self):
        for line in self.p.stderr:
            with self.cv:
                self.lines.append((time.monotonic(), line))
                for name, key in (("firmware", "started firmware (pid "), ("plant", "started plant simulator (pid ")):
                    if key in line:
                        self.pids[name] = int(line.split(key)[1].split(")")[0])
                self.cv.notify_all()
        with self.cv:
            self.cv.notify_all()

    def wait_for(self, anchor: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self.cv:
            while True:
                if any(anchor in line for _, line in self.lines):
                    return True
                if self.p.poll() is not None and not self.t.is_alive():
                    return False
                rem = deadline - time.monotonic()
                if rem <= 0:
                    return False
                self.cv.wait(min(rem, 0.2))

    def text(self) -> str:
        return "".join(line for _, line in self.lines)


def interrupt_once(tmp_path, coeffs, scn, kind, anchor, delay):
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "fcsitl", "sitl", "--coeffs", coeffs, "--scenario", str(scn)]
    argv += ["--out", str(out), "--figures", "wait"]
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    w = Watcher(p)
    acted = None
    try:
        if anchor == "" or w.wait_for(anchor, 120):
            time.sleep(delay)
            if kind == "sigint_group":
                os.killpg(p.pid, signal.SIGINT)
            elif kind == "sigterm":
                p.send_signal(signal.SIGTERM)
            elif kind == "kill_orchestrator":
                p.kill()
            else:
                child = w.pids.get(kind.split("_")[1])
                if child is not None:
                    try:
                        os.kill(child, signal.SIGKILL)
                    except ProcessLookupError:
                        child = None  # it had already exited
                kind = kind if child is not None else "none"
            acted = kind
        p.wait(timeout=180)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    w.t.join(10)
    return p.returncode, acted, w.text(), out


@pytest.mark.parametrize("i", range(N_INSTANTS))
def test_interrupt_at_a_seeded_instant_loses_nothing(tmp_path, setup, i):
    kind, anchor, delay = instants()[i]
    coeffs, scn = setup
    code, acted, err, out = interrupt_once(tmp_path, coeffs, scn, kind, anchor, delay)
    # no process is left (after the orchestrator's SIGKILL the children finish their files first)
    deadline = time.monotonic() + 30
    while processes_using(out) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert processes_using(out) == [], f"{kind} at {anchor!r}+{delay:.2f}s left processes"
    tb = "Traceback" in err and "<frozen site>" not in err  # (Python's own start-up, before any fcsitl code)
    assert not tb, err
    if not out.exists():  # stopped before it made the folder: nothing may be there, nothing was started
        assert acted in ("sigint_group", "sigterm", "kill_orchestrator"), (acted, code, err)
        return
    s = check_folder(out, acted or "none")
    if acted == "kill_orchestrator":
        assert code == -signal.SIGKILL
        return  # summary.json may be the first one (state "running") or absent
    assert s is not None, f"no summary.json after {acted} at {anchor!r}+{delay:.2f}s (exit {code}): {err}"
    if s["state"] == "interrupted":
        assert code == 130 and not s["ok"] and s["error"].startswith("interrupted by SIG")
    elif acted in ("kill_firmware", "kill_plant") and s["state"] == "done" and code == 1:
        assert not s["ok"] and s["error"]  # the death is the reason
    else:  # the signal came after the report (or the child had already finished): a normal result
        assert s["state"] == "done" and code == s["exit_code"], (code, s["exit_code"], s["error"])
    assert s["exit_code"] == code or s["state"] == "running"


def test_the_instants_are_reproducible_and_cover_every_kind():
    a, b = instants(), instants()
    assert a == b and {k for k, _, _ in a} == set(KINDS)
    assert len({anchor for _, anchor, _ in a}) >= 4
