#!/usr/bin/env python3
"""Benchmark of ``fcsitl campaign`` (issue 10): ratios measured in one run.

The flights: the default 8 s scenario at 400 Hz, the µ pair (order 6, designed once and cached),
the default campaign's parameter box (δ of both axes, servo bandwidth, transport delay, gyro
noise and bias), 10 000 flights (the box's vertices and Sobol points).

* **batch vs SITL**: throughput of the in-process campaign (its flying phase, ``timing.sampling_s``
  of summary.json, which includes building every flight's inputs) against one two-process
  ``fcsitl sitl`` flight of the same scenario (end-to-end wall time of the command) - target >= 500x;
* **batch vs scalar**: the same against the same flights flown one at a time through the scalar
  code (:func:`fcsitl.campaign.scalar.fly_scalar`: the SITL plant's FlightCore and the firmware's
  Firmware class in one process, no sockets; ``--scalar-flights`` of them, timed) - target >= 100x;
* **Dask**: the flying phase with ``--workers 2`` against ``--workers 1`` - target >= 1.6x;
* **memory**: peak RSS of the campaign process for 100 000 flights against 10 000 - target <= 1.2x;
* **phases** (issue 21 §3): one pair (H∞), 10 000 flights with the worst-case search, the SITL
  replays and the µ cross-check on: search + replays + cross-check against the flying phase -
  target <= 1.0x; the search's flights per second (every flight its differential evolutions
  evaluated, over ``timing.search_s``) against the flying phase's - target >= 0.5x.

Every campaign runs as a child process (``python -m fcsitl campaign``); its peak RSS comes from
``os.wait4``. Prints one JSON object (``--json``) or a table.

Timings on a shared machine are disturbed by the other jobs: each timing is taken ``--repeat``
times, interleaved (a SITL flight, the scalar flights and the batch in each round; one and two
workers alternating), and the fastest round counts; every round's time and the load average
before it are printed beside it. The memory runs are not repeated (peak RSS does not depend on
the load).

    python tools/bench_campaign.py                  # everything (about 20-30 min on 2 cores)
    python tools/bench_campaign.py --skip-memory    # without the 100 000-flight run
    python tools/bench_campaign.py --only dask --repeat 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BASE_FLIGHTS = 10_000
BIG_FLIGHTS = 100_000


def campaign_toml(total: int, files: dict, chunk: int, phases: bool = False) -> str:
    import tomli_w

    from fcsitl.airframe import load_airframe
    from fcsitl.campaign.params import parse_parameters
    from fcsitl.campaign.spec import DEFAULT_PARAMETERS

    P = len(parse_parameters(DEFAULT_PARAMETERS, load_airframe()))
    doc = {
        "campaign": {"name": "bench", "flights": total - 2**P, "chunk": chunk, "seed": 1, "scenario": "default"},
        "controllers": {"mu": [str(files["pitch"]), str(files["roll"])]},
        "parameters": DEFAULT_PARAMETERS,
        "search": {"enabled": phases},
        "replay": {"enabled": phases},
        "crosscheck": {"enabled": phases},
        "figures": {"enabled": False},
    }
    return tomli_w.dumps(doc)


def run_campaign(tmp: Path, tag: str, total: int, files: dict, chunk: int, extra=(), phases: bool = False) -> dict:
    """Run one campaign as a child process; its summary, wall time and peak RSS."""
    f = tmp / f"{tag}.toml"
    f.write_text(campaign_toml(total, files, chunk, phases))
    out = tmp / tag
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    p = subprocess.Popen(
        [sys.executable, "-m", "fcsitl", "campaign", str(f), "--out", str(out), "-q", *extra],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    err = p.stderr.read()
    if p.returncode != 0:
        raise SystemExit(f"campaign {tag} failed ({p.returncode}): {err}")
    s = json.loads((out / "summary.json").read_text())
    return {
        "flights": s["flights_per_controller"],
        "sampling_s": s["timing"]["sampling_s"],
        "wall_s": wall,
        "peak_rss_mb": ru.ru_maxrss / 1024.0,
        # CPU of the campaign and the processes it waited for (the Dask workers): cores actually got
        "cpu_s": ru.ru_utime + ru.ru_stime,
        "cores_used": (ru.ru_utime + ru.ru_stime) / wall,
        "executor": s["executor"],
        "timing": s["timing"],
        "search_evaluations": sum(
            int((st.get("worst_searched") or {}).get("evaluations") or 0)
            for c in s["controllers"].values()
            for st in c["requirements"].values()
        ),
        "replays": len(
            {
                st["replay"]["folder"]
                for c in s["controllers"].values()
                for st in c["requirements"].values()
                if "replay" in st
            }
        ),
    }


def scalar_rate(files: dict, n: int) -> dict:
    """Flights per second of the scalar code on the first ``n`` sampled flights of the plan."""
    from fcsitl.airframe import load_airframe
    from fcsitl.campaign.engine import make_plan
    from fcsitl.campaign.flights import FlightBuilder
    from fcsitl.campaign.params import parse_parameters
    from fcsitl.campaign.scalar import fly_scalar
    from fcsitl.campaign.spec import DEFAULT_PARAMETERS
    from fcsitl.scenario import load_scenario

    af = load_airframe()
    params = parse_parameters(DEFAULT_PARAMETERS, af)
    plan = make_plan(params, BASE_FLIGHTS - 2 ** len(params), "sobol", 1)
    fb = FlightBuilder(af, load_scenario("default"), params, af.loop_rate_hz)
    first = 2 ** len(params)
    t0 = time.perf_counter()
    for i in range(first, first + n):
        v = fb.values(plan.values(i, i + 1)[0])
        fly_scalar(files, fb.airframe(v), fb.scenario(v), af.loop_rate_hz, int(plan.seeds[i]))
    dt = time.perf_counter() - t0
    return {"flights": n, "wall_s": dt, "flights_per_s": n / dt}


def sitl_rate(files: dict, tmp: Path) -> dict:
    """One two-process ``fcsitl sitl`` flight of the default scenario, end to end."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "fcsitl",
            "sitl",
            "--coeffs",
            f"{files['pitch']},{files['roll']}",
            "--out",
            str(tmp / "sitl"),
            "--quiet",
            "--json",
        ],
        env=env,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    if p.returncode not in (0,):
        raise SystemExit(f"fcsitl sitl failed ({p.returncode}): {p.stderr}")
    return {"wall_s": wall, "flights_per_s": 1.0 / wall}


