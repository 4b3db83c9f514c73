#!/usr/bin/env python
"""Re-run issue 14's "results lie or vanish" findings (§3, §4) and print what each run left.

Every finding is a child-process experiment on ``python -m fcsitl sitl`` started in a temporary
folder outside any checkout with ``PYTHONPATH=--src`` (default: this tree), so another checkout
(e.g. the commit before the fix) is measured with the same scenario, the same intruder and the
same checks. Per finding it reports what came out: the exit code, ``ok`` and the verdict's named
interference and failed requirements from summary.json, rows in plant.csv against the cycles the
scenario has, which files exist (and whether .tlog records are whole frames with good CRCs),
whether stderr holds a traceback, and processes left behind.

Findings (``--only NAME``):

* ``disarm``: a third-party ground station disarms the vehicle 0.5 s (wall) into the flight;
* ``setpoints``: it sets ``SP_SOURCE=2``, ``SP_RATE_MAX=20`` and sends +-20 rad/s setpoints for 4 s
  of wall time (cycles with both actuators saturated are counted in plant.csv);
* ``order5000``: a 5000-state pitch controller flown in real time (and, where refused, the
  largest order the firmware accepts, 200 states);
* ``same_out``: a second run with the same ``--out`` while the first flies;
* ``interrupt``: SIGINT to the process group just after "disarmed", and 0.3 s (wall) into the flight;
* ``kill``: SIGKILL of the orchestrator 0.3 s (wall) into the flight;
* ``full_disk``: RLIMIT_FSIZE of 60 KB on the run (EFBIG, as a full disk gives ENOSPC);
* ``early_ctrl_c``: SIGINT to the process group 0.1 / 0.25 / 0.5 / 1 / 2 / 3 s after the start.

Usage::

    python tools/attack_results.py                         # every finding against this tree
    python tools/attack_results.py --src ../before --json  # against another checkout
    python tools/attack_results.py --only same_out --only kill
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

RATE_HZ = 400  # the shipped airframe's loop rate
SAT = 0.999  # |u| at or above this counts as saturated
SCENARIO = """\
[scenario]
name = "{name}"
duration_s = {dur}
[[events]]
time_s = 0.3
axis = "both"
kind = "doublet"
amplitude = 0.1
width_s = 0.5
"""
FILES = ("summary.json", "plant.csv", "plant_stats.json", "hil.tlog", "gcs.tlog", "firmware_stats.json")


class Ctx:
    """One measurement: the checkout, the temporary folder, the coefficient files, the CLI's flags."""

    def __init__(self, src: Path, tmp: Path, duration: float):
        self.src, self.tmp, self.duration = src, tmp, duration
        self.env = {**os.environ, "PYTHONPATH": str(src), "FCSITL_CACHE_DIR": str(tmp / "cache"), "MAVLINK20": "1"}
        help_text = subprocess.run(
            [sys.executable, "-m", "fcsitl", "sitl", "--help"], cwd=tmp, env=self.env, capture_output=True, text=True
        ).stdout
        #: the checkout before the fix has no --figures: it draws the figures before it exits
        self.figures = ["--figures", "wait"] if "--figures" in help_text else []
        code = (
            "import sys; from fcsitl.design.cache import default_coefficient_files as f;"
            "d = f(sys.argv[1]); print(d['pitch'], d['roll'])"
        )
        r = subprocess.run(
            [sys.executable, "-c", code, str(tmp / "coeffs")], cwd=tmp, env=self.env, capture_output=True, text=True
        )
        if r.returncode:
            raise SystemExit(f"attack_results: cannot design the shipped pair with {src}: {r.stderr.strip()[-300:]}")
        self.pitch, self.roll = r.stdout.split()
        self.n = 0

    def scenario(self, name: str, dur: float) -> Path:
        p = self.tmp / f"{name}.toml"
        p.write_text(SCENARIO.format(name=name, dur=dur))
        return p

    def argv(self, out: Path, scn: Path, coeffs: str | None = None) -> list[str]:
        coeffs = coeffs or f"{self.pitch},{self.roll}"
        return [sys.executable, "-m", "fcsitl", "sitl", "--coeffs", coeffs, "--scenario", str(scn), "--out", str(out)]

    def out(self, name: str) -> Path:
        self.n += 1
        return self.tmp / f"run{self.n}-{name}"


