"""After the sampled flights: statistics, worst-case search, µ cross-check, SITL replays, figures.

:func:`finish` writes ``search/``, ``replays/``, ``figures/`` and returns the summary
(``summary.json``, schema in docs/campaign.md).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from firmware_model.axes import AXES

from ..defaults import airframe_defaults
from ..requirements import evaluate, scenario_windows
from .files import json_default, write_json
from .params import values_of
from .progress import Progress
from .replay import deviation, replay
from .tasks import Context, fly_chunk
from .verdicts import growth_resolution_note, stability_summary

SUMMARY_SCHEMA = "fcsitl.campaign.summary"


def clopper_pearson(k: int, n: int, level: float = 0.95) -> list[float]:
    """The exact (Clopper-Pearson) confidence interval of a pass fraction ``k / n``."""
    from scipy.stats import binomtest

    if n == 0:
        return [0.0, 1.0]
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="exact")
    return [float(ci.low), float(ci.high)]


SAMPLE_FLIGHTS = 20_000  #: flights kept for the figures' scatter panels (a stride sample plus failures)
HIST_BINS = 60


def _chunk_columns(camp, name: str):
    """Each chunk file's needed columns as numpy arrays, one chunk at a time (memory: one chunk)."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    want = ["flight", "seed", "passed", "rejected_samples"] + [p.name for p in camp.params]
    for r in camp.reqs:
        want += [f"req.{r.name}.value", f"req.{r.name}.passed", f"req.{r.name}.axis"]
    files = sorted((camp.out / "results" / name).glob("chunk-*.parquet"))
    have = set(pq.read_schema(files[0]).names) if files else set()
    cols = [c for c in want if c in have]
    for f in files:
        t = pq.read_table(f, columns=cols)
        out = {}
        for c in t.column_names:
            if c.endswith(".axis"):  # the worst axis as an index into AXES (no Python strings)
                col = t.column(c)
                idx = np.full(len(col), -1, np.int8)
                for i, a in enumerate(AXES):
                    idx[pc.equal(col, a).to_numpy(zero_copy_only=False)] = i
                out[c] = idx
            else:
                out[c] = t.column(c).to_numpy(zero_copy_only=False)
        yield out


