"""The objective of a controller pair on a model set of flights (pure but for the batch flights).

The model set is a list of flights of the campaign's box (parameter values and a noise seed).
A pair is flown on all of them at once (:func:`fcsitl.campaign.tasks.fly_chunk`, the campaign's
own batch flights and requirement evaluation), then

* **soft** = the mean over the model set of the sum over requirements of ``max(0, v/b - 1)``
  (each requirement's value relative to its bound on the flight's worst axis, capped at
  :data:`CAP`; a never-settling or diverged value counts as the cap), only where the requirement
  is feasible (:func:`fcsitl.campaign.feasibility.infeasible_flights`: flights where no controller
  can meet it are left out, and said so);
* **hard** = the constraint violation: ``max(0, rho - RHO_MAX)`` of the linearized loop's
  spectral radius (the ``spectral_radius`` metric the batch flights return) per axis, plus the
  time at a deflection limit (``saturation_s``) per axis [s], summed over flights;
* **summary** = the mean peak actuator command (worst axis), so the design is not over-designed.

``objective = soft + HARD_WEIGHT * hard + actuator_weight * summary``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.axes import AXES

CAP = 10.0  #: a requirement's relative value counts at most this much (NaN / inf count as CAP)
RHO_MAX = 1.0 - 1e-3  #: the largest spectral radius accepted (a discrete loop is stable below 1)
HARD_WEIGHT = 100.0


@dataclass
class ModelSet:
    """Flights: parameter values ``V`` (M, P), seeds (M,), and where each came from."""

    V: np.ndarray
    seeds: np.ndarray
    sources: list[str]

    @property
    def n(self) -> int:
        return int(self.seeds.shape[0])

    def add(self, V: np.ndarray, seed: int, source: str) -> bool:
        """Add a flight unless it is already in the set (same values and seed); True if added."""
        V = np.asarray(V, float)
        same = np.all(np.isclose(self.V, V[None, :], rtol=0, atol=1e-12), axis=1) & (self.seeds == seed)
        if same.any():
            return False
        self.V = np.vstack([self.V, V[None, :]])
        self.seeds = np.append(self.seeds, np.int64(seed))
        self.sources.append(source)
        return True

    def as_dict(self, names) -> list[dict]:
        return [
            {"parameters": dict(zip(names, map(float, v), strict=True)), "seed": int(s), "source": src}
            for v, s, src in zip(self.V, self.seeds, self.sources, strict=True)
        ]


def initial_model_set(params, max_vertices: int, seed: int) -> tuple[ModelSet, str]:
    """The nominal flight (every parameter at its nominal: 0 for a delta, else the box's centre)
    and the box's vertices: all of them when 2^P <= ``max_vertices``, else ``max_vertices`` of them
    drawn without replacement (numpy ``default_rng(seed)``), always including the all-low and the
    all-high corners. Returns the set and a sentence saying which vertices."""
    P = len(params)
    lo = np.array([p.lo for p in params], float)
    hi = np.array([p.hi for p in params], float)
    nominal = np.array(
        [0.0 if p.name.startswith("delta.") and p.lo <= 0 <= p.hi else 0.5 * (p.lo + p.hi) for p in params]
    )
    rows, sources = [nominal], ["nominal"]
    nv = 2**P
    if nv <= max_vertices:
        idx = np.arange(nv)
        note = f"nominal + all {nv} vertices of the {P}-parameter box"
    else:
        rng = np.random.default_rng(seed)
        k = max(0, max_vertices - 2)
        rest = rng.choice(np.arange(1, nv - 1), size=min(k, nv - 2), replace=False) if k else np.zeros(0, int)
        idx = np.concatenate([[0, nv - 1], np.sort(rest)])[:max_vertices]
        note = (
            f"nominal + {len(idx)} of the {nv} vertices of the {P}-parameter box (all-low, all-high and "
            f"{max(0, len(idx) - 2)} drawn at random with seed {seed})"
        )
    for i in idx:
        bits = np.array([(int(i) >> (P - 1 - j)) & 1 for j in range(P)], bool)
        rows.append(np.where(bits, hi, lo))
        sources.append(f"vertex {int(i)}")
    seeds = np.random.SeedSequence(seed).generate_state(len(rows), dtype=np.uint32).astype(np.int64)
    return ModelSet(np.array(rows, float).reshape(len(rows), P), seeds, sources), note


def violations(
    table: dict, reqs, infeasible: dict[str, np.ndarray] | None, windows=None
) -> tuple[np.ndarray, np.ndarray]:
    """Per flight: the summed relative violation of the feasible requirements, and whether every
    feasible requirement passed. A step metric that is not finite (a step never settled within its
    window) counts as ``1 + |final_error| / band`` (band: 2 % of the step, capped at :data:`CAP`)
    when ``windows`` give the step, so the optimiser sees how far from settling a flight is."""
    n = len(table["flight"])
    soft = np.zeros(n)
    ok = np.ones(n, bool)
    for r in reqs:
        key = f"req.{r.name}.value"
        if key not in table:
            continue
        v = np.asarray(table[key], float)
        axes = np.asarray(table[f"req.{r.name}.axis"]).astype(str)
        b = np.array([r.bound(a) if a in r.bounds else np.nan for a in axes], float)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(b > 0, v / b, v - b + 1.0)
        rel = np.where(np.isfinite(rel), np.minimum(rel, CAP), _unsettled(table, r, axes, windows))
        feas = np.ones(n, bool) if not infeasible or r.name not in infeasible else ~np.asarray(infeasible[r.name])
        soft += np.where(feas, np.maximum(0.0, rel - 1.0), 0.0)
        ok &= np.asarray(table[f"req.{r.name}.passed"], bool) | ~feas
    return soft, ok


def _unsettled(table: dict, r, axes: np.ndarray, windows) -> np.ndarray:
    """The graded stand-in of a non-finite step metric on each flight's worst axis (see :func:`violations`)."""
    from ..requirements import STEP_METRICS

    n = len(axes)
    if windows is None or r.metric not in STEP_METRICS:
        return np.full(n, CAP)
    out = np.full(n, CAP)
    for a in AXES:
        w = windows[a].step
        col = f"{a}.final_error"
        if w is None or col not in table or w[2] == 0:
            continue
        fe = np.abs(np.asarray(table[col], float)) / (0.02 * abs(w[2]))
        g = np.where(np.isfinite(fe), np.minimum(1.0 + fe, CAP), CAP)
        out = np.where(axes == a, g, out)
    return out


def objective_of(table: dict, reqs, infeasible, actuator_weight: float, windows=None) -> dict:
    """The objective's parts from a flown table (module docstring)."""
    soft_f, ok = violations(table, reqs, infeasible, windows)
    rho = np.stack([np.asarray(table[f"{a}.spectral_radius"], float) for a in AXES])
    rho = np.where(np.isfinite(rho), rho, 2.0)
    sat = np.stack([np.asarray(table[f"{a}.saturation_s"], float) for a in AXES])
    sat = np.where(np.isfinite(sat), sat, 1.0)
    hard = float(np.sum(np.maximum(0.0, rho - RHO_MAX)) + np.sum(sat))
    peak = np.stack([np.asarray(table[f"{a}.peak_actuator"], float) for a in AXES])
    peak = np.where(np.isfinite(peak), peak, 1.0).max(axis=0)
    soft = float(np.mean(soft_f))
    summary = float(np.mean(peak))
    return {
        "objective": soft + HARD_WEIGHT * hard + actuator_weight * summary,
        "soft": soft,
        "hard": hard,
        "summary_peak_actuator": summary,
        "spectral_radius_max": float(rho.max()),
        "saturation_s_total": float(np.sum(sat)),
        "flights": int(len(ok)),
        "passed_feasible": int(ok.sum()),
        "per_flight_violation": soft_f,
    }


def fly_model_set(ctx, ms: ModelSet) -> dict:
    """The model set's flights of the pair in ``ctx`` (one batch)."""
    from ..campaign.tasks import fly_chunk

    return fly_chunk(ctx, np.arange(ms.n), ms.V, ms.seeds)[0]


__all__ = ["ModelSet", "fly_model_set", "initial_model_set", "objective_of", "violations"]