class Run:
    """A started ``fcsitl sitl``: its stderr lines with their arrival times, in a thread."""

    def __init__(self, ctx: Ctx, argv: list[str], preexec: Callable[[], None] | None = None):
        def child() -> None:
            # SIGINT as a terminal's foreground job has it: a shell starts background jobs with
            # SIGINT ignored, and an ignored signal stays ignored across exec
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            if preexec:
                preexec()

        self.t0 = time.monotonic()
        self.p = subprocess.Popen(
            argv + ctx.figures,
            cwd=ctx.tmp,
            env=ctx.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,  # its own process group: a signal to it is what a terminal sends
            preexec_fn=child,
        )
        self.lines: list[tuple[float, str]] = []
        self.cv = threading.Condition()
        self.t = threading.Thread(target=self._read, daemon=True)
        self.t.start()

    def _read(self) -> None:
        assert self.p.stderr is not None
        for line in self.p.stderr:
            with self.cv:
                self.lines.append((time.monotonic(), line))
                self.cv.notify_all()
        with self.cv:
            self.cv.notify_all()

    def wait_for(self, text: str, timeout: float = 300) -> bool:
        deadline = time.monotonic() + timeout
        with self.cv:
            while not any(text in ln for _, ln in self.lines):
                if (self.p.poll() is not None and not self.t.is_alive()) or time.monotonic() > deadline:
                    return False
                self.cv.wait(0.2)
            return True

    def finish(self, timeout: float = 600) -> int:
        try:
            self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.p.pid, signal.SIGKILL)
            self.p.wait()
        self.t.join(10)
        return self.p.returncode

    def text(self) -> str:
        return "".join(ln for _, ln in self.lines)

    def gcs(self) -> tuple[str, int] | None:
        m = re.search(r"gcs (127\.0\.0\.1):(\d+)", self.text())
        return (m.group(1), int(m.group(2))) if m else None


def processes_using(path: Path) -> list[int]:
    """Live processes whose command line names ``path``."""
    key, pids = str(path).encode(), []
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


def leftovers(path: Path, wait_s: float = 30) -> int:
    """Processes still naming ``path`` after up to ``wait_s`` (children finishing their files)."""
    deadline = time.monotonic() + wait_s
    while processes_using(path) and time.monotonic() < deadline:
        time.sleep(0.2)
    return len(processes_using(path))


def tlog_check(path: Path) -> dict:
    """Records of a .tlog (8-byte stamp + MAVLink 2 frame): good, bad CRC, and where it lost framing."""
    from pymavlink.dialects.v20 import common as mavlink

    data, i, good, bad = path.read_bytes(), 0, 0, 0
    desync = None
    while i < len(data):
        j = i + 8
        if len(data) - i < 8 + 12 or data[j] != 0xFD:
            desync = i
            break
        n = 12 + data[j + 1] + (13 if data[j + 2] & 1 else 0)
        frame = data[j : j + n]
        if len(frame) < n:
            desync = i
            break
        try:
            ok = bool(mavlink.MAVLink(None).parse_buffer(frame))
        except mavlink.MAVError:
            ok = False
        good, bad = good + ok, bad + (not ok)
        i = j + n
    return {"records": good + bad, "bad_crc": bad, "unframed_at": desync, "bytes": len(data)}


def csv_info(path: Path) -> dict:
    lines = path.read_text(errors="replace").splitlines()
    if not lines:
        return {"rows": 0, "bytes": path.stat().st_size}
    cols = lines[0].split(",")
    rows = [r.split(",") for r in lines[1:]]
    whole = [r for r in rows if len(r) == len(cols)]
    info: dict[str, Any] = {"rows": len(rows), "partial_rows": len(rows) - len(whole), "bytes": path.stat().st_size}
    try:
        a = cols.index("armed")
        flags = [float(r[a]) for r in whole]
        first = flags.index(1.0) if 1.0 in flags else len(flags)
        info["disarmed_after_arming"] = sum(1 for f in flags[first:] if f == 0.0)
        ur, up = cols.index("u_roll"), cols.index("u_pitch")
        info["both_saturated"] = sum(1 for r in whole if abs(float(r[ur])) >= SAT and abs(float(r[up])) >= SAT)
        info["unanswered"] = sum(1 for r in whole if float(r[cols.index("answered")]) == 0.0)
    except (ValueError, IndexError):
        pass
    return info


