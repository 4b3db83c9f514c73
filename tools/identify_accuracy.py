"""Accuracy and honest intervals of `fcsitl identify` on airframes whose truth is known (issue 22, §3).

Four airframes unlike the Joker 3 (different rate modes, a rotor model with cross coupling, a
second-order servo, transport delay, gyro noise and turbulence), each flown N times with its
rate loop closed (a PI rate controller) in the batch simulator (the SITL's flight mirrored,
:mod:`fcsitl.identify.batch`), each sweep with its own noise and turbulence seed, each
identified as `fcsitl identify` does (:func:`fcsitl.identify.pipeline.identify_segment`).

Per airframe and parameter it prints the estimate's median and worst error against the truth,
the share of sweeps within the issue's tolerance (wn and K 3 %, zeta +-0.03, delay 2 ms) and
the coverage: the share of sweeps whose reported 95 % interval holds the truth (target >= 90 %).

    python tools/identify_accuracy.py --record 30     # 4 airframes x 100 sweeps (~40 min of CPU)
    python tools/identify_accuracy.py --sweeps 20 --json
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time

import numpy as np

TOL = {
    "natural_frequency_rad_s": ("rel", 0.03),
    "dc_gain": ("rel", 0.03),
    "damping": ("abs", 0.03),
    "delay_s": ("abs", 0.002),
}

#: name -> (axis, airframe changes, scenario plant section, noise std [rad/s], turbulence std [rad/s])
CASES = {
    "heli_a": {
        "axis": "pitch",
        "axes": {"natural_frequency_rad_s": 14.0, "damping": 0.3, "dc_gain": 1.3},
        "servo_bw": 45.0,
        "plant": {"model": "design", "servo": "first_order", "delay_s": 0.006},
        "rotor": None,
        "noise": 0.01,
        "turbulence": 0.02,
    },
    "heli_b": {
        "axis": "pitch",
        "axes": {"natural_frequency_rad_s": 9.0, "damping": 0.25, "dc_gain": 0.8},
        "servo_bw": 60.0,
        "plant": {"model": "rotor", "servo": "second_order", "delay_s": 0.004},
        "rotor": {"A_b": -0.2011, "B_a": 0.2095},  # 0.2 x the shipped typical coupling
        "servo2": {"natural_frequency_rad_s": 38.2, "damping": 0.51},
        "noise": 0.01,
        "turbulence": 0.02,
    },
    "heli_d": {  # heli_b without the cross coupling: the rotor model's decoupled limit, same servo
        "axis": "pitch",
        "axes": {"natural_frequency_rad_s": 9.0, "damping": 0.25, "dc_gain": 0.8},
        "servo_bw": 60.0,
        "plant": {"model": "rotor", "servo": "second_order", "delay_s": 0.004},
        "rotor": None,
        "servo2": {"natural_frequency_rad_s": 38.2, "damping": 0.51},
        "noise": 0.01,
        "turbulence": 0.02,
    },
    "heli_c": {
        "axis": "roll",
        "axes": {"natural_frequency_rad_s": 18.0, "damping": 0.4, "dc_gain": 1.6},
        "servo_bw": 60.0,
        "plant": {"model": "rotor", "servo": "second_order", "delay_s": 0.01},
        "rotor": {"A_b": -0.2011, "B_a": 0.2095},  # 0.2 x the shipped typical coupling
        "servo2": {"natural_frequency_rad_s": 50.0, "damping": 0.6},
        "noise": 0.02,
        "turbulence": 0.03,
    },
}


def case_airframe(name: str):
    from fcsitl.airframe import load_airframe, parse_airframe

    c = CASES[name]
    raw = copy.deepcopy(load_airframe(None).raw)
    raw["airframe"]["name"] = name
    ax = raw["axes"][c["axis"]]
    ax.update(c["axes"])
    ax["actuator"]["servo_bandwidth_rad_s"] = c["servo_bw"]
    if c.get("servo2"):
        raw["plant"]["servo"][c["axis"]].update(c["servo2"])
    if c.get("rotor"):
        raw["plant"]["rotor"]["coupling"].update(c["rotor"])
    return parse_airframe(raw, f"tools/identify_accuracy.py:{name}")


def case_scenario(name: str, record_s: float):
    from fcsitl.scenario import loads_scenario

    c = CASES[name]
    p = c["plant"]
    dur = 1.0 + 1.0 + record_s + 0.5
    text = f"""
