#!/usr/bin/env python
"""Benchmark the firmware loop: controller step cost per axis and real-time period jitter.

Everything is measured in this one process, each against a baseline run here too:

* step cost: ``AxisController.step`` (input vector by name, output, saturation, observer
  anti-windup update) for orders 2, 4, 22, against a bare ``numpy.dot(A, x, out=...)`` of the
  same size; and the whole two-axis ``ControlChain.step`` (outer loop included);
* in-process lockstep hot path: one HIL_SENSOR + HIL_STATE_QUATERNION datagram through
  ``Firmware.on_hil_datagram`` (fast-path decode, plausibility checks, commander, control chain,
  pre-framed HIL_ACTUATOR_CONTROLS; the UDP send replaced by a no-op), armed, order-22
  controllers, against ``ControlChain.step`` alone on the same controllers; no sockets, so the
  figure is the firmware's own per-cycle work without the kernel's;
* lockstep throughput: HIL_SENSOR + HIL_STATE_QUATERNION -> HIL_ACTUATOR_CONTROLS round trips per
  second with ``python -m firmware_model --lockstep`` as a child process, against the same peer
  code talking to a bare UDP echo child process;
* jitter: the firmware's real-time loop (``Firmware._run_realtime``: sockets, MAVLink out,
  telemetry, armed, fed HIL_SENSOR at the loop rate by a child process) run in this process at
  400 Hz and 1 kHz, against a bare deadline loop (same select-based wait, no work) at the same rate.

Usage::

    python tools/bench_loop.py [--seconds 3] [--json] [--hot-path-only [--signed]]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import select
import socket
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_model.coeffs import dump, finalize, validate  # noqa: E402
from firmware_model.control.chain import MODE_ATTITUDE, SIGNALS, AxisController, ControlChain  # noqa: E402
from firmware_model.link import contract  # noqa: E402
from firmware_model.link.mavio import Encoder  # noqa: E402
from firmware_model.rtsched import DEFAULT_PRIORITY, RealtimeScheduling  # noqa: E402
from firmware_model.runtime import Config, Firmware  # noqa: E402
from firmware_model.stats import PeriodStats, RingStats, next_deadline  # noqa: E402
from firmware_model.testing import random_stable_doc  # noqa: E402


def _best_us(fn, number, repeat=5):
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def bench_step(orders=(2, 4, 22), number=20000):
    rows = []
    for n in orders:
        m = 3 if n <= 4 else 1
        inputs = ("attitude_cmd", "attitude", "rate") if m == 3 else ("rate_error",)
        doc = random_stable_doc(n, m, seed=n, inputs=inputs)
        doc["anti_windup"] = {"L": np.full((n, 1), 0.01).tolist(), "form": "observer"}
        c = validate(finalize(doc))
        ac = AxisController(c)
        sig = np.zeros(len(SIGNALS))
        sig[:] = 0.01
        A = c.A.copy()
        x = np.ones(n)
        out = np.empty(n)
        step = _best_us(lambda ac=ac, sig=sig: ac.step(sig), number)
        base = _best_us(lambda A=A, x=x, out=out: np.dot(A, x, out=out), number)
        rows.append({"order": n, "inputs": m, "step_us": step, "baseline_dot_us": base, "ratio": step / base})
    # full chain, both axes order 22 (the largest mu controller), attitude mode
    cp = validate(random_stable_doc(22, 1, seed=1, axis="pitch"))
    cr = validate(random_stable_doc(22, 1, seed=2, axis="roll"))
    chain = ControlChain({"pitch": AxisController(cp), "roll": AxisController(cr)}, 1 / 400)
    chain.gain[:] = 4.0
    chain.rate_limit[:] = 1.0
    sp, rt, at = [0.1, 0.1], [0.0, 0.0], [0.01, 0.02]
    chain_us = _best_us(lambda: chain.step(MODE_ATTITUDE, sp, rt, rt, at), number)
    A = cp.A.copy()
    x = np.ones(22)
    out = np.empty(22)
    base = _best_us(lambda: np.dot(A, x, out=out), number)
    return rows, {"chain_two_axes_order22_us": chain_us, "baseline_dot_us": base, "ratio": chain_us / base}


def bare_loop_jitter(rate_hz, seconds, priority=0):
    """Baseline: the same deadline scheduling (select wait) with no work; ``priority`` > 0: under
    SCHED_FIFO as the firmware's loop asks for it (firmware_model/rtsched.py)."""
    period = 1.0 / rate_hz
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((contract.HOST, 0))
    ps = PeriodStats(period * 1e6)
    lat = RingStats(1 << 16)
    sched = RealtimeScheduling()
    sched.enter(priority)
    overruns = 0
    t0 = time.monotonic()
    deadline = t0 + period
    cycles = 0
    while deadline - t0 < seconds:
        while True:
            now = time.monotonic()
            if now >= deadline:
                break
            select.select([s], [], [], deadline - now)
        start = time.monotonic()
        ps.tick(start * 1e6)
        lat.add((start - deadline) * 1e6)
        cycles += 1
        deadline, missed = next_deadline(deadline, time.monotonic(), period)
        overruns += missed
    sched.leave()
    s.close()
    return {
        "cycles": cycles,
        "overruns": overruns,
        "scheduling": sched.report()["state"] if priority else "other",
        **{f"jitter_{k}_us": v for k, v in ps.jitter.summary().items() if k != "samples"},
        **{f"wake_{k}_us": v for k, v in lat.summary().items() if k != "samples"},
    }