def folder(out: Path, expected_rows: int | None = None) -> dict:
    """What a run folder holds: files, temporary files, plant.csv rows, .tlog integrity, the summary."""
    r: dict[str, Any] = {"folder": out.exists()}
    if not out.exists():
        return r
    names = sorted(p.name for p in out.iterdir())
    r["files"] = [n for n in FILES if n in names]
    r["missing"] = [n for n in FILES if n not in names]
    r["tmp_left"] = [n for n in names if n.endswith(".tmp")]
    if "plant.csv" in names:
        r["plant_csv"] = csv_info(out / "plant.csv")
        if expected_rows is not None:
            r["plant_csv"]["expected"] = expected_rows
    if "firmware.stderr" in names:  # the firmware's stderr goes to this file, not to the orchestrator's
        r["firmware_stderr_tracebacks"] = (out / "firmware.stderr").read_text(errors="replace").count("Traceback (")
    for t in ("gcs.tlog", "hil.tlog"):
        if t in names:
            r[t] = tlog_check(out / t)
    if "summary.json" in names:
        try:
            s = json.loads((out / "summary.json").read_text())
        except ValueError as e:
            r["summary"] = f"not JSON: {e}"
        else:
            r["summary"] = verdict(s)
    return r


def verdict(s: dict) -> dict:
    req = s.get("requirements") if isinstance(s.get("requirements"), dict) else {}
    run = s.get("run") or {}
    return {
        "state": s.get("state", "(no state)"),
        "ok": s.get("ok"),
        "exit_code": s.get("exit_code"),
        "interference": [f.get("name") for f in s.get("interference") or []],
        "requirements_failed": (req or {}).get("failed"),
        "error": (s.get("error") or "")[:200] or None,
        "scenario": (s.get("scenario") or {}).get("name") if isinstance(s.get("scenario"), dict) else s.get("scenario"),
        "cycles": run.get("cycles"),
        "stale_controls": run.get("stale_controls"),
        "incomplete": sorted(s.get("incomplete") or []),
    }


def stderr_info(text: str) -> dict:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    tb = text.count("Traceback (most recent call last)")
    tail = text[text.find("Traceback") :] if tb else ""
    return {
        "stderr_lines": len(lines),
        "tracebacks": tb,
        "traceback_in_import": bool(
            tb and ("<frozen importlib" in tail or re.search(r"^\s*(import|from) \S+", tail, re.M))
        ),
        "last_line": (lines[-1] if lines else "")[:200],
    }


class Intruder:
    """A pymavlink ground station of its own on the firmware's GCS port."""

    def __init__(self, gcs: tuple[str, int]):
        from pymavlink.dialects.v20 import common as mavlink

        self.ml = mavlink
        self.gcs = gcs
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.gcs)

    def disarm(self) -> None:
        ml = self.ml
        self.send(self.mav.command_long_encode(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))

    def saturate(self, seconds: float) -> int:
        ml, n = self.ml, 0
        for name, value in (("SP_SOURCE", 2.0), ("SP_RATE_MAX", 20.0)):
            kind = ml.MAV_PARAM_TYPE_INT32 if name == "SP_SOURCE" else ml.MAV_PARAM_TYPE_REAL32
            self.send(self.mav.param_set_encode(1, 1, name.encode(), value, kind))
            time.sleep(0.05)
        sp = self.mav.set_attitude_target_encode(0, 1, 1, 128 | 64 | 4, [1, 0, 0, 0], 20.0, -20.0, 0.0, 0.0)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.send(sp)
            n += 1
            time.sleep(0.005)
        return n


