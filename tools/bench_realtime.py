#!/usr/bin/env python3
"""Benchmark: real-time SITL flights at 400 Hz, one ground station streaming at the default rates
(the run's own GCS link), against a bare Python ``select`` loop at the same rate in the same run.

For each source tree given (``--tree DIR``, run with ``PYTHONPATH=DIR``; default: this checkout),
rounds alternated so the machine's load hits them alike: one ``fcsitl sitl --realtime`` flight of
``--duration`` seconds, and just before it a bare 400 Hz ``select`` deadline loop in this process
(``tools/bench_loop.py bare_loop_jitter``; under normal scheduling, and under SCHED_FIFO as this
tree's loops run). Reported per flight: the firmware's overruns (while armed when the tree counts
them), the plant's cycles stepped on without a fresh answer, the firmware's wake-up latency
(cycle start minus deadline) and period jitter p99, and their ratio to the bare loop's.
``--hog`` runs a CPU-bound process beside everything (a loaded machine).

Usage: python tools/bench_realtime.py [--tree DIR ...] [--rounds 2] [--duration 60] [--hog] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(HERE / "tools"))
sys.path.insert(0, str(HERE))

from bench_loop import HOG, bare_loop_jitter  # noqa: E402

from firmware_model.rtsched import DEFAULT_PRIORITY  # noqa: E402

SCENARIO = """
[scenario]
name = "realtime_bench"
duration_s = {dur}
mode = "rate"
[[events]]
time_s = 0.5
axis = "both"
kind = "step"
amplitude = 0.1
[[events]]
time_s = 3.0
axis = "both"
kind = "step"
amplitude = -0.1
"""


def fly(tree: Path, scenario: Path, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    argv = [sys.executable, "-m", "fcsitl", "sitl", "--realtime", "--quiet", "--json", "--figures", "none"]
    argv += ["--scenario", str(scenario), "--out", str(out)]
    p = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=str(tree), timeout=600)
    s = json.loads(p.stdout) if p.stdout.strip().startswith("{") else {}
    fw = json.loads((out / "firmware_stats.json").read_text())
    pl = json.loads((out / "plant_stats.json").read_text())
    return {
        "exit_code": p.returncode,
        "interference": [f["name"] for f in s.get("interference", [])],
        "cycles": pl.get("cycles"),
        "fw_overruns": fw.get("overruns"),
        "fw_overruns_armed": fw.get("overruns_armed"),
        "stepped_on": pl.get("stepped_on"),
        "stale_controls": pl.get("stale_controls"),
        "fw_wake_p99_us": fw["latency_us"]["p99"],
        "fw_wake_max_us": fw["latency_us"]["max"],
        "fw_jitter_p99_us": fw["jitter_us"]["p99"],
        "fw_scheduling": (fw.get("scheduling") or {}).get("state", "other"),
        "plant_scheduling": (pl.get("scheduling") or {}).get("state", "other"),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tree", action="append", default=None, help="source tree to fly (repeatable)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--duration", type=float, default=60.0, help="flight length [s]")
    ap.add_argument("--baseline-seconds", type=float, default=10.0, help="bare loop run before each flight [s]")
    ap.add_argument("--hog", action="store_true", help="a CPU-bound process beside everything")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    trees = [Path(t).resolve() for t in (args.tree or [str(HERE)])]
    rows = []
    hog = subprocess.Popen([sys.executable, "-c", HOG]) if args.hog else None
    try:
        with tempfile.TemporaryDirectory() as tmp:
            scn = Path(tmp) / "s.toml"
            scn.write_text(SCENARIO.format(dur=args.duration))
            for r in range(args.rounds):
                for i, tree in enumerate(trees):
                    bare = {
                        "normal": bare_loop_jitter(400.0, args.baseline_seconds, 0),
                        "fifo": bare_loop_jitter(400.0, args.baseline_seconds, DEFAULT_PRIORITY),
                    }
                    f = fly(tree, scn, Path(tmp) / f"r{r}_{i}")
                    base = bare["fifo" if f["fw_scheduling"] == "fifo" else "normal"]
                    f.update(
                        tree=str(tree),
                        round=r,
                        bare=bare,
                        ratio_wake_p99=f["fw_wake_p99_us"] / max(base["wake_p99_us"], 1e-9),
                        ratio_jitter_p99=f["fw_jitter_p99_us"] / max(base["jitter_p99_us"], 1e-9),
                    )
                    rows.append(f)
                    if not args.json:
                        print(
                            f"{tree.name:>16} r{r} exit {f['exit_code']} {f['fw_scheduling']:>5}: overruns "
                            f"{f['fw_overruns']} (armed {f['fw_overruns_armed']}), stepped on {f['stepped_on']} "
                            f"of {f['cycles']}; wake p99 {f['fw_wake_p99_us']:.0f} us (bare {base['wake_p99_us']:.0f}, "
                            f"ratio {f['ratio_wake_p99']:.2f}), jitter p99 {f['fw_jitter_p99_us']:.0f} us (bare "
                            f"{base['jitter_p99_us']:.0f}, ratio {f['ratio_jitter_p99']:.2f}); bare normal "
                            f"{bare['normal']['overruns']} overruns, p99 {bare['normal']['wake_p99_us']:.0f} us; "
                            f"interference {f['interference']}",
                            flush=True,
                        )
    finally:
        if hog is not None:
            hog.kill()
            hog.wait(5)
    if args.json:
        print(json.dumps({"flights": rows, "duration_s": args.duration, "hog": args.hog}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
