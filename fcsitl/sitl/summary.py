"""Collecting a SITL run's outputs into ``summary.json``: its first state, the flight's figures,
the run's link and timing figures, the verdict, the files and the progress lines.

Functions of what the run recorded (the plant's and the firmware's statistics, the plant's time
series, the events); they fill the summary dict in the order ``summary.json`` shows it. Writing it
to disk is :func:`fcsitl.sitl.outputs.write_summary`; judging is :mod:`.verdict`.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

from firmware_model.axes import AXES

from ..plant import protocol
from ..scenario import Scenario
from . import verdict
from .options import SitlOptions

if TYPE_CHECKING:
    from ..airframe import Airframe

#: the phases timed into ``summary.json`` ``run.phases``, in order [s]
PHASES = ("launch", "start", "handshake", "arm", "fly", "stop", "report", "figures")


def initial_summary(
    opts: SitlOptions, af: Airframe, scn: Scenario, out: Path, req_plan: verdict.RequirementPlan
) -> dict:
    """The first ``summary.json`` (``state: running``): what the run is, before anything starts."""
    return {
        "schema": "fcsitl.sitl.summary",
        "schema_version": 1,
        "state": "running",
        "ok": False,
        "exit_code": None,
        "error": "the run did not finish: fcsitl sitl was stopped before it could report (killed?)",
        "out": str(out),
        "mode": "realtime" if opts.realtime else "lockstep",
        "seed": opts.seed,
        "loss_pct": opts.loss_pct,
        "scenario": {
            "name": scn.name,
            "source": scn.source,
            "duration_s": scn.duration_s,
            "mode": scn.mode,
            "servo": scn.servo,
        },
        "airframe": af.source,
        "actuator_limits": {
            ax: {
                "min": af.axis(ax).u_min,
                "max": af.axis(ax).u_max,
                "rate_limit_per_s": af.axis(ax).u_rate_limit,
            }
            for ax in AXES
        },
        "controllers": {},
        "open_loop": list(req_plan.not_judged),
        "actuator_bus": opts.actuator_bus,
        "pid": os.getpid(),
    }


def controllers_info(files: dict[str, Path]) -> dict:
    """``summary.json`` ``controllers``: file, sha256, method and order of each axis's coefficient file."""
    from firmware_model import coeffs as schema

    info = {}
    for axis, f in files.items():
        c = schema.load(f)
        info[axis] = {"file": str(f), "sha256": c.sha256, "method": c.method, "order": c.order}
    return info


def flight_figures(
    summary: dict, out: Path, af: Airframe, scn: Scenario, files: dict[str, Path] | None = None
) -> dict | None:
    """Per-axis flight figures (into ``summary["axes"]``) from the plant's time series, if any;
    returns the metric arrays per axis (:mod:`fcsitl.requirements`), None without a flight.

    ``files`` (axis -> coefficient file): the linearized loop's spectral radius and growth rate
    join the metrics (:func:`fcsitl.stability.flight_loop`), so the stability verdict judges the
    loop itself, not only the flight's peaks."""
    from ..plant.core import read_csv
    from .metrics import axis_metrics, flight_figures

    csv = out / protocol.PLANT_CSV
    if not csv.exists():
        return None
    cols, data = read_csv(csv)
    if not len(data):
        return None
    limits = {ax: (af.axis(ax).u_min, af.axis(ax).u_max) for ax in AXES}
    slew = None if scn.servo == "ideal" else {ax: af.axis(ax).u_rate_limit for ax in AXES}
    summary["axes"] = flight_figures(cols, data, scn, limits, af.loop_rate_hz, slew)
    dt = 1.0 / af.loop_rate_hz
    per = slew or {}
    metrics = {ax: axis_metrics(cols, data, scn, ax, *limits[ax], dt, per.get(ax)).result() for ax in AXES}
    if files:
        import numpy as np

        from firmware_model import coeffs as schema

        from ..stability import flight_loop

        try:
            loop = flight_loop(af, scn, {a: schema.load(f) for a, f in files.items()})
        except Exception as e:  # noqa: BLE001 - the flight's own figures stay; the verdict says it lacks the loop
            summary["linear_loop_error"] = f"{type(e).__name__}: {e}"
        else:
            for ax in AXES:
                for k, v in loop[ax].items():
                    metrics[ax][k] = np.array([v])
    return metrics


