"""The verdict of one SITL flight: its requirements and what interfered with it (pure).

Requirements come from the scenario's ``[requirements]`` table and are evaluated by
:mod:`fcsitl.requirements` (the one definition of every metric and requirement, shared with the
clearance campaign) on the flown time series:

* the scenario has a ``[requirements]`` table (an empty one means the shipped defaults, the
  thesis's transient specifications): each requirement in it is **enforced** - a failure makes
  the run fail with :data:`EXIT_REQUIREMENT`;
* the scenario has none: only the divergence bound (``stability``: peak rate and peak attitude)
  is enforced; the other shipped defaults are evaluated and reported as **advisory** (a custom
  scenario's windows need not measure the thesis's specs, e.g. a 1 s flight cannot show a 2 s
  settling time).

Axes the user flies open-loop on purpose (``--open-loop AXIS``) are not judged.

Interference (:func:`interference`) is read from the firmware's run report and the plant's link
statistics: the vehicle disarmed mid-flight, a failsafe that the run did not plan, setpoints from
a source the scenario did not plan, flight parameters changed while armed, stale answers.
Any of them makes the run fail with :data:`EXIT_INTERFERENCE`.

Exit codes of ``fcsitl sitl`` (:data:`EXIT_CODES`; docs/sitl.md): an interrupted run beats a
failed one (what fails after an interrupt is its consequence), which beats interference, which
beats a failed requirement.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from firmware_model.axes import AXES
from firmware_model.link import contract

from ..requirements import DEFAULT_BOUNDS, METRICS, Requirement, evaluate, parse_requirements, scenario_windows
from .exitcodes import (
    EXIT_CODES,
    EXIT_INTERFERENCE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REQUIREMENT,
    EXIT_RUN_FAILED,
    EXIT_USAGE,
    exit_code_table,
)

#: lockstep: largest fraction of the flight's cycles the plant may step on without an answer to
#: the cycle (after every re-send; injected loss makes a few) or that the firmware may answer with
#: the previous attitude [-]
STALE_FRACTION_MAX = 0.01
#: real time: largest fraction of the cycles flown with controls answering a sample more than
#: ``fcsitl.plant.sim.STALE_AGE_CYCLES`` periods old. A loaded machine delays single answers (a
#: fifth of the cycles on a 2-core machine at load 11); more than half means the firmware cannot
#: keep up (issue 14: a 5000-state controller stale in 185 of 200 cycles) [-]
STALE_FRACTION_MAX_REALTIME = 0.5
#: real time: largest fraction of the flight's cycles with a missed deadline (firmware overruns
#: plus plant cycles stepped on without a fresh answer) before the flight no longer shows what
#: the loops do on time; a 60 s 400 Hz flight on a 2-core machine at load 14 misses 0.1 % [-]
DEADLINE_MISS_FRACTION_MAX = 0.01
#: ... and at least this many cycles (a short flight is not judged on one stall of the machine:
#: 20 cycles are 50 ms at 400 Hz; a 1 s flight would otherwise fail on 5 missed cycles) [-]
DEADLINE_MISS_MIN = 20

#: parameters that do not change the flight (GCS telemetry stream rates, set by ground stations)
STREAM_RATE_PARAMS = frozenset(name for name, _hz in contract.STREAMS.values())

_DEG = 180.0 / math.pi


# --------------------------------------------------------------------------- requirements
@dataclass(frozen=True)
class RequirementPlan:
    """Which requirements judge the flight: ``enforced`` decide the verdict, ``advisory`` are reported."""

    enforced: tuple[Requirement, ...]
    advisory: tuple[Requirement, ...]
    source: str  #: "scenario" (its [requirements] table) or "default" (none: divergence only)
    not_judged: tuple[str, ...] = ()  #: open-loop axes


def _only_axes(req: Requirement, axes: Iterable[str]) -> Requirement | None:
    keep = {a: b for a, b in req.bounds.items() if a in set(axes)}
    return replace(req, bounds=keep) if keep else None


def requirement_plan(requirements_table: dict | None, open_loop: Iterable[str] = ()) -> RequirementPlan:
    """The requirements of a flight from its scenario's ``[requirements]`` table (None: absent).

    ``open_loop``: axes flown without a controller on purpose; no requirement judges them.
    """
    ol = tuple(a for a in AXES if a in set(open_loop))
    closed = [a for a in AXES if a not in ol]
    if requirements_table is not None:
        enforced, advisory, source = parse_requirements(requirements_table), [], "scenario"
    else:
        all_defaults = parse_requirements(None)
        enforced = [r for r in all_defaults if r.name == "stability"]
        advisory = [r for r in all_defaults if r.name != "stability"]
        source = "default"
    cut = lambda rs: tuple(x for x in (_only_axes(r, closed) for r in rs) if x is not None)  # noqa: E731
    return RequirementPlan(cut(enforced), cut(advisory), source, ol)


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _fmt(value: float, unit: str) -> str:
    if unit == "%":
        return f"{value:.1f} %"
    if unit == "s":
        return f"{value:.3g} s"
    if unit == "normalized":
        return f"{value:.3f} (normalized)"
    return f"{value:.3g}" + (f" {unit}" if unit and unit != "ratio" else "")


def _failure_text(name: str, axis: str, entry: dict, unit: str) -> str:
    """One line naming the failed requirement, the axis, the value and the bound."""
    if name == "stability":
        parts = []
        r, rb = entry.get("peak_rate_rad_s"), entry["rate_bound_rad_s"]
        a, ab = entry.get("peak_attitude_rad"), entry["attitude_bound_rad"]
        reasons = entry.get("reasons", ["bound"])
        if "bound" in reasons and (r is None or r > rb):
            parts.append(f"peak rate {_fmt(r, 'rad/s') if r is not None else 'not finite'} > {rb:g} rad/s")
        if "bound" in reasons and (a is None or a > ab):
            deg = f" ({a * _DEG:.1f} deg)" if a is not None else ""
            parts.append(f"peak attitude {_fmt(a, 'rad') if a is not None else 'not finite'}{deg} > {ab:g} rad")
        if "linear_unstable" in reasons:
            parts.append(
                f"linearized loop unstable (spectral radius {entry['spectral_radius']:.6f}, "
                f"growth {entry['linear_growth_rate_1_s']:.3g} 1/s)"
            )
        g = entry.get("growth_rate_1_s")
        if "growth" in reasons:
            parts.append(f"the error grows at {_fmt(g, '1/s') if g is not None else 'an unbounded rate'}")
        if "limit_cycle" in reasons:
            f = entry.get("tail_limited_fraction")
            lim = f", actuator limited {f:.0%} of the tail" if f is not None and f > 0 else ""
            amp = entry.get("tail_amplitude")
            parts.append(
                f"limit cycle (amplitude {_fmt(amp, '') if amp is not None else 'not finite'}{lim}, "
                f"growth {_fmt(g, '1/s') if g is not None else 'not finite'})"
            )
        seen = {"linear": "; the flight does not show it", "flight": "; the linearized loop is stable"}
        seen_by = str(entry.get("seen_by") or "")
        what = "stability (divergence)" if "bound" in reasons else "stability"
        return f"{what} on {axis}: " + " and ".join(parts or ["not finite"]) + seen.get(seen_by, "")
    v, b = entry["value"], entry["bound"]
    if v is None:
        why = {
            "settling_time_s": "did not settle within the step window",
            "recovery_s": "did not recover within the disturbance window",
        }.get(name, "not finite")
        return f"{name} on {axis}: {why} (bound {_fmt(b, unit)})"
    return f"{name} on {axis}: {_fmt(v, unit)} > {_fmt(b, unit)}"


#: the stability check's figures in its ``summary.json`` entry (fcsitl.requirements metrics)
STABILITY_FIGURES = (
    "spectral_radius",
    "linear_growth_rate_1_s",
    "growth_rate_1_s",
    "tail_amplitude",
    "tail_limited_fraction",
)


def _detects(resolution: float, linear: bool) -> str:
    """What the stability check can see on this flight (one line)."""
    tail = (
        f"the flight's last windows resolve growth of {resolution:.3g} 1/s or faster"
        if math.isfinite(resolution)
        else "the flight has no tail after its last event to measure a growth on"
    )
    if linear:
        return tail + "; the linearized loop's spectral radius judges any growth, however slow"
    return tail + "; the linearized loop was not computed (slower growth is not judged)"


def check_requirements(plan: RequirementPlan, metrics: Mapping[str, Mapping[str, np.ndarray]], scn) -> dict:
    """Value, bound and verdict of every requirement of ``plan`` on one flight.

    Parameters
    ----------
    plan : :func:`requirement_plan`.
    metrics : axis -> :meth:`fcsitl.requirements.MetricAccumulator.result` of the flight (arrays
        of one flight).
    scn : the :class:`~fcsitl.scenario.Scenario` flown (its measuring windows).

    Returns
    -------
    dict
        The ``requirements`` object of summary.json: ``source``, ``passed`` (every enforced one),
        ``failed`` (one line per failed enforced requirement and axis), ``advisory_failed``,
        ``not_judged`` (open-loop axes), ``checks`` (one per requirement: ``name``, ``metric``,
        ``unit``, ``source``, ``enforced``, ``passed``, ``axes``: axis -> ``value``, ``bound``,
        ``passed``; ``stability`` adds the peaks and their bounds). A requirement the scenario
        cannot measure (no step, no disturbance) is listed in ``not_measured``.
    """
    windows = scenario_windows(scn)
    out: dict = {
        "source": plan.source,
        "passed": True,
        "failed": [],
        "advisory_failed": [],
        "not_judged": {a: "flown open-loop on purpose (--open-loop)" for a in plan.not_judged},
        "not_measured": [],
        "checks": [],
    }
    for enforced, reqs in ((True, plan.enforced), (False, plan.advisory)):
        if not reqs:
            continue
        res = evaluate(list(reqs), {a: dict(metrics[a]) for a in metrics}, windows)
        for r in reqs:
            if r.name not in res:
                out["not_measured"].append(r.name)
                continue
            e = res[r.name]
            unit = DEFAULT_BOUNDS[r.name][1] if r.name in DEFAULT_BOUNDS else METRICS[r.metric][0]
            axes = {}
            for a in e["axes"]:
                v = float(e["axis_values"][a][0])
                b = r.bound(a)
                entry: dict = {"value": _num(v), "bound": b, "passed": bool(v <= b)}
                if r.name == "stability":
                    rb, ab = r.bounds[a]
                    ch = e["checks"][a]
                    entry.update(
                        passed=bool(ch["passed"][0]),
                        reasons=[k for k, hit in ch["reasons"].items() if hit[0]],
                        seen_by=str(ch["seen_by"][0]),
                        peak_rate_rad_s=_num(metrics[a]["peak_rate_rad_s"][0]),
                        rate_bound_rad_s=rb,
                        peak_attitude_rad=_num(metrics[a]["peak_attitude_rad"][0]),
                        attitude_bound_rad=ab,
                        **{k: _num(metrics[a][k][0]) for k in STABILITY_FIGURES if k in metrics[a]},
                        growth_resolution_1_s=_num(ch["resolution_1_s"]),
                        detects=_detects(ch["resolution_1_s"], "spectral_radius" in metrics[a]),
                    )
                axes[a] = entry
                if not entry["passed"]:
                    (out["failed"] if enforced else out["advisory_failed"]).append(
                        _failure_text(r.name, a, entry, unit)
                    )
            passed = bool(e["passed"][0])
            out["checks"].append(
                {
                    "name": r.name,
                    "metric": r.metric,
                    "unit": unit,
                    "source": r.source,
                    "enforced": enforced,
                    "passed": passed,
                    "axes": axes,
                }
            )
            if enforced and not passed:
                out["passed"] = False
    return out


# --------------------------------------------------------------------------- interference
@dataclass(frozen=True)
class RunPlan:
    """What the run itself planned (nothing else may change the flight).

    ``setpoint_link``: where the plant sends the scenario's setpoints (``"hil"`` or ``"gcs"``);
    ``planned_servo_failsafe``: a fault injection meant to trip the servo-Status failsafe.
    """

    setpoint_link: str = "hil"
    planned_servo_failsafe: bool = False
    #: parameter -> changes the run itself makes while armed (a scenario's sysid events set the
    #: SID_* parameters once each, :mod:`fcsitl.sysid_sweep`); only changes beyond these interfere
    planned_params: Mapping[str, int] = field(default_factory=dict)


def _planned_setpoint_sources(plan: RunPlan, pstats: Mapping, fstats: Mapping) -> set[str]:
    """The ``setpoint_sources`` keys (firmware report) the scenario's setpoints come from."""
    if plan.setpoint_link == "hil":
        peer = (fstats.get("hil") or {}).get("peer") or pstats.get("address")
        return {f"hil {peer}"} if peer else set()
    side = pstats.get("gcs_side_address")
    return {f"gcs {side}"} if side else set()