def scan_results(camp, name: str):
    """Statistics, histograms and a bounded sample of one pair's flights, streaming over the chunk
    files twice (memory bounded by the chunk and the sample, not by the number of flights).

    Returns ``(scan, sample, hists)``: ``scan`` the counts and the worst row per requirement,
    ``sample`` a dict of columns for at most about :data:`SAMPLE_FLIGHTS` flights (every
    ``stride``-th flight plus failing flights), ``hists`` requirement -> (edges, counts, non-finite).
    """
    reqs = [r for r in camp.reqs]
    scan: dict = {"n": 0, "passed": 0, "rejected": 0, "fail_any": 0, "req": {}, "feasible": {"k": 0, "n": 0}}
    infeasible = getattr(camp, "infeasible", {})
    any_infeasible = np.any(np.stack(list(infeasible.values())), axis=0) if infeasible else None
    for c in _chunk_columns(camp, name):
        m = c["flight"].size
        scan["n"] += m
        scan["passed"] += int(c["passed"].sum())
        if any_infeasible is not None:  # flights outside every region where no controller can pass
            feas = ~any_infeasible[c["flight"]]
            scan["feasible"]["n"] += int(feas.sum())
            scan["feasible"]["k"] += int((c["passed"] & feas).sum())
        scan["fail_any"] += int((~c["passed"]).sum())
        if "rejected_samples" in c:
            scan["rejected"] += int(np.count_nonzero(c["rejected_samples"]))
        for r in reqs:
            key = f"req.{r.name}.value"
            if key not in c:
                continue
            v, ok, ax = c[key], c[f"req.{r.name}.passed"], c[f"req.{r.name}.axis"]
            rel = _relative(r, v, ax)
            st = scan["req"].setdefault(
                r.name, {"k": 0, "n": 0, "kf": 0, "nf": 0, "worst": None, "lo": np.inf, "hi": -np.inf}
            )
            st["k"] += int(ok.sum())
            st["n"] += m
            if r.name in infeasible:
                feas = ~infeasible[r.name][c["flight"]]
                st["nf"] += int(feas.sum())
                st["kf"] += int((ok & feas).sum())
            fin = v[np.isfinite(v)]
            if fin.size:
                st["lo"], st["hi"] = min(st["lo"], float(fin.min())), max(st["hi"], float(fin.max()))
            i = int(np.argmax(rel))
            if st["worst"] is None or rel[i] > st["worst"]["rel"]:
                st["worst"] = {
                    "rel": float(rel[i]),
                    "flight": int(c["flight"][i]),
                    "seed": int(c["seed"][i]),
                    "value": float(v[i]),
                    "axis": int(ax[i]),
                    "passed": bool(ok[i]),
                    "params": np.array([c[p.name][i] for p in camp.params], float),
                }
    n = scan["n"]
    stride = max(1, math.ceil(n / SAMPLE_FLIGHTS))
    fstride = max(1, math.ceil(scan["fail_any"] / (SAMPLE_FLIGHTS // 2)))
    hists: dict[str, list[Any]] = {}
    for r in reqs:
        st = scan["req"].get(r.name)
        if st is None:
            continue
        lo, hi = (st["lo"], st["hi"]) if np.isfinite(st["lo"]) else (0.0, 1.0)
        if hi <= lo:
            lo, hi = lo - 0.5, hi + 0.5
        hists[r.name] = [np.linspace(lo, hi, HIST_BINS + 1), np.zeros(HIST_BINS, np.int64), 0]
    parts: list[dict] = []
    nfail = 0
    for c in _chunk_columns(camp, name):
        for rn, h in hists.items():
            v = c[f"req.{rn}.value"]
            fin = np.isfinite(v)
            h[1] += np.histogram(v[fin], bins=h[0])[0]
            h[2] += int((~fin).sum())
        fail = ~c["passed"]
        fidx = nfail + np.cumsum(fail) - 1  # running index among failing flights
        nfail += int(fail.sum())
        keep = (c["flight"] % stride == 0) | (fail & (fidx % fstride == 0))
        parts.append({k: v[keep] for k, v in c.items()})
    sample = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]} if parts else {}
    return scan, sample, {k: (v[0], v[1], v[2]) for k, v in hists.items()}


def _finite(x: float):
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


def _relative(req, values: np.ndarray, axes_col: np.ndarray) -> np.ndarray:
    """Requirement values relative to their bound (worse = larger; NaN = worst); ``axes_col`` holds
    axis names or indices into AXES."""
    bounds = {a: req.bound(a) if a in req.bounds else np.nan for a in AXES}
    if axes_col.dtype.kind in "iu":
        table = np.array([bounds[a] for a in AXES] + [np.nan])
        b = table[axes_col]
    else:
        b = np.array([bounds.get(str(a), np.nan) for a in axes_col], float)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(b > 0, values / b, values - b)
    return np.where(np.isnan(r), np.inf, r)


def _rel(entry: dict) -> float:
    """A worst case's value relative to its bound; None in JSON stands for +inf (never settles, NaN)."""
    r = entry.get("relative")
    return math.inf if r is None else float(r)


def _flight_params(camp, row_values: np.ndarray) -> dict:
    return {p.name: float(v) for p, v in zip(camp.params, row_values, strict=True)}


def requirement_stats(camp, scan: dict) -> dict:
    """Per requirement: pass counts, Clopper-Pearson interval, worst sampled flight."""
    out = {}
    for r in camp.reqs:
        st = scan["req"].get(r.name)
        if st is None:
            continue
        w, k, n = st["worst"], st["k"], st["n"]
        out[r.name] = {
            "metric": r.metric,
            "bound": {a: (list(b) if isinstance(b, tuple) else b) for a, b in r.bounds.items()},
            "unit": r.unit,
            "source": r.source,
            "flights": n,
            "passed": k,
            "pass_fraction": k / n if n else None,
            "pass_ci95": clopper_pearson(k, n),
            **_feasible_part(r.name in getattr(camp, "infeasible", {}), st.get("kf", 0), st.get("nf", 0)),
            "worst_sampled": {
                "flight": w["flight"],
                "seed": w["seed"],
                "value": _finite(w["value"]),
                "relative": _finite(w["rel"]),
                "axis": AXES[w["axis"]] if w["axis"] >= 0 else None,
                "passed": w["passed"],
                "parameters": _flight_params(camp, w["params"]),
                "unit_point": camp.plan.unit[w["flight"]].tolist(),
            },
        }
    return out


def _feasible_part(has_region: bool, k: int, n: int) -> dict:
    """``feasible``: the pass counts over the flights outside the region where no controller can
    pass (:mod:`.feasibility`); absent when there is no such region."""
    if not has_region:
        return {}
    return {
        "feasible": {
            "flights": n,
            "passed": k,
            "pass_fraction": k / n if n else None,
            "pass_ci95": clopper_pearson(k, n),
        }
    }


def fly_alone(ctx: Context, req, V: np.ndarray, seed: int, windows) -> tuple[dict, float]:
    """One flight flown by itself (as its replay flies it): its requirement entry and its value
    relative to the bound."""
    cols, _ = fly_chunk(ctx, [0], V[None, :], [seed])
    e = evaluate([req], {a: {m: cols[f"{a}.{m}"] for m in _metric_names()} for a in AXES}, windows)[req.name]
    return e, float(_relative(req, e["value"], e["worst_axis"])[0])


def fly_each(ctx: Context, reqs, Vs: list, seeds: list, windows) -> list[tuple[dict, float]]:
    """:func:`fly_alone` of several (requirement, flight) pairs, flown in one batch."""
    if not Vs:
        return []
    cols, _ = fly_chunk(ctx, np.arange(len(Vs)), np.stack(Vs), list(seeds))
    metrics = {a: {m: cols[f"{a}.{m}"] for m in _metric_names()} for a in AXES}
    out = []
    for i, req in enumerate(reqs):
        one = {a: {m: v[i : i + 1] for m, v in ms.items()} for a, ms in metrics.items()}
        e = evaluate([req], one, windows)[req.name]
        out.append((e, float(_relative(req, e["value"], e["worst_axis"])[0])))
    return out


def _search_flier(camp, ex, ctx: Context, seeds: list[int], lo, hi, whole):
    """The searches' batch flight: ``fly(searches, pops)`` flies every population of this batch (unit
    points; each search with its own start flight's noise draw) through the executor, in chunks,
    each distinct point once, and returns each population's per-flight columns."""
    params = camp.params
    chunk = camp.spec.chunk

    def fly(searches: list[int], pops: list[np.ndarray]) -> list[dict]:
        U = np.concatenate(pops)
        # each search flies its own start flight's noise draw (searches: those of this batch)
        sd = np.concatenate([np.full(p.shape[0], seeds[i]) for i, p in zip(searches, pops, strict=True)])
        key = np.concatenate([U, sd[:, None]], axis=1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)  # the first generations overlap
        V = values_of(lo, hi, whole, uniq[:, :-1]) if params else uniq[:, :-1]
        ids = np.arange(uniq.shape[0])
        parts = [
            (ids[a : a + chunk], V[a : a + chunk], uniq[a : a + chunk, -1].astype(np.int64))
            for a in range(0, uniq.shape[0], chunk)
        ]
        cols = ex.map(ctx, parts)
        allc = {k: np.concatenate([c[k] for c in cols]) for k in cols[0]}
        out, a = [], 0
        for p in pops:
            sel = inv.reshape(-1)[a : a + p.shape[0]]
            out.append({k: v[sel] for k, v in allc.items()})
            a += p.shape[0]
        return out

    return fly


def search_pair(camp, ex, ctx: Context, stats: dict) -> dict:
    """Differential evolution for the worst value of every requirement of one pair, all searches
    flown in shared batches (cached in search/<pair>/<requirement>.json).

    Each search flies the noise draw of its requirement's worst sampled flight and starts from it
    (``x0``), so it can only find the same or a worse value.
    """
    from .search import worst_cases_together

    params = camp.params
    lo = np.array([p.lo for p in params])
    hi = np.array([p.hi for p in params])
    whole = np.array([p.integer for p in params], bool)
    windows = scenario_windows(camp.scn)
    found, todo = {}, []
    for r in camp.reqs:
        if r.name not in stats:
            continue
        path = camp.out / "search" / ctx.name / f"{r.name}.json"
        if path.exists():
            found[r.name] = json.loads(path.read_text())
        else:
            todo.append(r)
    if not todo:
        return found
    seeds = [int(stats[r.name]["worst_sampled"]["seed"]) for r in todo]
    flier = _search_flier(camp, ex, ctx, seeds, lo, hi, whole)
    # one unit per generation flown (every active search's population in one batch): at most
    # maxiter + 1 (a search that converges stops early, so the ETA is an upper bound)
    pr = Progress(
        camp.spec.search["maxiter"] + 1, camp.log, camp.progress, label="generations", phase=f"search {ctx.name}"
    )

    def fly(searches: list[int], pops: list[np.ndarray]) -> list[dict]:
        out = flier(searches, pops)
        pr.add(1)
        return out

    def objective(req):
        return lambda c: _relative(req, c[f"req.{req.name}.value"], c[f"req.{req.name}.axis"])

    sp = camp.spec.search
    camp.say(f"{ctx.name}: worst-case search for {', '.join(r.name for r in todo)} (shared batches)")
    res = worst_cases_together(
        [objective(r) for r in todo],
        fly,
        len(params),
        x0=[np.asarray(stats[r.name]["worst_sampled"]["unit_point"], float) for r in todo],
        maxiter=sp["maxiter"],
        population=sp["population"],
        seed=int(camp.spec.seed),
    )
    picks = []  # per search: (result, note, parameter values)
    for r, rr in zip(todo, res, strict=True):
        start = stats[r.name]["worst_sampled"]
        note = None
        if rr["value"] < _rel(start):
            # the optimizer maps its points through its own scaling (last-bit changes of the start
            # point), which a discontinuous metric (a settling time jumps by samples) may notice:
            # the start point itself stays the worst known
            rr = {**rr, "x": np.asarray(start["unit_point"], float), "value": _rel(start)}
            note = "differential evolution found nothing worse than its start, the worst sampled flight"
        V = values_of(lo, hi, whole, np.asarray(rr["x"], float)[None, :])[0] if params else rr["x"]
        if note is not None:
            V = np.array([start["parameters"][p.name] for p in params], float)
        picks.append((rr, note, np.asarray(V, float)))
    # every search's worst flown again as its replay flies it: all of them in one batch (a flight's
    # trajectory does not depend on the other flights of its batch)
    again = fly_each(ctx, todo, [v for _rr, _n, v in picks], seeds, windows)
    for r, (rr, note, V), seed, (e, rel) in zip(todo, picks, seeds, again, strict=True):
        start = stats[r.name]["worst_sampled"]
        if note is None and rel < _rel(start):
            # a safeguard: what is reported and replayed is the flight flown again here; should it
            # be better than the search recorded, the worst sampled flight stays the worst known
            note = (
                f"the search's worst ({rr['value']:.6g} of the bound) flies again at {rel:.6g}; "
                "the worst sampled flight is kept"
            )
            rr = {**rr, "x": np.asarray(start["unit_point"], float)}
            V = np.array([start["parameters"][p.name] for p in params], float)
            e, rel = fly_alone(ctx, r, V, seed, windows)
        out = {
            "value": _finite(float(e["value"][0])),
            "relative": _finite(rel),
            "axis": str(e["worst_axis"][0]),
            "passed": bool(e["passed"][0]),
            "seed": seed,
            "parameters": _flight_params(camp, V),
            "unit_point": rr["x"].tolist(),
            "evaluations": rr["evaluations"],
            "generations": rr["generations"],
            "method": "scipy.optimize.differential_evolution(vectorized=True), x0 = worst sampled flight",
            "note": note,
        }
        write_json(out, camp.out / "search" / ctx.name / f"{r.name}.json")
        found[r.name] = out
    return found


def _metric_names():
    from ..requirements import METRICS

    return list(METRICS)


def replay_worst(
    camp, ctx: Context, req_name: str, worst: dict, done: dict, *, figures: str = "wait", batch_rows=None
) -> dict:
    """Replay the worst flight of a requirement in the SITL (one replay per distinct flight:
    ``done`` holds those flown; ``figures`` as :func:`.replay.replay` takes it; ``batch_rows`` the
    batch simulator's record of the flight, flown here when not given)."""
    params = worst["parameters"]
    key = (json.dumps(params, sort_keys=True), worst["seed"])
    if key in done:
        return done[key]
    folder = camp.out / "replays" / ctx.name / req_name
    if batch_rows is None:
        V = np.array([params[p.name] for p in camp.params], float)
        _, rec = fly_chunk(ctx, [0], V[None, :], [worst["seed"]], record=[0])
        batch_rows = rec[0]
    summary_path = folder / "summary.json"
    if summary_path.exists() and (folder / "plant.csv").exists():  # replayed before an interruption
        from ..plant.core import read_csv

        s = json.loads(summary_path.read_text())
        code = s["exit_code"] if isinstance(s.get("exit_code"), int) else (0 if s.get("ok") else 1)
        csv = read_csv(folder / "plant.csv")
    else:
        if folder.exists():
            import shutil

            shutil.rmtree(folder)  # an incomplete replay: fly it again
        code, _summary, csv = replay(camp.fb, params, worst["seed"], camp.files[ctx.name], folder, figures=figures)
    folder.parent.mkdir(parents=True, exist_ok=True)
    np.save(folder / "batch.npy", batch_rows)
    out = {"folder": str(folder), "exit_code": code}
    if csv is not None:
        cols, data = csv
        out["deviation"] = deviation(batch_rows, cols, data)
    else:
        out["deviation"] = None
    done[key] = out
    return out


#: SITL replays flown at once (each is two lockstep processes that mostly wait for each other)
REPLAY_CONCURRENCY = 2


def replay_pair(camp, ctx: Context, stats: dict) -> None:
    """Replay every requirement's worst flight (the worse of sampled and searched) in the SITL,
    one replay per distinct flight, :data:`REPLAY_CONCURRENCY` at a time; ``stats[name]["replay"]``.

    The replays' own figures (``response.png``, ``actuators.png``) are drawn only when the
    campaign draws figures."""
    from concurrent.futures import ThreadPoolExecutor

    chosen: dict = {}
    distinct: dict = {}
    for rname, st in stats.items():
        worst = st["worst_sampled"]
        ws = st.get("worst_searched")
        if ws is not None and _rel(ws) > _rel(worst):
            worst = ws
        key = (json.dumps(worst["parameters"], sort_keys=True), worst["seed"])
        chosen[rname] = (worst, key, "searched" if worst is ws else "sampled")
        distinct.setdefault(key, (rname, worst))
    figures = "wait" if camp.spec.figures["enabled"] else "none"
    # the batch's record of every replayed flight, in one batch here (the SITL replays run in threads)
    items = list(distinct.values())
    V = np.array([[w["parameters"][p.name] for p in camp.params] for _r, w in items], float).reshape(len(items), -1)
    n = len(items)
    _, rec = fly_chunk(ctx, np.arange(n), V, [w["seed"] for _r, w in items], record=list(range(n)))

    pr = Progress(n, camp.log, camp.progress, label="replays", phase=f"SITL replays {ctx.name}")

    def one(i: int):
        rname, worst = items[i]
        camp.say(f"{ctx.name}: SITL replay of the worst {rname} flight")
        res = replay_worst(camp, ctx, rname, worst, {}, figures=figures, batch_rows=rec[i])
        pr.add(1)
        return res

    with ThreadPoolExecutor(max_workers=REPLAY_CONCURRENCY) as pool:
        results = dict(zip(distinct, pool.map(one, range(n)), strict=True))
    for rname, (_worst, key, of) in chosen.items():
        stats[rname]["replay"] = {**results[key], "of": of}


def mu_crosscheck_pair(camp, ctx: Context) -> dict:
    """robstab margin vs the campaign's first unstable flight, per axis (cached in search/)."""
    from .crosscheck import mu_crosscheck

    path = camp.out / "search" / ctx.name / "mu_crosscheck.json"
    if path.exists():
        return json.loads(path.read_text())
    out = {}
    pr = Progress(len(ctx.controllers), camp.log, camp.progress, label="axes", phase=f"µ cross-check {ctx.name}")
    for a, c in ctx.controllers.items():
        camp.say(f"{ctx.name}: µ cross-check, {a}")
        try:
            out[a] = mu_crosscheck(c, camp.af, rate_hz=camp.rate)
        except Exception as e:  # noqa: BLE001 - e.g. a file without its continuous controller
            out[a] = {"error": f"{type(e).__name__}: {e}"}
        pr.add(1)
    write_json(out, path)
    return out


def finish(camp, ex, timing: dict) -> dict:
    """Statistics, search, cross-check, replays and figures; the summary."""
    import time

    spec = camp.spec
    summary: dict = {
        "schema": SUMMARY_SCHEMA,
        "schema_version": 1,
        "name": spec.name,
        "out": str(camp.out),
        "executor": ex.name,
        "sampling": spec.sampling,
        "seed": spec.seed,
        "flights_per_controller": camp.plan.n,
        "vertices": int(camp.plan.vertex.sum()),
        "scenario": {"name": camp.scn.name, "source": camp.scn.source, "duration_s": camp.scn.duration_s},
        "airframe": camp.af.source,
        "parameters": [{"name": p.name, "min": p.lo, "max": p.hi, "unit": p.unit} for p in camp.params],
        "requirements": [
            {"name": r.name, "metric": r.metric, "bound": r.bounds, "unit": r.unit, "source": r.source}
            for r in camp.reqs
        ],
        "feasibility": [f.as_json() for f in getattr(camp, "floors", [])],
        "controllers": {},
        "stability_detection": growth_resolution_note(camp.scn),
        "airframe_defaults": airframe_defaults(camp.af),
        "timing": dict(timing),
    }
    tables = {}
    t_search = t_replay = t_cross = 0.0
    for name, ctx in camp.contexts.items():
        scan, sample, hists = scan_results(camp, name)
        tables[name] = (sample, hists)
        n, k = scan["n"], scan["passed"]
        stats = requirement_stats(camp, scan)
        entry = {
            "files": {a: str(f) for a, f in camp.files[name].items()},
            "flights_with_rejected_samples": scan["rejected"],
            "flights": n,
            "passed": k,
            "pass_fraction": k / n if n else None,
            "pass_ci95": clopper_pearson(k, n),
            **_feasible_part(bool(getattr(camp, "infeasible", {})), scan["feasible"]["k"], scan["feasible"]["n"]),
            "requirements": stats,
        }
        stab = stability_summary(camp.out, name, camp.params)
        if stab is not None:
            entry["stability"] = stab
        if spec.search["enabled"]:
            t = time.perf_counter()
            for rname, ws in search_pair(camp, ex, ctx, stats).items():
                stats[rname]["worst_searched"] = ws
            t_search += time.perf_counter() - t
        if spec.replay["enabled"]:
            t = time.perf_counter()
            replay_pair(camp, ctx, stats)
            t_replay += time.perf_counter() - t
            devs = [s["replay"]["deviation"] for s in stats.values() if s.get("replay", {}).get("deviation")]
            entry["replay_deviation_max"] = {
                "rate_rad_s": max((d["rate_rad_s"] for d in devs), default=None),
                "command": max((d["command"] for d in devs), default=None),
            }
        if spec.crosscheck["enabled"]:
            t = time.perf_counter()
            entry["mu_crosscheck"] = mu_crosscheck_pair(camp, ctx)
            t_cross += time.perf_counter() - t
        summary["controllers"][name] = entry
    summary["timing"]["crosscheck_s"] = t_cross
    summary["timing"]["search_s"] = t_search
    summary["timing"]["replay_s"] = t_replay
    summary["figures"] = []  # none with [figures] enabled = false
    if spec.figures["enabled"]:
        try:
            from .figures import campaign_figures

            summary["figures"] = campaign_figures(camp, tables, summary)
        except Exception as e:  # noqa: BLE001 - figures must never hide the campaign's result
            summary["figures_error"] = f"{type(e).__name__}: {e}"
    return json.loads(json.dumps(summary, default=json_default, allow_nan=True), parse_constant=lambda c: None)


__all__ = ["clopper_pearson", "finish", "requirement_stats"]
