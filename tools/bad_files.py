#!/usr/bin/env python
"""Re-run issue 14 §5's bad files through the commands and print what each command did.

Every case builds its bad file in a temporary folder and runs one command on it as a child
process (``python -m fcsitl ...``, ``python -m firmware_model ...``), then reports: the exit
code, the number of lines on stderr, whether a traceback was printed, whether the output
folder was created, the wall time and the child's peak memory (``ru_maxrss``), and the last
line of stderr. A child that accepts a file it should refuse is stopped by ``--duration`` (the
firmware) or by the time-out (``TIMEOUT``).

``--src DIR`` imports the commands from another checkout (e.g. the commit before the fix) while
the files are built by this one, so before and after see the same files. Every child runs with
its address space limited to ``--memory-gb`` (default 4): a command that reads ``/dev/zero``
fails with MemoryError there instead of eating the machine.

Usage::

    python tools/bad_files.py                      # every case against this tree
    python tools/bad_files.py --src ../before      # the same files against another checkout
    python tools/bad_files.py order_5000 two_input --json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware_model import coeffs  # noqa: E402
from firmware_model.testing import pi_doc  # noqa: E402

SCENARIO = """\
[scenario]
name = "bad"
duration_s = 2.0

[noise]
gyro_std_rad_s = 0.0

[[events]]
time_s = 0.5
axis = "pitch"
kind = "step"
amplitude = 0.1
"""


def _doc(mutate: Callable[[dict], None] | None = None, axis: str = "pitch") -> dict:
    d = pi_doc(axis=axis)
    d.pop("sha256")
    d.update(airframe="joker3", method="hinf")
    d["continuous"] = {"A": [[0.0]], "B": [[1.0]], "C": [[2.0]], "D": [[0.5]]}
    d["provenance"] = {"airframe_source": "shipped:joker3"}
    if mutate:
        mutate(d)
    return coeffs.finalize(d)


def _write(p: Path, d: dict, **kw) -> Path:
    p.write_text(json.dumps(d, **kw))
    return p


def _order(n: int) -> Callable[[dict], None]:
    def mutate(d: dict) -> None:
        A = [[0.0] * n for _ in range(n)]
        for i in range(n):
            A[i][i] = 0.5
        d["discrete"].update(A=A, B=[[0.001]] * n, C=[[1.0] * n])
        d.pop("anti_windup", None)
        d.pop("continuous", None)

    return mutate


def order_doc(n: int) -> dict:
    """A finalized, stable ``n``-state pitch controller document (diagonal 0.5, the oversized-file
    cases' shape; tools/attack_results.py builds its step-budget files with it)."""
    return _doc(_order(n))


def _nan(p: Path) -> Path:
    d = _doc()
    d["discrete"]["A"][0][0] = float("nan")
    return _write(p, d, allow_nan=True)


def _sparse(p: Path, size: int) -> Path:
    with open(p, "wb") as f:
        f.truncate(size)
    return p


def _fifo(p: Path) -> Path:
    os.mkfifo(p)
    return p


def _link(p: Path) -> Path:
    os.symlink("/dev/zero", p)
    return p


def _scenario(p: Path, old: str, new: str) -> Path:
    p.write_text(SCENARIO.replace(old, new))
    return p


def _airframe(p: Path, old: str, new: str) -> Path:
    text = (ROOT / "fcsitl" / "data" / "joker3.toml").read_text()
    p.write_text(text.replace(old, new))
    return p


def _two_inputs(d: dict) -> None:
    # a two-input layout of no known form ([rate_cmd, rate] is the two_dof form, which analyze takes)
    d["inputs"] = [{"name": "rate_error", "unit": "rad/s"}, {"name": "rate", "unit": "rad/s"}]
    d["discrete"].update(B=[[0.0025, -0.0025]], D=[[0.5, -0.5]])
    d["continuous"].update(B=[[1.0, -1.0]], D=[[0.5, -0.5]])


FW = ["-m", "firmware_model", "--duration", "1", "--hil", "127.0.0.1:0", "--gcs", "127.0.0.1:0"]
#: name -> (what, file builder (folder) -> path, argv with {f} (the file) and {o} (output folder), time-out [s])
CASES: dict[str, tuple[str, Callable[[Path], Path], list[str], float]] = {
    "dev_zero": (
        "coefficient file: a symlink to /dev/zero",
        lambda t: _link(t / "c.json"),
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"],
        60,
    ),
    "fifo": (
        "coefficient file: a FIFO",
        lambda t: _fifo(t / "c.json"),
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"],
        20,
    ),
    "utf16": (
        "coefficient file in UTF-16 with BOM",
        lambda t: (t / "c.json").write_bytes(json.dumps(_doc()).encode("utf-16")) and t / "c.json",
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"],
        60,
    ),
    "latin1_scenario": (
        "scenario with a Latin-1 byte",
        lambda t: (t / "s.toml").write_bytes(b"# caf\xe9\n" + SCENARIO.encode()) and t / "s.toml",
        ["-m", "fcsitl", "sitl", "--scenario", "{f}", "--out", "{o}"],
        60,
    ),
    "deep_json": (
        "coefficient file nested 200 000 deep",
        lambda t: (t / "c.json").write_text('{"a": ' + "[" * 200_000 + "]" * 200_000 + "}") and t / "c.json",
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"],
        60,
    ),
    "anti_windup_5": (
        "coefficient file with anti_windup = 5",
        lambda t: _write(t / "c.json", _doc(lambda d: d.update(anti_windup=5))),
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"],
        60,
    ),
    "input_name_list": (
        "coefficient file with an input name given as a list",
        lambda t: _write(t / "c.json", _doc(lambda d: d["inputs"][0].update(name=["rate_error"]))),
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"],
        60,
    ),
    "two_input": (
        "a two-input controller of no known form given to analyze",
        lambda t: _write(t / "c.json", _doc(_two_inputs)),
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}", "--no-robust"],
        120,
    ),
    "airframe_source_dev_zero": (
        "coefficient file naming /dev/zero as its airframe source",
        lambda t: _write(t / "c.json", _doc(lambda d: d.update(provenance={"airframe_source": "/dev/zero"}))),
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"],
        60,
    ),
    "sample_rate_true": (
        "firmware: sample_rate_hz = true",
        lambda t: _write(t / "c.json", _doc(lambda d: d.update(sample_rate_hz=True) or d["discrete"].update(dt=1.0))),
        [*FW, "--coeffs", "{f}", "--stats-file", "{f}.stats"],
        30,
    ),
    "numbers_as_strings": (
        "firmware: matrix entries and limits as strings",
        lambda t: _write(
            t / "c.json", _doc(lambda d: d["discrete"].update(D=[["0.5"]]) or d["actuator"].update(min="-1"))
        ),
        [*FW, "--coeffs", "{f}", "--stats-file", "{f}.stats"],
        30,
    ),
    "nan_matrix": (
        "coefficient file with a NaN in discrete.A",
        lambda t: _nan(t / "c.json"),
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"],
        60,
    ),
    "file_200mb": (
        "a 200 MB coefficient file",
        lambda t: _sparse(t / "c.json", 200 * 10**6),
        ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"],
        120,
    ),
    "order_5000": (
        "firmware: a 5000-state controller (compact JSON)",
        lambda t: _write(t / "c.json", _doc(_order(5000))),
        [*FW, "--coeffs", "{f}", "--stats-file", "{f}.stats"],
        300,
    ),
    "order_201": (
        "firmware: a 201-state controller (one above the maximum)",
        lambda t: _write(t / "c.json", _doc(_order(201))),
        [*FW, "--coeffs", "{f}", "--stats-file", "{f}.stats"],
        60,
    ),
    "amplitude_1e300": (
        "scenario: a rate step of 1e300",
        lambda t: _scenario(t / "s.toml", "amplitude = 0.1", "amplitude = 1e300"),
        ["-m", "fcsitl", "sitl", "--scenario", "{f}", "--out", "{o}"],
        180,
    ),
    "loop_rate_1e9": (
        "airframe: loop_rate_hz = 1e9, fcsitl design",
        lambda t: _airframe(t / "a.toml", "loop_rate_hz = 400.0", "loop_rate_hz = 1e9"),
        ["-m", "fcsitl", "design", "--method", "hinf", "--axis", "pitch", "--airframe", "{f}", "-o", "{o}/x.json"],
        180,
    ),
    "gyro_noise_1e6": (
        "scenario: gyro noise 1e6 rad/s",
        lambda t: _scenario(t / "s.toml", "gyro_std_rad_s = 0.0", "gyro_std_rad_s = 1e6"),
        ["-m", "fcsitl", "sitl", "--scenario", "{f}", "--out", "{o}"],
        180,
    ),
}