def interference(plan: RunPlan, pstats: Mapping, fstats: Mapping) -> list[dict]:
    """What changed the flight from outside the run's plan, from the two processes' reports.

    Parameters
    ----------
    plan : :class:`RunPlan`.
    pstats : the plant's ``plant_stats.json`` (link statistics; ``{}`` if missing).
    fstats : the firmware's ``firmware_stats.json`` (run report; ``{}`` if missing).

    Returns
    -------
    list of dict
        One entry per kind found: ``name`` (``disarmed``, ``failsafe``, ``foreign_setpoints``,
        ``params_changed``, ``stale_answers``, ``deadline_misses``), ``count`` and a one-line ``detail``.
    """
    found: list[dict] = []
    n = int(pstats.get("disarmed_in_flight") or 0)
    if n:
        found.append(
            {
                "name": "disarmed",
                "count": n,
                "detail": f"the firmware answered disarmed in {n} cycles of the flight (disarmed before the end)",
            }
        )
    fs = int(fstats.get("failsafes") or 0)
    sfs = int(fstats.get("servo_failsafes") or 0)
    if fs or (sfs and not plan.planned_servo_failsafe):
        what = []
        if fs:
            what.append(f"{fs} link-loss failsafe(s)")
        if sfs and not plan.planned_servo_failsafe:
            what.append(f"{sfs} servo-Status failsafe(s)")
        found.append({"name": "failsafe", "count": fs + sfs, "detail": "the firmware entered " + " and ".join(what)})
    sources = dict(fstats.get("setpoint_sources") or {})
    if sources:
        planned = _planned_setpoint_sources(plan, pstats, fstats)
        foreign = {k: v for k, v in sources.items() if k not in planned}
        if foreign:
            found.append(
                {
                    "name": "foreign_setpoints",
                    "count": sum(foreign.values()),
                    "sources": foreign,
                    "detail": "setpoints the scenario did not plan: "
                    + ", ".join(f"{v} from {k}" for k, v in sorted(foreign.items())),
                }
            )
    changed = {
        k: v - plan.planned_params.get(k, 0)
        for k, v in (fstats.get("params_set_armed") or {}).items()
        if k not in STREAM_RATE_PARAMS and v > plan.planned_params.get(k, 0)
    }
    if changed:
        found.append(
            {
                "name": "params_changed",
                "count": sum(changed.values()),
                "params": changed,
                "detail": "parameters changed while armed: "
                + ", ".join(f"{k} ({v}x)" for k, v in sorted(changed.items())),
            }
        )
    cycles = int(pstats.get("cycles") or 0)
    if pstats.get("mode") == "realtime":
        stale, limit = int(pstats.get("stale_controls") or 0), STALE_FRACTION_MAX_REALTIME
        how = "flown with controls more than 4 periods old"
    else:
        stale = int(pstats.get("stepped_on") or 0) + int((fstats.get("hil") or {}).get("stale_attitude") or 0)
        limit = STALE_FRACTION_MAX
        how = "flown without a fresh answer from the firmware"
    if cycles and stale / cycles > limit:
        found.append(
            {
                "name": "stale_answers",
                "count": stale,
                "detail": f"{stale} of {cycles} cycles {how} (more than {limit:.0%})",
            }
        )
    if pstats.get("mode") == "realtime" and cycles:
        # the firmware's overruns while armed: the flight's (its loop runs from start-up on)
        overruns = int(fstats.get("overruns_armed", fstats.get("overruns")) or 0)
        missed = overruns + int(pstats.get("stepped_on") or 0)
        if missed / cycles > DEADLINE_MISS_FRACTION_MAX and missed > DEADLINE_MISS_MIN:
            found.append(
                {
                    "name": "deadline_misses",
                    "count": missed,
                    "detail": f"{missed} deadlines missed in {cycles} real-time cycles ({overruns} "
                    f"firmware overruns while armed, {pstats.get('stepped_on') or 0} plant cycles without a fresh answer; "
                    f"more than {DEADLINE_MISS_FRACTION_MAX:.0%})",
                }
            )
    return found


def exit_code(*, run_failed: bool, interrupted: bool, interfered: bool, requirements_passed: bool) -> int:
    """The exit code of a run (see :data:`EXIT_CODES`; the first that applies)."""
    if interrupted:
        return EXIT_INTERRUPTED
    if run_failed:
        return EXIT_RUN_FAILED
    if interfered:
        return EXIT_INTERFERENCE
    if not requirements_passed:
        return EXIT_REQUIREMENT
    return EXIT_OK


__all__ = [
    "EXIT_CODES",
    "EXIT_INTERFERENCE",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_REQUIREMENT",
    "EXIT_RUN_FAILED",
    "EXIT_USAGE",
    "DEADLINE_MISS_FRACTION_MAX",
    "DEADLINE_MISS_MIN",
    "STALE_FRACTION_MAX",
    "STALE_FRACTION_MAX_REALTIME",
    "RequirementPlan",
    "RunPlan",
    "check_requirements",
    "exit_code",
    "exit_code_table",
    "interference",
    "requirement_plan",
]