def intruded(ctx: Ctx, name: str, act: Callable[[Intruder], Any], dur: float) -> dict:
    out = ctx.out(name)
    run = Run(ctx, ctx.argv(out, ctx.scenario(name, dur)))
    acted = None
    if run.wait_for("armed; flying"):
        gcs = run.gcs()
        if gcs:
            time.sleep(0.5)
            intr = Intruder(gcs)
            acted = act(intr)
            intr.sock.close()
    code = run.finish()
    return {
        "scenario_s": dur,
        "intruder": acted if acted is not None else "did not act",
        "exit": code,
        **stderr_info(run.text()),
        **folder(out, round(dur * RATE_HZ)),
        "leftover_processes": leftovers(out),
    }


def f_disarm(ctx: Ctx) -> dict:
    return intruded(ctx, "disarm", lambda i: (i.disarm(), "DISARM sent 0.5 s into the flight")[1], ctx.duration)


def f_setpoints(ctx: Ctx) -> dict:
    return intruded(ctx, "setpoints", lambda i: f"{i.saturate(4.0)} setpoints in 4 s", ctx.duration)


def order_file(ctx: Ctx, n: int) -> Path:
    """A stable n-state pitch controller (diagonal 0.5), built by this tree (tools/bad_files.py)."""
    from tools.bad_files import order_doc

    p = ctx.tmp / f"order{n}.json"
    p.write_text(json.dumps(order_doc(n)))
    return p


def fly_order(ctx: Ctx, n: int, dur: float) -> dict:
    out = ctx.out(f"order{n}")
    f = order_file(ctx, n)
    t0 = time.monotonic()
    run = Run(ctx, ctx.argv(out, ctx.scenario(f"order{n}", dur), f"{f},{ctx.roll}") + ["--realtime"])
    code = run.finish(900)
    return {
        "states": n,
        "file_mb": round(f.stat().st_size / 1e6, 1),
        "scenario_s": dur,
        "exit": code,
        "wall_s": round(time.monotonic() - t0, 1),
        **stderr_info(run.text()),
        **folder(out, round(dur * RATE_HZ)),
        "leftover_processes": leftovers(out),
    }


def f_order5000(ctx: Ctx) -> dict:
    r = {"order5000": fly_order(ctx, 5000, 0.5)}
    if r["order5000"]["exit"] == 2:  # refused: what the largest accepted order does now
        r["order200"] = fly_order(ctx, 200, 0.5)
    return r


def f_same_out(ctx: Ctx) -> dict:
    out = ctx.out("same")
    first = Run(ctx, ctx.argv(out, ctx.scenario("first", ctx.duration)))
    second_code, second_err = None, ""
    if first.wait_for("armed; flying"):
        second = Run(ctx, ctx.argv(out, ctx.scenario("second", 2.0)))
        second_code = second.finish()
        second_err = second.text()
    code = first.finish()
    return {
        "first_exit": code,
        "second_exit": second_code,
        "second_stderr": stderr_info(second_err),
        "first_stderr_tracebacks": stderr_info(first.text())["tracebacks"],
        **folder(out, round(ctx.duration * RATE_HZ)),
        "expected_second_rows": round(2.0 * RATE_HZ),
        "leftover_processes": leftovers(out),
    }


def signalled(ctx: Ctx, name: str, anchor: str, delay: float, sig: str, dur: float) -> dict:
    out = ctx.out(name)
    run = Run(ctx, ctx.argv(out, ctx.scenario(name, dur)))
    acted = False
    if anchor == "" or run.wait_for(anchor):
        time.sleep(delay)
        try:
            if run.p.poll() is not None:  # already exited (a zombie's group would still take the signal)
                raise ProcessLookupError
            if sig == "SIGINT to the group":
                os.killpg(run.p.pid, signal.SIGINT)
            else:
                run.p.kill()
            acted = True
        except ProcessLookupError:
            pass
    code = run.finish()
    return {
        "signal": f"{sig} at {anchor or 'start'!r} + {delay} s" if acted else "not sent (the run had already exited)",
        "scenario_s": dur,
        "exit": code,
        **stderr_info(run.text()),
        **folder(out, round(dur * RATE_HZ)),
        "leftover_processes": leftovers(out),
    }


