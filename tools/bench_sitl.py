#!/usr/bin/env python3
"""Benchmark: lockstep SITL speed at 400 Hz against the bare UDP ping-pong limit (same run).

Measures, alternating rounds so machine load hits all of them alike, and reports medians:

1. ``pingpong``: the cycle rate of a bare UDP ping-pong between two Python processes on
   127.0.0.1 (blocking send/recv of a datagram the size of one lockstep cycle's traffic) -
   the transport's limit for one round trip per cycle;
2. ``sitl``: ``fcsitl sitl`` in lockstep at 400 Hz (the real firmware runtime + the plant
   simulator, default H-infinity controllers, a 30 s rate-step scenario): speed factor =
   simulated seconds / wall seconds of the flight, cycle rate = speed factor x 400;
3. ``plant_only``: the plant simulator against a minimal lockstep peer (answers each
   HIL_SENSOR with a pre-framed HIL_ACTUATOR_CONTROLS, no controller) - the plant side's limit.

4. ``plant_cpu``: per-cycle CPU of the plant with ``plant.model = "rotor"`` (the coupled
   rotor-fuselage model, docs/plant.md) against today's model, in the same run: (a) in-process,
   the plant's whole cycle (``FlightCore.packets`` + ``finish_cycle``: frames, gyro, physics) over a
   30 s flight with a command pattern that also drives the servo into its slew limit, rounds
   alternated, process CPU time; (b) the plant process's CPU per cycle of real SITL flights of
   both models (``summary.json`` ``plant_cpu_us_per_cycle``). Target: rotor <= 1.3 x design.

Prints a table and the ratios, for the median and for the best round of each measurement (on a
shared machine the best round is the least disturbed one; both are reported, the targets are
judged on the median); ``--json`` prints them as JSON. Targets: speed factor >= 20x real time,
and sitl cycle rate >= 0.5 x the ping-pong rate.

Usage: python tools/bench_sitl.py [--rounds 3] [--duration 30] [--json] [--plant-cpu-only]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PAYLOAD = 160  # bytes of one lockstep cycle's HIL_SENSOR + HIL_STATE_QUATERNION (61 + 64 + 2 x 12 header/crc)

SCENARIO = """
[scenario]
name = "bench"
duration_s = {dur}
mode = "rate"
[[events]]
time_s = 0.5
axis = "both"
kind = "step"
amplitude = 0.1
[[events]]
time_s = {back}
axis = "both"
kind = "step"
amplitude = -0.1
"""


def echo_main() -> None:
    """Child: echo every datagram until b'q'."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    print(s.getsockname()[1], flush=True)
    while True:
        d, a = s.recvfrom(65536)
        if d == b"q":
            return
        s.sendto(d, a)


def peer_main() -> None:
    """Child: minimal lockstep firmware stand-in (fast framing, no controller)."""
    from fcsitl.plant import mavfast as mf
    from firmware_model.link import contract

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    print(s.getsockname()[1], flush=True)
    fr = mf.Framer(contract.FIRMWARE_SYSID, contract.FIRMWARE_COMPID)
    ctl = [0.0] * 16
    mode = contract.MODE_ARMED | contract.MODE_HIL
    sensor_id = mf.HIL_SENSOR.id
    while True:
        d, a = s.recvfrom(65536)
        if d == b"q":
            return
        for mid, _s, _c, pl, _raw in mf.frames(d):
            if mid == sensor_id and pl is not None:
                (t,) = struct.unpack_from("<Q", pl + bytes(8))
                s.sendto(fr.pack(mf.HIL_ACTUATOR_CONTROLS, t, contract.FLAG_LOCKSTEP, *ctl, mode), a)


def _child(role: str):
    p = subprocess.Popen([sys.executable, __file__, f"--{role}"], stdout=subprocess.PIPE, text=True)
    port = int(p.stdout.readline())
    return p, port


def _stop_child(p, port):
    try:
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"q", ("127.0.0.1", port))
        p.wait(5)
    except Exception:
        p.kill()
        p.wait()


def pingpong(n: int = 20000) -> float:
    """Round trips per second of the bare UDP ping-pong."""
    p, port = _child("echo")
    try:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
        msg = b"x" * PAYLOAD
        for _ in range(500):  # warm up
            s.send(msg)
            s.recv(65536)
        t = time.perf_counter()
        for _ in range(n):
            s.send(msg)
            s.recv(65536)
        return n / (time.perf_counter() - t)
    finally:
        _stop_child(p, port)