def _best(runs: list[dict], key: str) -> dict:
    """The run with the smallest ``key`` (the least disturbed by the other jobs on the machine),
    with every run's ``key`` and load average beside it."""
    best = dict(min(runs, key=lambda r: r[key]))
    best["runs_" + key] = [r[key] for r in runs]
    best["runs_load1"] = [r["load1"] for r in runs]
    return best


def _timed(fn, *args) -> dict:
    load1 = os.getloadavg()[0]
    r = fn(*args)
    r["load1"] = load1
    return r


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="examples:\n  python tools/bench_campaign.py --json\n  python tools/bench_campaign.py --only dask --repeat 3",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--chunk", type=int, default=1000, help="flights per task (default 1000)")
    ap.add_argument("--scalar-flights", type=int, default=20, help="flights timed through the scalar code")
    ap.add_argument(
        "--repeat",
        type=int,
        default=2,
        help="rounds of each timing, interleaved (SITL, scalar, batch; 1 worker, 2 workers); the fastest "
        "round counts (default 2)",
    )
    ap.add_argument(
        "--only", choices=("throughput", "dask", "memory", "phases"), action="append", help="measure only these"
    )
    ap.add_argument("--pair", default="mu", choices=("hinf", "lsdp", "mu", "di"), help="the pair flown (default mu)")
    ap.add_argument(
        "--phase-flights", type=int, default=BASE_FLIGHTS, help="flights of the phases campaign (default 10 000)"
    )
    ap.add_argument("--skip-memory", action="store_true", help="skip the 100 000-flight run")
    ap.add_argument("--skip-dask", action="store_true", help="skip the Dask runs")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.repeat < 1 or a.chunk < 1 or a.scalar_flights < 1:
        print("bench_campaign: --repeat, --chunk and --scalar-flights must be >= 1", file=sys.stderr)
        return 2
    parts = set(a.only or ("throughput", "dask", "memory"))
    if a.skip_memory:
        parts.discard("memory")
    if a.skip_dask:
        parts.discard("dask")

    from fcsitl.airframe import load_airframe
    from fcsitl.campaign.engine import designed_files
    from firmware_model import coeffs as schema

    af = load_airframe()
    cache_off = Path(tempfile.mkdtemp(prefix="bench_campaign-designs-"))  # used only with FCSITL_CACHE_DIR=""
    files = designed_files(a.pair, af, lambda s: print(s, file=sys.stderr), cache_off)
    orders = {ax: schema.load(f).order for ax, f in files.items()}
    res: dict = {
        "controllers": {ax: Path(f).name for ax, f in files.items()},
        "orders": orders,
        "chunk": a.chunk,
        "repeat": a.repeat,
        "started_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
        "cpus": os.cpu_count(),
    }
    with tempfile.TemporaryDirectory(prefix="bench_campaign-") as td:
        tmp = Path(td)
        if "throughput" in parts:
            sitl, scalar, batch = [], [], []
            for r in range(a.repeat):
                print(f"round {r + 1}: SITL flight, scalar flights, 10 000 flights in-process ...", file=sys.stderr)
                sitl.append(_timed(sitl_rate, files, tmp / f"sitl{r}"))
                scalar.append(_timed(scalar_rate, files, a.scalar_flights))
                batch.append(_timed(run_campaign, tmp, f"batch{r}", BASE_FLIGHTS, files, a.chunk))
            res["sitl"] = _best(sitl, "wall_s")
            res["scalar"] = _best(scalar, "wall_s")
            res["batch"] = _best(batch, "sampling_s")
        if "dask" in parts:
            d1, d2 = [], []
            for r in range(a.repeat):
                print(f"round {r + 1}: 10 000 flights on 1, then 2 Dask workers ...", file=sys.stderr)
                d1.append(_timed(run_campaign, tmp, f"dask1-{r}", BASE_FLIGHTS, files, a.chunk, ("--workers", "1")))
                d2.append(_timed(run_campaign, tmp, f"dask2-{r}", BASE_FLIGHTS, files, a.chunk, ("--workers", "2")))
            res["dask1"] = _best(d1, "sampling_s")
            res["dask2"] = _best(d2, "sampling_s")
        if "memory" in parts:
            print("10 000 and 100 000 flights in-process (peak RSS) ...", file=sys.stderr)
            res["small"] = _timed(run_campaign, tmp, "small", BASE_FLIGHTS, files, a.chunk)
            res["big"] = _timed(run_campaign, tmp, "big", BIG_FLIGHTS, files, a.chunk)
        if "phases" in parts:
            ph = []
            for r in range(a.repeat):
                print(
                    f"round {r + 1}: {a.phase_flights} flights with search, replays, cross-check ...", file=sys.stderr
                )
                ph.append(_timed(run_campaign, tmp, f"phases{r}", a.phase_flights, files, a.chunk, (), True))
            res["phases"] = _best(ph, "wall_s")
    ratios = {}
    if "batch" in res:
        b = res["batch"]
        b["flights_per_s"] = b["flights"] / b["sampling_s"]
        ratios["batch_vs_sitl"] = b["flights_per_s"] / res["sitl"]["flights_per_s"]
        ratios["batch_vs_scalar"] = b["flights_per_s"] / res["scalar"]["flights_per_s"]
    if "dask2" in res:
        ratios["dask2_vs_dask1"] = res["dask1"]["sampling_s"] / res["dask2"]["sampling_s"]
        ratios["dask2_vs_dask1_wall"] = res["dask1"]["wall_s"] / res["dask2"]["wall_s"]
    if "big" in res:
        ratios["rss_100k_vs_10k"] = res["big"]["peak_rss_mb"] / res["small"]["peak_rss_mb"]
    if "phases" in res:
        t = res["phases"]["timing"]
        after = t["search_s"] + t["replay_s"] + t["crosscheck_s"]
        ratios["after_flights_vs_flights"] = after / t["sampling_s"]
        ratios["search_rate_vs_sampling_rate"] = (res["phases"]["search_evaluations"] / max(t["search_s"], 1e-9)) / (
            res["phases"]["flights"] / t["sampling_s"]
        )
    res["ratios"] = ratios
    res["targets"] = {
        "batch_vs_sitl": ">= 500",
        "batch_vs_scalar": ">= 100",
        "dask2_vs_dask1": ">= 1.6",
        "rss_100k_vs_10k": "<= 1.2",
        "after_flights_vs_flights": "<= 1.0",
        "search_rate_vs_sampling_rate": ">= 0.5",
    }
    res["load_average_end"] = os.getloadavg()
    if a.json:
        print(json.dumps(res, indent=1))
    else:
        print(
            f"{a.pair} pair, orders {orders}; chunk {a.chunk}; {a.repeat} rounds; load average at the end {res['load_average_end']}"
        )
        if "batch" in res:
            b = res["batch"]
            print(
                f"one SITL flight (fcsitl sitl, end to end): {res['sitl']['wall_s']:.2f} s (rounds {res['sitl']['runs_wall_s']})"
            )
            sc = res["scalar"]
            print(f"scalar code: {sc['flights']} flights in {sc['wall_s']:.2f} s (rounds {sc['runs_wall_s']})")
            print(
                f"batch, in-process: {b['flights']} flights flown in {b['sampling_s']:.1f} s ({b['flights_per_s']:.0f} "
                f"flights/s; rounds {b['runs_sampling_s']}), command wall {b['wall_s']:.1f} s"
            )
        if "phases" in res:
            t = res["phases"]["timing"]
            print(
                f"phases ({a.pair}, {res['phases']['flights']} flights): flying {t['sampling_s']:.1f} s, search "
                f"{t['search_s']:.1f} s ({res['phases']['search_evaluations']} flights), {res['phases']['replays']} "
                f"replays {t['replay_s']:.1f} s, cross-check {t['crosscheck_s']:.1f} s, wall {res['phases']['wall_s']:.1f} s"
            )
        for k in ("dask1", "dask2", "small", "big"):
            if k in res:
                r = res[k]
                print(
                    f"{k}: {r['flights']} flights flown in {r['sampling_s']:.1f} s, wall {r['wall_s']:.1f} s, "
                    f"peak RSS {r['peak_rss_mb']:.0f} MB, {r['cores_used']:.2f} cores used ({r['executor']})"
                )
        for k, v in ratios.items():
            print(f"ratio {k}: {v:.2f} (target {res['targets'].get(k, '-')})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
