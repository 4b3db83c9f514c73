"""A campaign's tasks (pure): what a worker needs to fly one chunk, and the per-flight table it returns.

:class:`Context` is picklable (a Dask task's argument); :func:`run_chunk` is the task a worker
runs; :func:`fly_chunk` is used as well by the worst-case search and the replays
(:mod:`.report`), which fly single flights of a pair. Below both :mod:`.engine` and :mod:`.report`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.axes import AXES

from ..requirements import METRICS, Requirement, evaluate, scenario_windows
from .flights import FlightBuilder


@dataclass
class Context:
    """What a worker needs to fly chunks of one controller pair (picklable)."""

    name: str
    fb: FlightBuilder
    controllers: dict  #: axis -> firmware_model.coeffs.Coefficients
    requirements: list[Requirement]
    rate_hz: float


def flight_table(ctx: Context, ids: np.ndarray, V: np.ndarray, seeds: np.ndarray, metrics: dict, rejected=None) -> dict:
    """Per-flight columns: id, seed, parameters, metrics per axis, requirement values and verdicts,
    and ``rejected_samples`` (gyro or attitude samples the firmware would refuse: beyond the gyro
    range, non-finite; such a flight diverged, and its SITL replay goes into the wall-clock
    link-loss failsafe, so it replays only up to there)."""
    windows = scenario_windows(ctx.fb.scn)
    cols: dict[str, np.ndarray] = {"flight": np.asarray(ids, np.int64), "seed": np.asarray(seeds, np.int64)}
    for j, p in enumerate(ctx.fb.params):
        cols[p.name] = np.asarray(V[:, j], float)
    for ax in AXES:
        for m in METRICS:
            cols[f"{ax}.{m}"] = np.asarray(metrics[ax][m], float)
    ev = evaluate(ctx.requirements, metrics, windows)
    ok = np.ones(len(ids), bool)
    for name, e in ev.items():
        cols[f"req.{name}.value"] = np.asarray(e["value"], float)
        cols[f"req.{name}.axis"] = np.asarray(e["worst_axis"]).astype(str)
        cols[f"req.{name}.passed"] = np.asarray(e["passed"], bool)
        if "reason" in e:  # stability: why it fails, and whether the linear loop, the flight or both say so
            cols[f"req.{name}.reason"] = np.asarray(e["reason"]).astype(str)
            cols[f"req.{name}.seen_by"] = np.asarray(e["seen_by"]).astype(str)
        ok &= e["passed"]
    cols["passed"] = ok
    cols["rejected_samples"] = np.zeros(len(ids), np.int64) if rejected is None else np.asarray(rejected, np.int64)
    return cols


def fly_chunk(ctx: Context, ids, V, seeds, record=()) -> tuple[dict, dict]:
    """Fly flights ``ids`` (values ``V``, seeds) of one pair: (per-flight columns, records)."""
    from .sim import fly

    res = fly(ctx.controllers, ctx.fb.batch(V, seeds), ctx.rate_hz, record=record)
    table = flight_table(ctx, np.asarray(ids), np.asarray(V), np.asarray(seeds), res.metrics, res.rejected_sensors)
    return table, res.records


def run_chunk(ctx: Context, ids, V, seeds) -> dict:
    """The task a worker runs: one chunk's per-flight columns."""
    return fly_chunk(ctx, ids, V, seeds)[0]