def plant_only(scn: Path, extra: list[str]) -> float:
    """Speed factor of the plant simulator against the minimal peer."""
    p, port = _child("peer")
    try:
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "fcsitl.plant",
                "--firmware",
                f"127.0.0.1:{port}",
                "--setpoint-link",
                "hil",
                "--scenario",
                str(scn),
                "--json",
                *extra,
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        out = r.stdout
        return json.loads(out[out.index("{") :])["speed_factor"]
    finally:
        _stop_child(p, port)


def sitl(scn: Path, coeffs: str, out: Path, bundle: bool, airframe: str | None = None) -> dict:
    from fcsitl.sitl.run import SitlOptions, run_sitl

    code, s = run_sitl(
        SitlOptions(
            coeffs=coeffs.split(","), scenario=str(scn), out=str(out), progress=False, bundle=bundle, airframe=airframe
        )
    )
    if code != 0:
        raise SystemExit(f"bench: sitl run failed: {s.get('error')}")
    return s["run"]


MODEL_SCENARIO = """
[scenario]
name = "bench_{model}"
duration_s = {dur}
mode = "rate"
[plant]
model = "{model}"
[[events]]
time_s = 0.5
axis = "both"
kind = "step"
amplitude = 0.1
[[events]]
time_s = {back}
axis = "both"
kind = "step"
amplitude = -0.1
"""


def plant_cycle_cpu(model: str, duration: float, airframe: str | None = None) -> float:
    """In-process CPU [us] per plant cycle (frames, gyro, physics) of one flight of ``model``."""
    import math

    from fcsitl.airframe import load_airframe
    from fcsitl.plant.core import FlightCore
    from fcsitl.plant.model import build_plant
    from fcsitl.scenario import loads_scenario

    af = load_airframe(airframe)
    rate = af.loop_rate_hz
    scn = loads_scenario(MODEL_SCENARIO.format(model=model, dur=duration, back=duration / 2))
    core = FlightCore(build_plant(af, scn, rate), scn, rate, seed=0)
    n = core.n
    # a command pattern: small sinusoids, and every 2 s a 0.1 s full-stroke pulse (slew limit)
    u = [
        (
            0.05 * math.sin(0.02 * k) + (0.9 if (k % 800) < 40 else 0.0),
            0.05 * math.cos(0.03 * k) - (0.9 if (k % 800) < 40 else 0.0),
        )
        for k in range(n)
    ]
    t0 = time.process_time()
    for k in range(n):
        core.packets(k)
        core.finish_cycle(True, u[k][0], u[k][1], True)
    return (time.process_time() - t0) / n * 1e6


def coupled_airframe(tmp: Path) -> str:
    """The shipped airframe with the typical rotor coupling flown (a dense coupled block)."""
    import tomllib
    from importlib import resources

    import tomli_w

    raw = tomllib.loads(resources.files("fcsitl.data").joinpath("joker3.toml").read_text())
    raw["plant"]["rotor"]["coupling"].update(raw["plant"]["rotor"]["typical_coupling"])
    raw["plant"]["rotor"]["coupling"].pop("source", None)
    path = tmp / "joker3_coupled.toml"
    path.write_text(tomli_w.dumps(raw))
    return str(path)


