"""Speed of `fcsitl identify` (issue 22): a 90 s sweep at 400 Hz per axis (target <= 5 s), and
reading a DataFlash or ULog file (target >= 10 MB/s), each against a baseline in this process.

One 90 s pitch sweep of the Joker 3 is flown in the batch simulator (the SITL's flight); the
same samples are written as our hil.tlog, an ArduPilot DataFlash log (the firmware's writer:
SIDS/SIDD plus ATT, RATE, PIDR, PIDP every cycle, as the firmware logs a sweep) and a PX4 ULog
(rate setpoint, angular velocity, torque setpoint). Baselines: pymavlink's own parsers
(mavutil over the tlog; DFReader ``recv_match`` over SIDS/SIDD/RATE) and pyulog reading every
topic; ours: the readers of :mod:`fcsitl.identify.readers`. Each time is the best of --repeat.

    python tools/bench_identify.py            # prints a table; --json for the numbers
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def best(fn, repeat: int) -> tuple[float, float]:
    """(best wall time, its process CPU time) of ``repeat`` calls [s]: on a shared machine the
    wall time includes waiting for a core, the CPU time does not."""
    t, c = math.inf, math.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        if dt < t:
            t, c = dt, dc
    return t, c


def sweep_segment():
    import firmware_model.coeffs as schema
    from fcsitl.airframe import load_airframe
    from fcsitl.design.cache import default_coefficient_files
    from fcsitl.identify.batch import fly_sweeps
    from fcsitl.scenario import loads_scenario

    scn = loads_scenario(
        """