def f_interrupt(ctx: Ctx) -> dict:
    r = {  # the instant just after the disarm is a race with the plant's writing: three tries
        f"after_disarm_{i}": signalled(ctx, f"int-disarm{i}", "disarmed", 0.0, "SIGINT to the group", ctx.duration)
        for i in (1, 2, 3)
    }
    return {
        **r,
        "mid_flight": signalled(ctx, "int-flight", "armed; flying", 0.3, "SIGINT to the group", ctx.duration),
    }


def f_kill(ctx: Ctx) -> dict:
    return signalled(ctx, "kill", "armed; flying", 0.3, "SIGKILL of the orchestrator", ctx.duration)


def f_full_disk(ctx: Ctx) -> dict:
    out = ctx.out("disk")
    limit = 60_000

    def fsize() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    run = Run(ctx, ctx.argv(out, ctx.scenario("disk", 2.0)), preexec=fsize)
    code = run.finish()
    text = run.text()
    return {
        "limit_bytes": limit,
        "scenario_s": 2.0,
        "exit": code,
        **stderr_info(text),
        "traceback_from": sorted(set(re.findall(r"(fcsitl/plant|firmware_model|fcsitl/sitl)/", text))),
        "cannot_write_lines": [ln for ln in text.splitlines() if "cannot write" in ln],
        **folder(out, round(2.0 * RATE_HZ)),
        "leftover_processes": leftovers(out),
    }


def f_early_ctrl_c(ctx: Ctx) -> dict:
    r = {}
    for delay in (0.1, 0.25, 0.5, 1.0, 2.0, 3.0):
        x = signalled(ctx, f"early{delay}", "", delay, "SIGINT to the group", 2.0)
        keys = ("signal", "exit", "tracebacks", "traceback_in_import", "last_line", "folder", "leftover_processes")
        r[f"{delay}s"] = {k: x.get(k) for k in keys}
        r[f"{delay}s"]["summary_state"] = (x.get("summary") or {}).get("state") if x.get("folder") else None
    return r


FINDINGS: dict[str, tuple[str, Callable[[Ctx], dict]]] = {
    "disarm": ("a third party disarms mid-flight", f_disarm),
    "setpoints": ("injected setpoints saturate both axes", f_setpoints),
    "order5000": ("a 5000-state controller in real time", f_order5000),
    "same_out": ("two runs with the same --out", f_same_out),
    "interrupt": ("SIGINT just after disarm / mid-flight", f_interrupt),
    "kill": ("SIGKILL of the orchestrator", f_kill),
    "full_disk": ("a full disk (RLIMIT_FSIZE)", f_full_disk),
    "early_ctrl_c": ("Ctrl-C in the first 3 s", f_early_ctrl_c),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--src", default=str(ROOT), metavar="DIR", help="checkout whose fcsitl is run (default: this one)")
    ap.add_argument(
        "--only", action="append", choices=list(FINDINGS), metavar="NAME", help=f"one of {', '.join(FINDINGS)}"
    )
    ap.add_argument(
        "--duration", type=float, default=30.0, help="scenario length of the flights [s] (default 30: 12 000 cycles)"
    )
    ap.add_argument("--json", action="store_true", help="one JSON object per finding on stdout")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder (its path on stderr)")
    args = ap.parse_args(argv)
    src = Path(args.src).resolve()
    if not (src / "fcsitl").is_dir():
        ap.error(f"--src {src}: no fcsitl package there")
    tmp = Path(tempfile.mkdtemp(prefix="attack-results-"))
    try:
        ctx = Ctx(src, tmp, args.duration)
        for name in args.only or list(FINDINGS):
            what, fn = FINDINGS[name]
            t0 = time.monotonic()
            r = {"finding": name, "what": what, **fn(ctx), "measure_s": round(time.monotonic() - t0, 1)}
            if args.json:
                print(json.dumps(r, default=str), flush=True)
            else:
                print(f"== {name}: {what}")
                for k, v in r.items():
                    if k not in ("finding", "what"):
                        print(f"   {k}: {json.dumps(v, default=str)}")
                sys.stdout.flush()
    finally:
        if args.keep:
            print(f"attack_results: kept {tmp}", file=sys.stderr)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