[scenario]
name = "{name}_sweep"
duration_s = {dur}
mode = "rate"
[noise]
gyro_std_rad_s = {c["noise"]}
[plant]
model = "{p["model"]}"
servo = "{p["servo"]}"
delay_s = {p["delay_s"]}
[[events]]
kind = "turbulence"
time_s = 0.0
axis = "both"
amplitude = {c["turbulence"]}
duration_s = {dur}
bandwidth_rad_s = 10.0
[[events]]
kind = "sysid"
time_s = 1.0
axis = "{c["axis"]}"
injection = "rate"
magnitude = 0.3
f_start_hz = 0.3
f_stop_hz = 15.0
fade_in_s = 2.0
record_s = {record_s}
fade_out_s = 1.0
"""
    return loads_scenario(text, f"{name}_sweep.toml")


def truth(name: str) -> dict[str, float]:
    c = CASES[name]
    return {**c["axes"], "delay_s": c["plant"]["delay_s"]}


def servo_of(name: str, af):
    from fcsitl.identify.fit import Servo

    c = CASES[name]
    if c["plant"]["servo"] == "second_order":
        sv = af.plant.servo[c["axis"]]
        return Servo("second_order", wn_rad_s=sv.wn, zeta=sv.zeta)
    return Servo("first_order", bandwidth_rad_s=af.axis(c["axis"]).servo_bandwidth)


def controllers():
    import firmware_model.coeffs as schema
    from firmware_model.testing import pi_doc

    return {a: schema.validate(pi_doc(0.3, 1.0, axis=a), f"pi_{a}") for a in ("pitch", "roll")}


def within(name: str, value: float, true: float) -> bool:
    kind, tol = TOL[name]
    return abs(value / true - 1.0) <= tol if kind == "rel" else abs(value - true) <= tol


def run_case(name: str, sweeps: int, record_s: float, seed0: int = 1000) -> dict:
    from fcsitl.identify.batch import fly_sweeps
    from fcsitl.identify.pipeline import identify_segment

    af = case_airframe(name)
    scn = case_scenario(name, record_s)
    t0 = time.perf_counter()
    segs = fly_sweeps(af, scn, controllers(), np.arange(seed0, seed0 + sweeps))
    t_fly = time.perf_counter() - t0
    tr = truth(name)
    servo = servo_of(name, af)
    est: dict[str, list] = {k: [] for k in tr}
    t1 = time.perf_counter()
    failed = 0
    for seg in segs:
        try:
            f = identify_segment(seg, servo).fit
        except ValueError:
            failed += 1
            continue
        for k in tr:
            lo, hi = f.ci95(k)
            est[k].append((f.value(k), lo, hi, f.cost))
    t_id = time.perf_counter() - t1
    out = {
        "airframe": name,
        "axis": CASES[name]["axis"],
        "sweeps": sweeps,
        "failed": failed,
        "truth": tr,
        "fly_s": t_fly,
        "identify_s_per_sweep": t_id / max(1, len(segs)),
        "params": {},
    }
    for k, rows in est.items():
        a = np.array(rows)
        v, lo, hi = a[:, 0], a[:, 1], a[:, 2]
        err = v / tr[k] - 1.0 if TOL[k][0] == "rel" else v - tr[k]
        out["params"][k] = {
            "median": float(np.median(v)),
            "median_error": float(np.median(err)),
            "worst_error": float(err[np.argmax(np.abs(err))]),
            "within_tolerance": float(np.mean([within(k, x, tr[k]) for x in v])),
            "coverage": float(np.mean((lo <= tr[k]) & (tr[k] <= hi))),
            "median_half_width": float(np.median((hi - lo) / 2)),
        }
    out["median_cost"] = float(np.median(np.array(est["damping"])[:, 3]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sweeps", type=int, default=100)
    ap.add_argument("--record", type=float, default=60.0, help="chirp record length [s]")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    results = []
    for name in args.cases.split(","):
        r = run_case(name, args.sweeps, args.record)
        results.append(r)
        if not args.json:
            print(
                f"{name} ({r['axis']}, {r['sweeps']} sweeps, {r['failed']} not identified; flown in {r['fly_s']:.0f} s, "
                f"{r['identify_s_per_sweep']:.2f} s per identification, median J {r['median_cost']:.1f})"
            )
            print(
                f"  {'parameter':24s}{'truth':>10s}{'median':>11s}{'med err':>10s}{'worst':>10s}{'in tol':>8s}{'cover95':>9s}"
            )
            for k, p in r["params"].items():
                unit = "%" if TOL[k][0] == "rel" else ("ms" if k == "delay_s" else "")
                sc = 100 if unit == "%" else (1000 if unit == "ms" else 1)
                print(
                    f"  {k:24s}{r['truth'][k]:10.4g}{p['median']:11.5g}{p['median_error'] * sc:9.2f}{unit:1s}"
                    f"{p['worst_error'] * sc:9.2f}{unit:1s}{p['within_tolerance'] * 100:7.0f}%{p['coverage'] * 100:8.0f}%"
                )
            sys.stdout.flush()
    if args.json:
        print(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
