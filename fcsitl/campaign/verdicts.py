"""The campaign's stability verdicts in numbers: reasons, linear vs flown, the worst loop (pure
over the per-flight table, streaming chunk by chunk).

Every flight's ``stability`` requirement (:func:`fcsitl.requirements.stability_check`) has a
reason column (``bound``, ``linear_unstable``, ``growth``, ``limit_cycle``) and a ``seen_by``
column (the linearized loop, the flight, or both); every axis has the loop's
``spectral_radius`` and ``linear_growth_rate_1_s`` beside the measured ``growth_rate_1_s``.
:func:`stability_summary` counts them and names the flight whose linearized loop is the least
stable; :func:`growth_resolution_note` says how slow a growth the scenario's flights can see.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from firmware_model.axes import AXES

from ..requirements import GROWTH_TO_SEE_1_S, STABILITY_REASONS, growth_resolution, scenario_windows

_AXIS_COLS = ("spectral_radius", "linear_growth_rate_1_s", "growth_rate_1_s", "tail_amplitude", "tail_limited_fraction")


def growth_resolution_note(scn) -> dict:
    """The slowest growth the scenario's last two windows resolve, per axis [1/s], and a warning
    (one line, or None) when a growth of :data:`~fcsitl.requirements.GROWTH_TO_SEE_1_S` is too
    slow for them."""
    win = scenario_windows(scn)
    res = {a: growth_resolution(win[a]) for a in AXES}
    worst = max(res.values())
    tail = min(win[a].tail_s for a in AXES)
    warning = None
    if not worst <= GROWTH_TO_SEE_1_S:
        what = f"growth of {worst:.3g} 1/s or faster" if np.isfinite(worst) else "no growth at all (no tail)"
        warning = (
            f"the flights of scenario {scn.name!r} are too short to see a growth rate of {GROWTH_TO_SEE_1_S:g} 1/s: "
            f"their last windows (T = {tail:.3g} s after the last event) resolve {what}; "
            "a slower divergence is judged by the linearized loop's spectral radius alone"
        )
    return {
        "growth_resolution_1_s": {a: (float(v) if np.isfinite(v) else None) for a, v in res.items()},
        "growth_to_see_1_s": GROWTH_TO_SEE_1_S,
        "tail_window_s": {a: win[a].tail_s for a in AXES},
        "warning": warning,
    }


def stability_summary(out: Path, name: str, params) -> dict | None:
    """Counts of the stability reasons and of ``seen_by``, and the flight with the largest
    spectral radius (over both axes), of one pair's per-flight table (None: no stability column)."""
    import pyarrow.parquet as pq

    files = sorted((Path(out) / "results" / name).glob("chunk-*.parquet"))
    if not files or "req.stability.reason" not in pq.read_schema(files[0]).names:
        return None
    want = ["flight", "seed", "req.stability.reason", "req.stability.seen_by", "req.stability.passed"]
    want += [f"{a}.{m}" for a in AXES for m in _AXIS_COLS] + [p.name for p in params]
    reasons = dict.fromkeys(STABILITY_REASONS, 0)
    seen: dict[str, int] = {"linear+flight": 0, "linear": 0, "flight": 0}
    n = failed = 0
    worst: dict | None = None
    peak_lin_growth_stable = -np.inf
    for f in files:
        t = pq.read_table(f, columns=want)
        c = {k: t.column(k).to_numpy(zero_copy_only=False) for k in t.column_names}
        n += c["flight"].size
        failed += int((~c["req.stability.passed"]).sum())
        rs = c["req.stability.reason"].astype(str)
        for r in STABILITY_REASONS:
            reasons[r] += int(sum(r in x.split(",") for x in rs if x))
        for k in seen:
            seen[k] += int(np.count_nonzero(c["req.stability.seen_by"].astype(str) == k))
        rho = np.stack([c[f"{a}.spectral_radius"] for a in AXES])  # (2, m)
        rho_f = np.where(np.isnan(rho), -np.inf, rho)
        ax = np.argmax(rho_f, axis=0)
        best = rho_f[ax, np.arange(ax.size)]
        i = int(np.argmax(best))
        if np.isfinite(best[i]) and (worst is None or best[i] > worst["spectral_radius"]):
            a = AXES[int(ax[i])]
            worst = {
                "flight": int(c["flight"][i]),
                "seed": int(c["seed"][i]),
                "axis": a,
                "spectral_radius": float(best[i]),
                "linear_growth_rate_1_s": float(c[f"{a}.linear_growth_rate_1_s"][i]),
                "growth_rate_1_s": _num(c[f"{a}.growth_rate_1_s"][i]),
                "tail_amplitude": _num(c[f"{a}.tail_amplitude"][i]),
                "tail_limited_fraction": _num(c[f"{a}.tail_limited_fraction"][i]),
                "reason": str(rs[i]),
                "seen_by": str(c["req.stability.seen_by"][i]),
                "parameters": {p.name: float(c[p.name][i]) for p in params},
            }
        lin = np.stack([c[f"{a}.linear_growth_rate_1_s"] for a in AXES])
        ok = np.all(rho <= 1.0, axis=0)
        if ok.any():
            peak_lin_growth_stable = max(peak_lin_growth_stable, float(np.nanmax(lin[:, ok])))
    return {
        "flights": n,
        "failed": failed,
        "reasons": reasons,
        "seen_by": seen,
        "worst_spectral_radius": worst,
        "slowest_stable_decay_1_s": None if not np.isfinite(peak_lin_growth_stable) else -peak_lin_growth_stable,
    }


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


__all__ = ["growth_resolution_note", "stability_summary"]