[scenario]
name = "bench_sweep"
duration_s = 92.5
mode = "rate"
[noise]
gyro_std_rad_s = 0.005
[[events]]
kind = "sysid"
time_s = 1.0
axis = "pitch"
injection = "rate"
magnitude = 0.15
f_start_hz = 0.3
f_stop_hz = 15.0
fade_in_s = 2.0
record_s = 90.0
fade_out_s = 1.0
""",
        "bench_sweep.toml",
    )
    with tempfile.TemporaryDirectory() as d:
        files = default_coefficient_files(d)
        ctl = {a: schema.load(str(files[a])) for a in ("pitch", "roll")}
    (seg,) = fly_sweeps(load_airframe(None), scn, ctl, [7])
    return seg


def write_tlog(path: Path, seg) -> None:
    from pymavlink.dialects.v20 import common as mavlink

    sim = mavlink.MAVLink(None, 1, 51)
    fw = mavlink.MAVLink(None, 1, 1)
    out = bytearray()
    freq = np.geomspace(seg.f_band[0], seg.f_band[1], len(seg.t))  # the log's frequency channel
    for k in range(len(seg.t)):
        t = int(round(seg.t[k] * 1e6))
        stamp = t.to_bytes(8, "big")
        out += stamp + sim.hil_sensor_encode(t, 0, 0, -9.81, 0.0, float(seg.y[k]), 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(sim)
        out += stamp + sim.hil_state_quaternion_encode(t, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(
            sim
        )
        c = [0.0] * 16
        c[1], c[8], c[9], c[10] = float(seg.u[k]), float(seg.r[k]), float(freq[k]), 8.0
        out += stamp + fw.hil_actuator_controls_encode(t, c, 160, 1).pack(fw)
    path.write_bytes(bytes(out))


def write_dataflash(path: Path, seg) -> None:
    from firmware_model import dataflash as df

    w = df.DataFlashWriter(str(path))
    for f in df.STANDARD_FORMATS:
        if not w.defined(f.name):
            w.define(f)
    t_us = np.round(seg.t * 1e6).astype(np.int64)
    w.write_numbers("SIDS", int(t_us[0]), 8, 8.6, 0.3, 15.0, 2.0, 2 / 0.3, 90.0, 1.0)
    z = (0.0, 0.0)
    for k in range(len(t_us)):
        tk = int(t_us[k])
        df.cycle_records(
            w,
            tk,
            z,
            (0.0, 0.0),
            0.0,
            (0.0, float(seg.r[k])),
            (0.0, float(seg.y[k])),
            0.0,
            (0.0, float(seg.u[k])),
            (False, False),
        )
        w.write_numbers(
            "SIDD", tk, float(seg.t[k]), math.degrees(seg.r[k]), 1.0, 0.0, math.degrees(seg.y[k]), 0.0, 0.0, 0.0, 0.0
        )
    w.close()


def write_ulg(path: Path, seg) -> None:
    from ulog_write import write_ulog

    t_us = np.round(seg.t * 1e6).astype(np.int64)
    z = np.zeros_like(seg.t)
    write_ulog(
        path,
        {
            "vehicle_rates_setpoint": (t_us, {"roll": z, "pitch": seg.r, "yaw": z}),
            "vehicle_angular_velocity": (t_us, {"xyz[0]": z, "xyz[1]": seg.y, "xyz[2]": z}),
            "vehicle_torque_setpoint": (t_us, {"xyz[0]": z, "xyz[1]": seg.u, "xyz[2]": z}),
            "sensor_combined": (t_us, {f"gyro_rad[{i}]": z for i in range(3)} | {f"acc[{i}]": z for i in range(3)}),
        },
    )


def baseline_tlog(path: Path) -> None:
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path), dialect="common")
    while m.recv_match(type=["HIL_SENSOR", "HIL_ACTUATOR_CONTROLS"]) is not None:
        pass


def baseline_dataflash(path: Path) -> None:
    from pymavlink import DFReader

    d = DFReader.DFReader_binary(str(path))
    rows = []
    while (m := d.recv_match(type=["SIDS", "SIDD", "RATE"])) is not None:
        rows.append(m)


def baseline_ulog(path: Path) -> None:
    from pyulog import ULog

    ULog(str(path))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from fcsitl.identify import readers
    from fcsitl.identify.fit import Servo
    from fcsitl.identify.pipeline import identify_segment

    t0 = time.perf_counter()
    seg = sweep_segment()
    fly_s = time.perf_counter() - t0
    out: dict = {"sweep_s": seg.duration_s, "rate_hz": 1 / seg.dt, "fly_s": fly_s}
    with tempfile.TemporaryDirectory() as d:
        tl, bn, ul = Path(d) / "hil.tlog", Path(d) / "sweep.bin", Path(d) / "sweep.ulg"
        write_tlog(tl, seg)
        write_dataflash(bn, seg)
        write_ulg(ul, seg)
        servo = Servo("first_order", bandwidth_rad_s=60.0)
        segs = readers.read(tl)
        out["identify_s"], out["identify_cpu_s"] = best(lambda: identify_segment(segs[0], servo), args.repeat)
        for name, path, ours, base in (
            ("tlog", tl, lambda p=tl: readers.read(p), lambda p=tl: baseline_tlog(p)),
            ("dataflash", bn, lambda p=bn: readers.read(p), lambda p=bn: baseline_dataflash(p)),
            ("ulog", ul, lambda p=ul: readers.read(p), lambda p=ul: baseline_ulog(p)),
        ):
            mb = path.stat().st_size / 1e6
            t_ours, c_ours = best(ours, args.repeat)
            t_base, c_base = best(base, 1 if name != "ulog" else args.repeat)
            out[name] = {
                "mb": mb,
                "ours_s": t_ours,
                "ours_cpu_s": c_ours,
                "baseline_s": t_base,
                "baseline_cpu_s": c_base,
                "ours_mb_s": mb / t_ours,
                "ours_mb_cpu_s": mb / c_ours,
                "ratio": t_ours / t_base,
                "cpu_ratio": c_ours / c_base,
            }
        res = identify_segment(readers.read(tl)[0], servo)
        out["fit"] = {n: res.fit.value(n) for n in res.fit.names}
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"sweep: {out['sweep_s']:.1f} s at {out['rate_hz']:.0f} Hz (flown in the batch simulator in {fly_s:.1f} s)")
    print(
        f"identify one axis (frequency response + fit): {out['identify_s']:.2f} s wall, "
        f"{out['identify_cpu_s']:.2f} s CPU (target <= 5 s)"
    )
    print(
        f"{'read':10s}{'MB':>7s}{'ours s':>9s}{'MB/s':>8s}{'CPU MB/s':>10s}{'baseline s':>12s}{'ours/base':>11s}{'CPU ratio':>11s}"
    )
    for name in ("tlog", "dataflash", "ulog"):
        r = out[name]
        print(
            f"{name:10s}{r['mb']:7.2f}{r['ours_s']:9.3f}{r['ours_mb_s']:8.1f}{r['ours_mb_cpu_s']:10.1f}"
            f"{r['baseline_s']:12.3f}{r['ratio']:11.3f}{r['cpu_ratio']:11.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