def plant_cpu(rounds: int, duration: float, coeffs: str, tmp: Path) -> dict:
    """Rotor (shipped zero coupling, and the typical coupling) vs design per-cycle plant CPU,
    in-process and in real SITL flights, rounds alternated."""
    cases = {"design": ("design", None), "rotor": ("rotor", None), "rotor_coupled": ("rotor", coupled_airframe(tmp))}
    inproc: dict[str, list[float]] = {c: [] for c in cases}
    flights: dict[str, list[float]] = {c: [] for c in cases}
    for i in range(rounds):
        for case, (model, af) in cases.items():
            inproc[case].append(plant_cycle_cpu(model, duration, af))
            scn = tmp / f"model_{model}.toml"
            scn.write_text(MODEL_SCENARIO.format(model=model, dur=duration, back=duration / 2))
            r = sitl(scn, coeffs, tmp / f"run_model_{case}_{i}", bundle=False, airframe=af)
            flights[case].append(r["plant_cpu_us_per_cycle"])
        print(f"bench: plant-cpu round {i + 1}/{rounds} done", file=sys.stderr, flush=True)
    out: dict = {}
    for name, d in (("in_process", inproc), ("sitl_plant_process", flights)):
        med = {c: statistics.median(v) for c, v in d.items()}
        out[name] = {
            **{f"{c}_us_per_cycle": med[c] for c in cases},
            "ratio_rotor_to_design": med["rotor"] / med["design"],
            "ratio_rotor_coupled_to_design": med["rotor_coupled"] / med["design"],
            "samples": d,
        }
    out["target_ratio<=1.3"] = all(
        out[k][r] <= 1.3
        for k in ("in_process", "sitl_plant_process")
        for r in ("ratio_rotor_to_design", "ratio_rotor_coupled_to_design")
    )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per SITL flight")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plant-cpu-only", action="store_true", help="only the rotor-vs-design plant CPU comparison")
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--peer", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.echo:
        echo_main()
        return 0
    if a.peer:
        peer_main()
        return 0

    from fcsitl.airframe import load_airframe
    from fcsitl.design.cache import default_coefficient_files

    rate = load_airframe().loop_rate_hz
    tmp = Path(tempfile.mkdtemp(prefix="bench_sitl_"))
    scn = tmp / "bench.toml"
    scn.write_text(SCENARIO.format(dur=a.duration, back=a.duration / 2))
    files = default_coefficient_files(tmp / "coeffs")
    coeffs = f"{files['pitch']},{files['roll']}"
    if a.plant_cpu_only:
        pc = plant_cpu(a.rounds, a.duration, coeffs, tmp)
        if a.json:
            print(json.dumps({"plant_cpu": pc, "load_avg_1min": os.getloadavg()[0]}, indent=1))
        else:
            _print_plant_cpu(pc)
        return 0
    variants = {"separate": [], "bundled": ["--bundle"]}
    res = {"pingpong": [], **{f"sitl_{v}": [] for v in variants}, **{f"plant_only_{v}": [] for v in variants}}
    for i in range(a.rounds):
        res["pingpong"].append(pingpong())
        for v, extra in variants.items():
            r = sitl(scn, coeffs, tmp / f"run_{v}_{i}", bundle=bool(extra))
            res[f"sitl_{v}"].append(r["speed_factor"])
            res[f"plant_only_{v}"].append(plant_only(scn, extra))
        print(f"bench: round {i + 1}/{a.rounds} done", file=sys.stderr, flush=True)
    med = {k: statistics.median(v) for k, v in res.items()}
    top = {k: max(v) for k, v in res.items()}
    pp = med["pingpong"]
    pp_top = top["pingpong"]
    report = {
        "loop_rate_hz": rate,
        "rounds": a.rounds,
        "sim_s_per_flight": a.duration,
        "pingpong_cycles_per_s": pp,
        "pingpong_cycles_per_s_best": pp_top,
        "pingpong_samples": res["pingpong"],
        "cpu_count": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
    }
    for k in res:
        if k == "pingpong":
            continue
        report[k] = {
            "speed_factor": med[k],
            "cycles_per_s": med[k] * rate,
            "ratio_to_pingpong": med[k] * rate / pp,
            "best_speed_factor": top[k],
            "best_ratio_to_best_pingpong": top[k] * rate / pp_top,
            "samples": res[k],
        }
    report["plant_cpu"] = plant_cpu(a.rounds, a.duration, coeffs, tmp)
    best = max(variants, key=lambda v: med[f"sitl_{v}"])
    report["best_sitl_variant"] = best
    report["targets"] = {
        "speed_factor>=20": med[f"sitl_{best}"] >= 20.0,
        "ratio>=0.5": med[f"sitl_{best}"] * rate / pp >= 0.5,
    }
    if a.json:
        print(json.dumps(report, indent=1))
        return 0
    print(f"bare UDP ping-pong (2 Python processes): median {pp:8.0f} cycles/s, best {pp_top:8.0f}")
    for k in res:
        if k == "pingpong":
            continue
        r = report[k]
        print(
            f"{k:24s} median {r['speed_factor']:6.1f}x real time at {rate:g} Hz = {r['cycles_per_s']:7.0f} cycles/s,"
            f" ratio {r['ratio_to_pingpong']:.3f} | best {r['best_speed_factor']:6.1f}x,"
            f" ratio {r['best_ratio_to_best_pingpong']:.3f}"
        )
    _print_plant_cpu(report["plant_cpu"])
    print(
        f"targets (best variant '{best}'): speed factor >= 20x: {report['targets']['speed_factor>=20']}, "
        f">= 0.5 of ping-pong: {report['targets']['ratio>=0.5']}  (load avg {report['load_avg_1min']:.2f}, "
        f"{os.cpu_count()} cpus)"
    )
    return 0


def _print_plant_cpu(pc: dict) -> None:
    for name in ("in_process", "sitl_plant_process"):
        r = pc[name]
        print(
            f"plant CPU per cycle, {name:18s}: design {r['design_us_per_cycle']:6.1f} us, rotor "
            f"{r['rotor_us_per_cycle']:6.1f} us (ratio {r['ratio_rotor_to_design']:.3f}), rotor with the typical "
            f"coupling {r['rotor_coupled_us_per_cycle']:6.1f} us (ratio {r['ratio_rotor_coupled_to_design']:.3f}); "
            "target <= 1.3"
        )


if __name__ == "__main__":
    sys.exit(main())