def run_case(name: str, src: Path, memory_gb: float) -> dict:
    what, build, argv, timeout = CASES[name]
    with tempfile.TemporaryDirectory(prefix="badfile-") as tmp:
        t = Path(tmp)
        f = build(t)
        out = t / "out"
        cmd = [sys.executable, *(a.format(f=f, o=out) for a in argv)]
        env = {**os.environ, "PYTHONPATH": str(src), "FCSITL_CACHE_DIR": str(t / "cache")}
        limit = int(memory_gb * 2**30)

        def limit_memory() -> None:
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

        t0 = time.perf_counter()
        p = subprocess.Popen(
            cmd,
            cwd=t,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=open(t / "stderr", "w"),  # noqa: SIM115 - closed with the folder
            preexec_fn=limit_memory,
        )
        timed_out = False
        deadline = time.monotonic() + timeout
        while True:
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > deadline:
                timed_out = True
                p.kill()
                pid, status, usage = os.wait4(p.pid, 0)
                break
            time.sleep(0.02)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        err = (t / "stderr").read_text(errors="replace")
        lines = [ln for ln in err.splitlines() if ln.strip()]
        return {
            "case": name,
            "what": what,
            "exit": "TIMEOUT" if timed_out else p.returncode,
            "stderr_lines": len(lines),
            "traceback": "Traceback" in err,
            "output_created": out.exists(),
            "wall_s": round(wall, 2),
            "max_rss_mb": round(usage.ru_maxrss / 1024, 1),
            "last_line": (lines[-1] if lines else "")[:160],
        }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cases", nargs="*", metavar="CASE", help=f"cases to run (default: all): {', '.join(CASES)}")
    ap.add_argument("--src", default=str(ROOT), help="checkout the commands are imported from")
    ap.add_argument("--memory-gb", type=float, default=4.0, help="address-space limit of each child [GiB]")
    ap.add_argument("--json", action="store_true", help="one JSON object per case on stdout")
    args = ap.parse_args(argv)
    src = Path(args.src).resolve()
    unknown = [c for c in args.cases if c not in CASES]
    if unknown:
        ap.error(f"unknown case {', '.join(unknown)}; cases: {', '.join(CASES)}")
    for name in args.cases or list(CASES):
        r = run_case(name, src, args.memory_gb)
        if args.json:
            print(json.dumps(r), flush=True)
        else:
            print(
                f"{name:26s} exit {r['exit']!s:7s} lines {r['stderr_lines']:3d} "
                f"traceback {'yes' if r['traceback'] else 'no ':3s} out {'yes' if r['output_created'] else 'no ':3s} "
                f"{r['wall_s']:7.2f} s {r['max_rss_mb']:7.1f} MB  {r['last_line']}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
