"""The tuning loop (shell): optimise on the model set, clear with a campaign, grow the set, repeat.

The systune / CONDUIT pattern (docs/tune.md): each outer iteration minimises the objective
(:mod:`.objective`) over the unit box of the tunable space (:mod:`.space`) with
``scipy.optimize.minimize(method="Nelder-Mead", bounds=...)`` from the best point so far; then
flies a campaign (the campaign file's envelope and requirements, ``tune.flights`` sampled
flights + the vertices, a new sampling seed per iteration, its worst-case search when
``tune.search``) of the best pair; the campaign's worst failing flights where the requirement is
feasible (sampled and searched) join the model set. It stops when a campaign finds no feasible
failing flight outside the model set, or after ``max_outer`` iterations. Everything is recorded
in ``tune.json`` after each evaluation batch and each iteration; ``resume`` continues from it
(an outer iteration interrupted part-way is run again from its start).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import firmware_model.coeffs as schema
from firmware_model.axes import AXES

from ..campaign.files import read_results, write_json
from .objective import ModelSet, fly_model_set, initial_model_set, objective_of, violations
from .space import pid_problem
from .spec import TuneError, TuneSpec

SCHEMA = "fcsitl.tune"
SIMPLEX_STEP = 0.2  #: the initial simplex's edge in the unit box


class Tuner:
    """One tuning run into ``out`` (``resume``: continue the run there; ``campaign``/``tune`` None)."""

    def __init__(self, campaign, tune: TuneSpec | None, out: Path, *, progress=True, resume=False, log=None):
        from ..campaign.spec import CampaignSpec

        self.out = Path(out)
        self.log = log or sys.stderr
        self.progress = progress
        self.state: dict = {}  #: tune.json (empty until prepare() of a new run)
        if resume:
            p = self.out / "tune.json"
            if not p.exists():
                raise TuneError(f"--resume {self.out}: no tuning run there (no tune.json)")
            from .. import inputs

            try:
                doc = inputs.read_json(p, what="tuning state", error=TuneError)  # the input rules: size, UTF-8, ...
            except TuneError as e:
                raise TuneError(f"--resume {self.out}: tune.json is not a tuning run ({e})") from None
            try:
                if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
                    raise ValueError(f"schema {doc.get('schema') if isinstance(doc, dict) else None!r}")
                self.state = doc
                campaign = CampaignSpec.from_dict(self.state["campaign"])
                tune = TuneSpec.from_dict(self.state["tune"])
            except (ValueError, KeyError, TypeError) as e:
                raise TuneError(f"--resume {self.out}: tune.json is not a tuning run ({e})") from None
        assert campaign is not None and tune is not None
        self.cspec, self.tune = campaign, tune
        self.timing = {"flying_s": 0.0, "synthesis_s": 0.0, "campaign_s": 0.0}

    def say(self, msg: str) -> None:
        if self.progress:
            print(f"tune: {msg}", file=self.log, flush=True)

    # -- set-up (validates everything; writes nothing) ------------------------------------
    def prepare(self, max_outer: int | None) -> None:
        from ..campaign.feasibility import assess
        from ..campaign.flights import FlightBuilder
        from ..requirements import scenario_windows

        af, scn, params, reqs = self.cspec.load()
        self.af, self.scn, self.params, self.reqs = af, scn, params, reqs
        self.fb = FlightBuilder(af, scn, params, af.loop_rate_hz)
        self.windows = scenario_windows(scn)
        self.problem = pid_problem(af, self.tune)
        self.floors = assess(params, reqs, scn, af)
        self.max_outer = int(max_outer or self.tune.max_outer)
        if self.state and self.state["status"] == "max_outer" and self.max_outer > len(self.state["iterations"]):
            self.state["status"] = "running"  # resumed with a larger --max-outer: continue
        if not self.state:
            ms, note = initial_model_set(params, self.tune.max_vertices, self.cspec.seed)
            self.ms, self.ms_note = ms, note
            self.state = {
                "schema": SCHEMA,
                "schema_version": 1,
                "campaign": self.cspec.as_dict(),
                "tune": self.tune.as_dict(),
                "space": self.problem.space.as_dict(),
                "start": dict(zip(self.problem.space.names, map(float, self.problem.start()), strict=True)),
                "model_set_note": note,
                "model_set": [],
                "evaluations": [],
                "iterations": [],
                "status": "running",
            }
        else:
            pnames = [p.name for p in params]
            rows = self.state["model_set"]
            self.ms = ModelSet(
                np.array([[r["parameters"][n] for n in pnames] for r in rows], float).reshape(len(rows), len(pnames)),
                np.array([r["seed"] for r in rows], np.int64),
                [r["source"] for r in rows],
            )
            self.ms_note = self.state["model_set_note"]
            self.timing = {**self.timing, **self.state.get("timing", {})}
            done = len(self.state["iterations"])
            self.state["evaluations"] = [e for e in self.state["evaluations"] if e["outer"] < done]
        names = self.problem.space.names
        self.feasibility_note = _feasibility_note(self.floors)
        self.say(
            f"{self.tune.method} ({self.tune.style}, start: the rule on the {self.tune.plant} plant), "
            f"{len(names)} variables ({', '.join(names)}); model set: {self.ms_note}; {self.feasibility_note}"
        )

    def save(self) -> None:
        self.state["model_set"] = self.ms.as_dict([p.name for p in self.params])
        self.state["timing"] = dict(self.timing)
        write_json(self.state, self.out / "tune.json")

    # -- one evaluation -------------------------------------------------------------------
    def evaluate(self, x: np.ndarray, ms: ModelSet | None = None) -> dict:
        from firmware_model.lawspec import LawError

        from ..campaign.feasibility import infeasible_flights
        from ..campaign.tasks import Context

        ms = ms or self.ms
        t0 = time.perf_counter()
        try:
            docs = self.problem.documents(x)
        except (LawError, schema.CoefficientFileError, ValueError, np.linalg.LinAlgError) as e:
            return {"objective": float("inf"), "error": f"{type(e).__name__}: {e}"}
        t1 = time.perf_counter()
        ctrl = {a: schema.validate(d, f"tuned_{a}") for a, d in docs.items()}
        ctx = Context("tuned", self.fb, ctrl, self.reqs, float(self.af.loop_rate_hz))
        table = fly_model_set(ctx, ms)
        t2 = time.perf_counter()
        self.timing["synthesis_s"] += t1 - t0
        self.timing["flying_s"] += t2 - t1
        inf = infeasible_flights(self.floors, self.params, ms.V, self.scn, self.af)
        parts = objective_of(table, self.reqs, inf, self.tune.actuator_weight, self.windows)
        parts.pop("per_flight_violation")
        return parts

    # -- the loop -------------------------------------------------------------------------
    def run(self, max_outer: int | None = None) -> dict:
        t_start = time.perf_counter()
        self.prepare(max_outer)
        self.out.mkdir(parents=True, exist_ok=True)
        names = self.problem.space.names
        best_x = (
            np.array([self.state["iterations"][-1]["best"][n] for n in names])
            if self.state["iterations"]
            else self.problem.start()
        )
        while len(self.state["iterations"]) < self.max_outer and self.state["status"] == "running":
            k = len(self.state["iterations"])
            it = self.outer(k, best_x)
            best_x = np.array([it["best"][n] for n in names])
            self.state["iterations"].append(it)
            if not it["added"]:
                self.state["status"] = "converged"
            self.save()
        if self.state["status"] == "running":
            self.state["status"] = "max_outer"
        return self.finish(time.perf_counter() - t_start)

    def outer(self, k: int, x0: np.ndarray) -> dict:
        from scipy.optimize import minimize

        space = self.problem.space
        names = space.names
        budget = self.tune.evaluations
        t0 = time.perf_counter()
        count = [0]
        best: dict[str, Any] = {"objective": np.inf}

        def fx(x):
            parts = self.evaluate(x)
            count[0] += 1
            rec = {"outer": k, "evaluation": count[0], "x": dict(zip(names, map(float, x), strict=True)), **parts}
            self.state["evaluations"].append(rec)
            if parts["objective"] < best["objective"]:
                best.update(rec)
            el = time.perf_counter() - t0
            eta = el / count[0] * max(0, budget - count[0])
            self.say(
                f"outer {k + 1}/{self.max_outer} evaluation {count[0]}/{budget}: objective "
                f"{parts['objective']:.5g} (best {best['objective']:.5g}, constraint violation "
                f"{best.get('hard', float('nan')):.3g}) ETA {eta:.0f} s"
            )
            if count[0] % 5 == 0:
                self.save()
            return parts["objective"]

        def f(u):
            return fx(space.values(u))

        start_obj = fx(np.asarray(x0, float))  # the start exactly (the unit-box round trip may move its last bit)
        u0 = space.unit(x0)
        n = space.n
        simplex = np.vstack(
            [u0] + [np.clip(u0 + np.where(u0 + SIMPLEX_STEP <= 1, 1, -1) * SIMPLEX_STEP * e, 0, 1) for e in np.eye(n)]
        )
        if budget > 1:
            minimize(
                f,
                u0,
                method="Nelder-Mead",
                bounds=[(0.0, 1.0)] * n,
                options={"maxfev": budget - 1, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-9},
            )
        bx = np.array([best["x"][nm] for nm in names])
        self.say(
            f"outer {k + 1}: model set of {self.ms.n} flights: objective {start_obj:.5g} -> {best['objective']:.5g}"
        )
        camp = self.campaign(k, bx)
        added = self.grow(camp)
        return {
            "outer": k,
            "model_set_flights": self.ms.n - len(added),
            "start_objective": start_obj,
            "best_objective": best["objective"],
            "best_parts": {
                kk: best[kk] for kk in ("soft", "hard", "summary_peak_actuator", "passed_feasible", "flights")
            },
            "best": best["x"],
            "evaluations": count[0],
            "campaign": camp["summary"],
            "added": added,
            "seconds": time.perf_counter() - t0,
        }

    def campaign(self, k: int, x: np.ndarray, *, name: str = "tuned", d: Path | None = None) -> dict:
        """Fly outer iteration ``k``'s campaign (its flights: sampling seed = campaign seed + k) of
        the pair at ``x`` into ``d/campaign`` (default ``iterations/<k+1>``)."""
        from ..campaign.engine import Campaign

        d = d or self.out / "iterations" / f"{k + 1:02d}"
        files = self.write_pair(d, x)
        cdir = d / "campaign"
        if cdir.exists():
            shutil.rmtree(cdir)  # an iteration interrupted part-way: its campaign is flown again
        spec = dataclasses.replace(
            self.cspec,
            controllers={name: [str(files["pitch"].resolve()), str(files["roll"].resolve())]},
            flights=self.tune.flights,
            seed=int(self.cspec.seed) + k,
            search={**self.cspec.search, "enabled": self.tune.search and self.cspec.search["enabled"]},
            replay={"enabled": False},
            crosscheck={"enabled": False},
            figures={"enabled": False},
        )
        t0 = time.perf_counter()
        self.say(f"{name} pair, outer {k + 1}'s flights: campaign of {spec.flights} flights (+ vertices) -> {cdir}")
        camp = Campaign(spec, cdir, progress=self.progress, log=self.log)
        summary = camp.run()
        self.timing["campaign_s"] += time.perf_counter() - t0
        self.timing["flying_s"] += summary["timing"].get("sampling_s", 0.0)
        c = summary["controllers"][name]
        short = {
            "out": str(cdir),
            "files": {a: str(files[a]) for a in AXES},
            "flights": c["flights"],
            "passed": c["passed"],
            "pass_fraction": c["pass_fraction"],
            "pass_ci95": c["pass_ci95"],
            "feasible": c.get("feasible"),
            "requirements": {
                r: {
                    "pass_fraction": st["pass_fraction"],
                    "worst_sampled": st["worst_sampled"]["value"],
                    "worst_searched": (st.get("worst_searched") or {}).get("value"),
                    "unit": next((q.unit for q in self.reqs if q.name == r), ""),
                }
                for r, st in c["requirements"].items()
            },
        }
        self.say(
            f"{name} pair, outer {k + 1}'s flights: campaign: {c['passed']}/{c['flights']} pass every requirement "
            f"(95 % CI {c['pass_ci95'][0]:.4f}-{c['pass_ci95'][1]:.4f})"
            + (f"; feasible part {c['feasible']['passed']}/{c['feasible']['flights']}" if c.get("feasible") else "")
        )
        return {"summary": short, "camp": camp, "full": summary}

    def write_pair(self, d: Path, x: np.ndarray) -> dict[str, Path]:
        d.mkdir(parents=True, exist_ok=True)
        docs = self.problem.documents(x)
        files = {}
        for a, doc in docs.items():
            p = d / f"{a}.json"
            tmp = p.with_name(p.name + ".tmp")
            schema.dump(doc, tmp)
            os.replace(tmp, p)
            files[a] = p
        return files

    def grow(self, c: dict) -> list[dict]:
        """Add the campaign's worst failing feasible flights (sampled, then searched) to the model set."""
        from ..campaign.feasibility import infeasible_flights

        camp, summary = c["camp"], c["full"]
        names = [p.name for p in self.params]
        t = read_results(camp.out, "tuned")
        added: list[dict] = []
        if t is not None:
            tab = {col: t.column(col).to_numpy(zero_copy_only=False) for col in t.column_names}
            inf = {r: m[tab["flight"]] for r, m in camp.infeasible.items()}
            soft, ok = violations(tab, self.reqs, inf, self.windows)
            order = [i for i in np.argsort(-soft, kind="stable") if not ok[i]][: self.tune.added_per_iteration]
            for i in order:
                V = np.array([tab[n][i] for n in names], float)
                if self.ms.add(
                    V,
                    int(tab["seed"][i]),
                    f"campaign {len(self.state['iterations']) + 1} flight {int(tab['flight'][i])}",
                ):
                    added.append({"flight": int(tab["flight"][i]), "violation": float(soft[i])})
        for rname, st in summary["controllers"]["tuned"]["requirements"].items():
            ws = st.get("worst_searched")
            if not ws or ws.get("passed", True):
                continue
            V = np.array([ws["parameters"][n] for n in names], float)
            feas = infeasible_flights(self.floors, self.params, V[None, :], self.scn, self.af)
            if rname in feas and bool(feas[rname][0]):
                continue  # no controller can meet it there
            if self.ms.add(V, int(ws["seed"]), f"campaign {len(self.state['iterations']) + 1} searched {rname}"):
                added.append({"searched": rname, "relative": ws.get("relative")})
        self.say(f"model set: {len(added)} failing feasible flight(s) added -> {self.ms.n} flights")
        return added

    # -- the end --------------------------------------------------------------------------
    def finish(self, seconds: float) -> dict:
        from .report import convergence_figure

        names = self.problem.space.names
        last = self.state["iterations"][-1]
        bx = np.array([last["best"][n] for n in names])
        files = self.write_pair(self.out, bx)
        start_final = self.evaluate(self.problem.start())
        tuned_final = self.evaluate(bx)
        base = self.state.get("baseline")
        if base is None and self.tune.baseline:  # the start pair on the final campaign's flights
            k = len(self.state["iterations"]) - 1
            base = self.campaign(k, self.problem.start(), name="start", d=self.out / "baseline")["summary"]
            self.state["baseline"] = base
        self.state["final_model_set"] = {"flights": self.ms.n, "start": start_final, "tuned": tuned_final}
        self.save()
        fig = None
        try:
            fig = str(convergence_figure(self.state, self.out / "convergence.png"))
        except Exception as e:  # noqa: BLE001 - a figure never hides the result
            self.say(f"convergence figure not drawn ({type(e).__name__}: {e})")
        camp = last["campaign"]
        total = self.timing["total_s"] = self.timing.get("total_s", 0.0) + seconds  # every session of the run
        busy = self.timing["flying_s"] + self.timing["synthesis_s"]
        summary = {
            "schema": "fcsitl.tune.summary",
            "schema_version": 1,
            "method": self.tune.method,
            "style": self.tune.style,
            "plant": self.tune.plant,
            "files": {a: str(files[a]) for a in AXES},
            "gains": self.problem.gains(bx),
            "start_gains": self.problem.gains(self.problem.start()),
            "status": self.state["status"],
            "converged": self.state["status"] == "converged",
            "outer_iterations": len(self.state["iterations"]),
            "evaluations": len(self.state["evaluations"]),
            "model_set": {"flights": self.ms.n, "note": self.ms_note},
            "feasibility": self.feasibility_note,
            "objective": {
                "start": start_final["objective"],
                "tuned": tuned_final["objective"],
                "on": "final model set",
            },
            "final_campaign": camp["out"],
            "flights": camp["flights"],
            "passed": camp["passed"],
            "pass_fraction": camp["pass_fraction"],
            "pass_ci95": camp["pass_ci95"],
            "feasible": camp["feasible"],
            "verdict": _verdict(camp),
            "final_requirements": camp["requirements"],
            "baseline": base,
            "tune_json": str(self.out / "tune.json"),
            "figures": [fig] if fig else [],
            "timing": {**self.timing, "flying_or_synthesis_fraction": busy / total if total else None},
        }
        write_json(summary, self.out / "summary.json")
        return summary


def _verdict(camp: dict) -> str:
    part = camp.get("feasible") or {"pass_fraction": camp["pass_fraction"], "pass_ci95": camp["pass_ci95"]}
    lo = part["pass_ci95"][0]
    where = "the feasible part" if camp.get("feasible") else "all flights"
    ok = part["pass_fraction"] is not None and part["pass_fraction"] >= 0.99 and lo >= 0.985
    return (
        f"{'clears' if ok else 'does not clear'} the target (>= 99 % pass, 95 % CI lower end >= 98.5 %) on {where}: "
        f"{part['pass_fraction']:.4f} (CI lower end {lo:.4f})"
    )


def _feasibility_note(floors) -> str:
    bad = [f for f in floors if f.infeasible and f.rigorous]
    if not bad:
        return "no requirement is infeasible anywhere in the box: tuning targets every flight"
    what = sorted({f"{f.requirement} ({f.axis})" for f in bad})
    return f"tuning targets only the feasible part: no controller can meet {', '.join(what)} in part of the box"


__all__ = ["SCHEMA", "Tuner"]