def firmware_jitter(rate_hz, seconds, tmp, priority=0):
    """The firmware's real-time loop in this process, armed, fed HIL_SENSOR at the loop rate by a
    child process (at the same ``priority``: the plant of a real-time SITL flight asks for it too),
    one ground station receiving the default telemetry streams."""
    docs = []
    for axis, seed in (("pitch", 1), ("roll", 2)):
        p = Path(tmp) / f"{axis}_{rate_hz:g}.json"
        dump(random_stable_doc(22, 1, seed=seed, axis=axis, rate_hz=rate_hz), p)
        docs.append(str(p))
    lines = []
    cfg = Config(
        coeff_files=docs,
        lockstep=False,
        hil=(contract.HOST, 0),
        gcs=(contract.HOST, 0),
        auto_arm=True,
        duration_s=seconds,
        rt_priority=priority,
    )
    fw = Firmware(cfg, log=lines.append)
    fw.open()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind((contract.HOST, 0))
    enc_g = Encoder(contract.GCS_SYSID, contract.GCS_COMPID)
    gcs.sendto(enc_g.pack(enc_g.mav.heartbeat_encode(6, 8, 0, 0, 0, 3)), fw.gcs_address)  # telemetry on
    # the plant: a child process sending HIL_SENSOR at the loop rate (no GIL sharing with the loop)
    feeder = subprocess.Popen(
        [sys.executable, "-c", FEEDER, str(fw.hil_address[1]), repr(rate_hz), str(priority)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=str(Path(__file__).resolve().parents[1]),
    )
    try:
        if feeder.stdout.readline().strip() != "GO":
            raise RuntimeError("sensor feeder did not start")
        fw.run()
    finally:
        feeder.kill()
        feeder.wait(5)
        fw.close()
        gcs.close()
        gc.unfreeze()  # Firmware.run froze the start-up objects; give the next baseline the same heap
    st = fw.stats()
    return {
        "cycles": st["cycles"],
        "overruns": st["overruns"],
        "armed": st["armed"],
        "scheduling": st["scheduling"]["state"] if priority else "other",
        "phase_locked": st["scheduling"]["phase_locked"],
        **{f"jitter_{k}_us": v for k, v in st["jitter_us"].items() if k != "samples"},
        **{f"wake_{k}_us": v for k, v in st["latency_us"].items() if k != "samples"},
        "step_p50_us": st["step_us"]["p50"],
    }


FEEDER = """
import sys, time, socket
from firmware_model.link import contract
from firmware_model.link.mavio import Encoder
from firmware_model.rtsched import RealtimeScheduling
port, rate = int(sys.argv[1]), float(sys.argv[2])
RealtimeScheduling().enter(int(sys.argv[3]))
enc = Encoder(contract.SIM_SYSID, contract.SIM_COMPID)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
print("GO", flush=True)
k, period, t0 = 0, 1.0 / rate, time.monotonic()
while True:
    msg = enc.mav.hil_sensor_encode(int(k * period * 1e6), 0, 0, -9.81, 0.01, 0.02, 0, 0, 0, 0, 1013, 0, 0, 20,
                                    contract.HIL_SENSOR_GYRO_BITS, 0)
    s.sendto(enc.pack(msg), (contract.HOST, port))
    k += 1
    time.sleep(max(0.0, t0 + k * period - time.monotonic()))
"""


ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    d, a = s.recvfrom(65536)
    if len(d) > 9 and d[0] == 0xFD and d[7] == 107:  # echo the HIL_SENSOR (id 107) of each pair
        s.sendto(d, a)
"""


def hot_path(n, tmp, repeat=7, signed=False, dataflash=False):
    """Per-cycle cost of the lockstep hot path in this process vs the control chain alone [µs].

    ``signed``: the firmware has a MAVLink 2 signing key (``--signing-key``), so each bundle's
    two signatures are checked and the answer is signed (docs/security.md)."""
    docs = []
    for axis, seed in (("pitch", 1), ("roll", 2)):
        p = Path(tmp) / f"hot_{axis}.json"
        dump(random_stable_doc(22, 1, seed=seed, axis=axis), p)
        docs.append(str(p))
    key = bytes(range(32)) if signed else None
    extra = {"signing_key": key} if signed else {}  # (a firmware before signing has no such option)
    fw = Firmware(Config(coeff_files=docs, mode=MODE_ATTITUDE, **extra), log=lambda line: None)
    fw.params.set("HIL_TIMEOUT_S", 10.0)
    fw._apply_all_params()
    if dataflash:  # the per-cycle DataFlash records (--dataflash; fcsitl sitl writes flight.bin)
        from firmware_model.flightlog import FlightLog

        fw.flight_log = FlightLog(str(Path(tmp) / "hot.bin"), commander=fw.commander, state=fw.state, chain=fw.chain)
    fw.hil_sock = "no socket"  # answers go to the no-op below
    fw._sendto = lambda sock, data, addr: None
    enc = Encoder(contract.SIM_SYSID, contract.SIM_COMPID, **({"key": key} if signed else {}))
    q = contract.quaternion_from_euler(0.01, 0.02)

    def bundle(t):
        s = enc.mav.hil_sensor_encode(
            t, 0, 0, -9.81, 0.01, 0.02, 0, 0, 0, 0, 0, 0, 0, 0, contract.HIL_SENSOR_GYRO_BITS, 0
        )
        a = enc.mav.hil_state_quaternion_encode(t, q, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        return enc.pack(s) + enc.pack(a)

    addr = (contract.HOST, 9)
    data = [bundle(2500 * k) for k in range(repeat * n + 1)]
    fw.on_hil_datagram(data[0], addr)
    if fw.arm("bench") != contract.mavlink.MAV_RESULT_ACCEPTED:
        raise RuntimeError("the benchmark firmware did not arm")
    handle = fw.on_hil_datagram
    gc.collect()
    best = best_cpu = math.inf
    for r in range(repeat):
        chunk = data[1 + r * n : 1 + (r + 1) * n]
        t0, c0 = time.perf_counter(), time.process_time()
        for d in chunk:
            handle(d, addr)
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
        best_cpu = min(best_cpu, (time.process_time() - c0) / n * 1e6)
    st = fw.stats()
    if st["cycles"] != repeat * n + 1 or st["hil"]["stale_attitude"] or not st["armed"]:
        raise RuntimeError(f"the benchmark did not fly every cycle: {st['cycles']} cycles")
    chain = fw.chain
    sp, rt, at = [0.01, 0.02], [0.0, 0.0], [0.01, 0.02]
    base = _best_us(lambda: chain.step(MODE_ATTITUDE, sp, rt, rt, at), n, repeat)
    base_cpu = math.inf
    for _ in range(repeat):
        c0 = time.process_time()
        for _ in range(n):
            chain.step(MODE_ATTITUDE, sp, rt, rt, at)
        base_cpu = min(base_cpu, (time.process_time() - c0) / n * 1e6)
    return {
        "cycles": n,
        "hot_path_us": best,
        "chain_step_us": base,
        "ratio": best / base,
        "hot_path_cpu_us": best_cpu,
        "chain_step_cpu_us": base_cpu,
        "ratio_cpu": best_cpu / base_cpu,
    }


def lockstep_throughput(n, tmp):
    """Round trips per second: firmware lockstep vs a bare UDP echo process (same peer code)."""
    from firmware_model.testing import FirmwareProcess, Peer

    docs = []
    for axis, seed in (("pitch", 1), ("roll", 2)):
        p = Path(tmp) / f"ls_{axis}.json"
        dump(random_stable_doc(22, 1, seed=seed, axis=axis), p)
        docs.append(str(p))

    def run(target, match):
        sim = Peer(target, sysid=contract.SIM_SYSID, compid=contract.SIM_COMPID)
        t0 = time.perf_counter()
        for k in range(n):
            t = (k + 1) * 2500
            sim.hil_sensor(t, 0.01, 0.02)
            sim.hil_state(t, 0.0, 0.0)
            m = sim.recv(match, 5.0)
            if m is None:
                raise RuntimeError(f"no answer to exchange {k}")
        dt = time.perf_counter() - t0
        sim.close()
        return n / dt

    echo = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        base = run((contract.HOST, port), "HIL_SENSOR")
    finally:
        echo.kill()
        echo.wait(5)
    with FirmwareProcess(["--coeffs", ",".join(docs), "--lockstep", "--mode", "attitude"]) as fw:
        fwr = run(fw.hil, "HIL_ACTUATOR_CONTROLS")
    return {
        "exchanges": n,
        "firmware_per_s": fwr,
        "echo_per_s": base,
        "ratio": fwr / base,
        "speed_factor_at_400hz": fwr / 400.0,
    }


HOG = "while True: pass"


def deadline_section(seconds, priority, rate_hz=400.0, rounds=1):
    """The real-time loop against a bare select loop in the same run, alternated, 3 conditions:
    normal scheduling, SCHED_FIFO at ``priority`` (both loops alike), and SCHED_FIFO with a
    CPU-bound process beside them (``loaded``)."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, prio, hog in (("normal", 0, False), ("fifo", priority, False), ("fifo_loaded", priority, True)):
            rows = []
            for _ in range(rounds):
                h = subprocess.Popen([sys.executable, "-c", HOG]) if hog else None
                try:
                    base = bare_loop_jitter(rate_hz, seconds, prio)
                    fwj = firmware_jitter(rate_hz, seconds, tmp, prio)
                finally:
                    if h is not None:
                        h.kill()
                        h.wait(5)
                rows.append(
                    {
                        "firmware": fwj,
                        "bare_loop": base,
                        "ratio_wake_p99": fwj["wake_p99_us"] / max(base["wake_p99_us"], 1e-9),
                        "ratio_jitter_p99": fwj["jitter_p99_us"] / max(base["jitter_p99_us"], 1e-9),
                    }
                )
            out[name] = rows
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="duration of each jitter run [s]")
    ap.add_argument("--exchanges", type=int, default=2000, help="lockstep round trips to time")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    ap.add_argument("--hot-path-only", action="store_true", help="only the in-process lockstep hot path")
    ap.add_argument("--cycles", type=int, default=4000, help="hot-path cycles per timed repeat")
    ap.add_argument("--signed", action="store_true", help="hot path with a MAVLink 2 signing key")
    ap.add_argument("--dataflash", action="store_true", help="hot path with the DataFlash log (--hot-path-only)")
    ap.add_argument(
        "--deadline-only",
        action="store_true",
        help="only the 400 Hz real-time loop vs a bare select loop: normal scheduling, SCHED_FIFO, SCHED_FIFO loaded",
    )
    ap.add_argument("--priority", type=int, default=DEFAULT_PRIORITY, help="SCHED_FIFO priority (--deadline-only)")
    ap.add_argument("--rounds", type=int, default=1, help="alternated rounds per condition (--deadline-only)")
    args = ap.parse_args(argv)
    if args.deadline_only:
        res = deadline_section(args.seconds, args.priority, rounds=args.rounds)
        if args.json:
            print(json.dumps({"deadline": res, "seconds": args.seconds}, indent=1))
            return 0
        print(f"400 Hz real-time loop vs bare select loop, {args.seconds:g} s each (µs)")
        print(
            f"{'condition':>12} {'loop':>9} {'sched':>6} {'cycles':>7} {'overruns':>8} {'wake p99':>9} {'jit p99':>8}"
        )
        for cond, rows in res.items():
            for r in rows:
                for name in ("firmware", "bare_loop"):
                    x = r[name]
                    print(
                        f"{cond:>12} {name:>9} {x['scheduling']:>6} {x['cycles']:7d} {x['overruns']:8d} "
                        f"{x['wake_p99_us']:9.1f} {x['jitter_p99_us']:8.1f}"
                    )
                print(f"{'':>12} ratio p99 wake {r['ratio_wake_p99']:.2f}, period jitter {r['ratio_jitter_p99']:.2f}")
        return 0
    if args.hot_path_only:
        with tempfile.TemporaryDirectory() as tmp:
            hp = hot_path(args.cycles, tmp, signed=args.signed, dataflash=args.dataflash)
        if args.json:
            print(json.dumps({"hot_path": hp}, indent=1))
        else:
            print(
                f"lockstep hot path in process: {hp['hot_path_us']:.2f} µs per cycle vs ControlChain.step "
                f"{hp['chain_step_us']:.2f} µs, ratio {hp['ratio']:.2f}; CPU time {hp['hot_path_cpu_us']:.2f} "
                f"vs {hp['chain_step_cpu_us']:.2f} µs, ratio {hp['ratio_cpu']:.2f}"
            )
        return 0
    rows, chain = bench_step()
    jit = {}
    with tempfile.TemporaryDirectory() as tmp:
        hp = hot_path(args.cycles, tmp)
        ls = lockstep_throughput(args.exchanges, tmp)
        for hz in (400.0, 1000.0):
            base = bare_loop_jitter(hz, args.seconds)
            fwj = firmware_jitter(hz, args.seconds, tmp)
            jit[f"{hz:g}"] = {
                "firmware": fwj,
                "bare_loop": base,
                "ratio_p99": fwj["jitter_p99_us"] / max(base["jitter_p99_us"], 1e-9),
            }
    result = {"step": rows, "chain": chain, "hot_path": hp, "lockstep": ls, "jitter": jit, "seconds": args.seconds}
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print("controller step per axis (best of 5, µs)  vs bare np.dot(A, x) of the same size")
    print(f"{'order':>5} {'inputs':>6} {'step_us':>8} {'dot_us':>7} {'ratio':>6}")
    for r in rows:
        print(f"{r['order']:>5} {r['inputs']:>6} {r['step_us']:8.2f} {r['baseline_dot_us']:7.2f} {r['ratio']:6.1f}")
    print(
        f"two-axis chain, order 22 each, attitude mode: {chain['chain_two_axes_order22_us']:.2f} µs "
        f"(ratio {chain['ratio']:.1f} to one np.dot)"
    )
    print(
        f"lockstep hot path in process (order 22, attitude mode): {hp['hot_path_us']:.2f} µs per cycle "
        f"(ratio {hp['ratio']:.2f} to ControlChain.step, {hp['chain_step_us']:.2f} µs; CPU time ratio "
        f"{hp['ratio_cpu']:.2f})"
    )
    print(
        f"\nlockstep round trips ({ls['exchanges']}, order-22 controllers, attitude mode): "
        f"{ls['firmware_per_s']:.0f}/s vs bare UDP echo {ls['echo_per_s']:.0f}/s, ratio {ls['ratio']:.2f}; "
        f"= {ls['speed_factor_at_400hz']:.1f}x real time at 400 Hz"
    )
    print(f"\nreal-time period jitter |period - nominal| over {args.seconds:g} s (µs), vs a bare deadline loop")
    print(f"{'rate':>6} {'loop':>9} {'cycles':>7} {'overruns':>8} {'p50':>7} {'p99':>8} {'max':>8}")
    for hz, d in jit.items():
        for name in ("firmware", "bare_loop"):
            r = d[name]
            print(
                f"{hz:>6} {name:>9} {r['cycles']:7d} {r['overruns']:8d} {r['jitter_p50_us']:7.1f} "
                f"{r['jitter_p99_us']:8.1f} {r['jitter_max_us']:8.1f}"
            )
        print(f"{'':>6} ratio p99 firmware/bare = {d['ratio_p99']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