def judge(
    summary: dict,
    *,
    req_plan: verdict.RequirementPlan | None,
    metrics: dict | None,
    scn: Scenario,
    run_plan: verdict.RunPlan,
    pstats: dict,
    fstats: dict,
    events: list[str],
    interrupted: str | None,
) -> int:
    """The verdict into ``summary``: requirements on a complete flight (``metrics``: None without
    one), interference, the exit code, ``ok`` and ``error``. Returns the exit code."""
    failed_reqs: list[str] = []
    if metrics is not None and req_plan is not None:
        req = verdict.check_requirements(req_plan, metrics, scn)
        failed_reqs = req["failed"]
    else:
        req = {"passed": None, "skipped": "no complete flight to judge"}
    summary["requirements"] = req
    found = verdict.interference(run_plan, pstats, fstats)
    summary["interference"] = found
    code = verdict.exit_code(
        run_failed=bool(events),
        interrupted=interrupted is not None,
        interfered=bool(found),
        requirements_passed=not failed_reqs,
    )
    summary["exit_code"] = code
    summary["ok"] = code == verdict.EXIT_OK
    problems = list(events)
    if interrupted is not None:
        problems.insert(0, f"interrupted by {interrupted}")
    problems += [f"interference: {f['detail']}" for f in found]
    problems += [f"requirement failed: {line}" for line in failed_reqs]
    summary["error"] = "; ".join(problems) if problems else None
    return code


def figures_state(figures: str, interrupted: str | None, files: dict[str, str]) -> dict:
    """``summary.json`` ``figures`` before they are drawn: pending, or skipped and why."""
    if figures == "none" or interrupted or "csv" not in files:
        why = "not asked for" if figures == "none" else "no complete flight to draw"
        return {"state": "skipped", "reason": "interrupted" if interrupted else why}
    return {"state": "pending", "files": [protocol.RESPONSE_PNG, protocol.ACTUATORS_PNG]}


def stamp_times(summary: dict, phases: dict[str, float], t_run: float) -> None:
    """``run.phases`` and ``run.total_wall_s`` (from the run's start ``t_run``, a perf_counter
    stamp; ``launch`` is the interpreter and the orchestrator's imports before it)."""
    run = summary.setdefault("run", {})
    run["phases"] = {k: phases[k] for k in PHASES if k in phases}
    run["total_wall_s"] = time.perf_counter() - t_run


def verdict_lines(summary: dict, code: int, out: Path) -> list[str]:
    """The progress lines after a flown run: the flight, advisories, the verdict."""
    r = summary["run"]
    lines = [
        f"flown: {r['sim_s']:.2f} s simulated in {r['wall_s']:.2f} s ({r['speed_factor']:.1f}x), "
        f"{r['cycles']} cycles, lost {r['lost_packets']}, resent {r['resent_packets']}, "
        f"failsafes {r['failsafes']}; results in {out}"
    ]
    req = summary.get("requirements") or {}
    for line in req.get("advisory_failed", []):
        lines.append(f"advisory (not enforced: the scenario has no [requirements] table): {line}")
    lines.append(f"verdict: {'PASS' if code == 0 else 'FAIL'} ({verdict.EXIT_CODES[code]})")
    return lines


def run_figures(pstats: dict, fstats: dict, firmware_cpu_s: float | None) -> dict:
    """The run's link and timing figures from the plant's and the firmware's statistics."""
    r = {
        "sim_s": pstats.get("sim_s"),
        "wall_s": pstats.get("wall_s"),
        "speed_factor": pstats.get("speed_factor"),
        "cycles": pstats.get("cycles"),
        "lost_packets": pstats.get("lost_packets"),
        "resent_packets": pstats.get("resends"),
        "timeouts": pstats.get("timeouts"),
        "stepped_on": pstats.get("stepped_on"),
        "stale_answers": pstats.get("stale"),
        "stale_controls": pstats.get("stale_controls"),
        "setpoints_sent": pstats.get("setpoints_sent"),
        "hold_keepalives": pstats.get("hold_keepalives"),
        "failsafes": fstats.get("failsafes"),
        "servo_failsafes": fstats.get("servo_failsafes"),
        "firmware_cycles": fstats.get("cycles"),
        "firmware_overruns": fstats.get("overruns"),
        "firmware_overruns_armed": fstats.get("overruns_armed"),
        "firmware_rejected_sensors": fstats.get("rejected_sensors"),
        "firmware_comm_errors": fstats.get("comm_errors"),
    }
    if pstats.get("mode") == "realtime":  # what each loop ran under (docs/firmware.md, real-time loop)
        r["firmware_scheduling"] = (fstats.get("scheduling") or {}).get("state")
        r["plant_scheduling"] = (pstats.get("scheduling") or {}).get("state")
    cyc = r["cycles"] or 0
    if cyc and pstats.get("cpu_s"):
        r["plant_cpu_us_per_cycle"] = pstats["cpu_s"] / cyc * 1e6
    if cyc and firmware_cpu_s is not None:  # /proc tick resolution: 10 ms over the flight
        r["firmware_cpu_us_per_cycle"] = firmware_cpu_s / cyc * 1e6
    return r
