"""Reproduce the thesis: every method × axis, compared number by number (pure computation).

:func:`reproduce` returns rows and the per-controller results; :func:`markdown` renders the
comparison table that ``fcsitl reproduce`` writes to ``thesis-comparison.md``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import control as ct
import numpy as np

from firmware_model.axes import AXES

from .airframe import Airframe, load_airframe
from .analysis.summary import analyze_controller
from .design.methods import THESIS_METHODS as METHODS
from .design.pipeline import design
from .thesis import CONTROLLERS, REFERENCE
from .workers import PriorityPool

#: explanations of differences we found and can show evidence for
NOTES = {
    "wp_weight": (
        "The thesis text (3.6.2) prints Wp(pitch) with denominator s²+2.55s+0.01 and Wp(roll) = "
        "0.95(s²+7s+27)/(s²+3s+0.01), but its printed matrices Ppitch/Proll (3.7.1/3.7.2) are the balanced "
        "realizations of 0.95(s²+6.5s+30)/(s²+2.5s+0.01) and 0.95(s²+6.8s+30)/(s²+2.55s+0.01); only these "
        "reproduce Kpitch/Kroll (to 0.02 %) and the NP peaks. The airframe ships the weights the thesis computed with."
    ),
    "w1_gain": (
        "The thesis text (4.5.1) prints W1(pitch) = 9(0.8s+7)/(s+0.03), but Kfinal_pitch (4.6.2) = "
        "−(8s+70)/(s+0.03)·Kpitch_lsdp, i.e. gain 10; gain 10 gives emax 0.38435 exactly, gain 9 gives 0.38612."
    ),
    "gamma": (
        "Table 3's last printed γ (1.018) is not the controller's γ: MATLAB's bisection from γ=10 towards the lower "
        "bound 1 with tolerance 1e-3 continues to γ = 1 + 9/2¹⁴ = 1.000549, and the central controller there "
        "reproduces Kpitch and Kroll (3.9.2) coefficient by coefficient."
    ),
    "kpitch_typo": (
        "Kpitch's s² numerator coefficient is printed 2020; ours is 2.020e4: a dropped digit (every other "
        "coefficient agrees to < 0.05 %, and 2.020e4 is what the printed γ iteration's controller has)."
    ),
    "klsdp_roll_typo": (
        "Kroll_lsdp (4.6.1) prints −1543 s; the product with W1 that the thesis prints as Kfinal_roll requires "
        "−1.543e4 s (10·x + 65·645 = 1.962e5), which is also what we compute."
    ),
    "hinf_family": (
        "The thesis says all perturbed plants (wn ±30 %, ζ ±25 %) stay stable with the H∞ controller (fig. 32). "
        "For pitch, wn −30 % with ζ −25 % is unstable with the thesis's own controller (closed-loop pole "
        "0.26 ± 7.95j rad/s): wn −30 % means m = 1/wn² +104 %, far outside the ±30 % box the µ analysis covers."
    ),
    "grid_rs": (
        "Real µ peaks in cusps. For the H∞ pitch loop the exact RS µ is 0.745 at 9.0418 rad/s but below the "
        "thesis's 0.6586 outside 8.72…9.13 rad/s, so a frequency grid that misses this 0.4 rad/s window reads "
        "anything from 0.58 to 0.74 (tests/test_mu_analysis.py); RP is affected the same way, less. We report "
        "the refined peak; the destabilizing δ is verified by the closed-loop poles (a pole on jω at the peak "
        "frequency; 0.999·δ stable, 1.001·δ unstable), so the thesis's RS margins are optimistic."
    ),
    "lsdp_rs": (
        "Our LSDP loops' exact RS µ peaks above 100 rad/s (pitch 0.340 at 131 rad/s, roll 0.334 at 201 rad/s); "
        "on a 0.1…100 rad/s grid the same curves read 0.142 / 0.106. Neither reproduces the thesis's 0.2201 / "
        "0.1509, although our LSDP controllers equal its printed Kfinal: its LSDP µ numbers cannot be matched "
        "from what it prints."
    ),
    "mu_synthesis": (
        "D-K (complex µ in the D step, like dkit) followed by a µ-K polish. Pitch iteration 1 matches Table 7 "
        "(γ 61.48 vs 61.819, µ 12.69 vs 12.638); roll's first γ is 83.9 vs Table 8's 64.57, and our Riccati test "
        "confirms that no controller reaches 64.57 on the printed Proll, so the thesis's roll D-K ran on another plant. "
        "D-K alone (`--no-polish`, 8 iterations) stalls at RP µ about 1.01 (pitch) / 0.99-1.00 (roll): its complex-µ "
        "curve is flat, while with real δ there is slack around the plant resonance that D-K cannot see. The polish "
        "(reduce the best D-K controller to 6 states, optimize its coefficients on the real-parameter RP level sampled "
        "at the 27 points of {−1,0,1}³, keep it only if the refined mixed-µ upper bound improves) trades that slack for "
        "low-frequency gain: RP µ below 1 at order 6 (the table's rows), upper = lower bound. These controllers come "
        "from the command's quick profile (3 D-K iterations, then the polish: the iterations below); `--thorough` "
        "runs 8 iterations and a longer polish, within ±0.01 of the same RP µ. Our controllers are of order 6, not 22 "
        "(docs/mu.md §6, §8)."
    ),
    "di_disturbance": (
        "The thesis shows no disturbance test for DI. The inversion cancels the plant's stiffness exactly, which "
        "leaves a closed-loop pole at s = 0; a constant disturbance on the measured rate is integrated by it, and "
        "the attitude drifts at a constant rate instead of recovering (20 s simulation). DI's nominal and robust "
        "performance in the sense of ‖[Wp S; Wu K S]‖ are therefore unbounded; only its robust stability (the "
        "perturbation channels do not excite that pole) is reported."
    ),
    "lsdp_np": (
        "The LSDP loop is judged in the thesis against W1, not Wp; W1 has no integrator, so |Wp S| is large at "
        "low frequency (Wp(0) = 2850) and ‖[Wp S; Wu K S]‖∞ > 1 for LSDP."
    ),
}


def _rel(ours, ref):
    if ours is None or ref is None:
        return None
    if isinstance(ours, float) and math.isinf(ours):
        return math.inf
    return abs(ours - ref) / abs(ref) if ref else abs(ours)


def coefficient_errors(K: ct.StateSpace, num_ref, den_ref) -> list[dict]:
    """Compare a SISO controller's monic transfer-function coefficients with printed ones."""
    tf = ct.tf(ct.ss(K))
    num = np.asarray(tf.num[0][0], float)
    den = np.asarray(tf.den[0][0], float)
    num, den = num / den[0], den / den[0]
    rows = []
    for kind, ours, ref in (("num", num, num_ref), ("den", den, den_ref)):
        ours = ours[-len(ref) :] if len(ours) >= len(ref) else np.r_[np.zeros(len(ref) - len(ours)), ours]
        for i, (o, r) in enumerate(zip(ours, ref, strict=True)):
            power = len(ref) - 1 - i
            rows.append(
                {"coef": f"{kind} s^{power}", "thesis": float(r), "ours": float(o), "rel_err": _rel(float(o), float(r))}
            )
    return rows


def comparison_row(method, axis, quantity, ours, *, ref_key=None, tol=None, note=None, thesis=None, source=None):
    ref = REFERENCE.get((method, ref_key or quantity))
    if thesis is None and ref:
        thesis = ref.get(axis)
        source = source or ref.get("source")
        tol = tol if tol is not None else ref.get("rtol")
    rel = _rel(ours, thesis) if isinstance(ours, (int, float)) and isinstance(thesis, (int, float)) else None
    if ref and ref.get("bound") == "max" and isinstance(ours, (int, float)):
        status = "match" if ours <= thesis else "differs"
        tol = "≤ thesis"
    elif tol is None or rel is None:
        status = "reported"
    else:
        status = "match" if rel <= tol else "differs"
    return {
        "method": method,
        "axis": axis,
        "quantity": quantity,
        "thesis": thesis,
        "ours": ours,
        "rel_diff": rel,
        "tolerance": tol,
        "status": status,
        "source": source,
        "note": note,
    }


def plain_arrays(obj):
    """``obj`` with every numpy array subclass (python-control's labelled signals) as a plain
    ``ndarray``, through dicts, lists and tuples: the form results cross process boundaries in."""
    if isinstance(obj, dict):
        return {k: plain_arrays(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [plain_arrays(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(plain_arrays(v) for v in obj)
    if isinstance(obj, np.ndarray) and type(obj) is not np.ndarray:
        return np.asarray(obj)
    return obj


#: priority of one method × axis job (design + analysis) in the pool: the longest first
#: (µ-synthesis is one to two orders of magnitude longer than the rest), every job before the
#: coupled pair analyses and the figures (:data:`PAIR_PRIORITY`, :data:`PLOT_PRIORITY`)
JOB_PRIORITY = {"mu": 100.0, "hinf": 3.0, "lsdp": 3.0, "di": 2.0}


def _design_and_analyze(method: str, axis: str, af: Airframe, robust: bool):
    """One method × axis: design and analysis (the unit of work :func:`reproduce` distributes).

    Returns ``(outcome, analysis, None, seconds)``, or ``(None, None, reason, seconds)`` when
    the optional µ method is not available; ``seconds`` = ``{"design": ..., "analysis": ...}``
    [s, wall, in the process that ran the job]. The outcome's controller travels as its
    ``(A, B, C, D)`` matrices (python-control systems do not pickle).
    """
    t0 = time.perf_counter()
    try:
        out = design(method, axis, airframe=af, progress=None)
    except Exception as e:  # a missing optional method is reported, not fatal
        if method == "mu":
            return None, None, str(e), {"design": time.perf_counter() - t0}
        raise
    t1 = time.perf_counter()
    res = plain_arrays(analyze_controller(af.axis(axis), out.K, method, robust=robust))
    K = ct.ss(out.K)
    seconds = {"design": t1 - t0, "analysis": time.perf_counter() - t1}
    return dataclasses.replace(out, K=tuple(np.asarray(X, float) for X in (K.A, K.B, K.C, K.D))), res, None, seconds


def _pair_analysis(af: Airframe, docs: list[dict]):
    """One method's pair on the coupled rotor plant (the unit :func:`reproduce` distributes):
    ``(result, seconds)``; the same call as :func:`fcsitl.analysis.coupled.method_comparison`'s."""
    from firmware_model import coeffs as schema

    from .analysis.coupled import analyze_pair

    t0 = time.perf_counter()
    res = plain_arrays(analyze_pair(af, [schema.validate(d) for d in docs], mu=False, steps=True))
    return res, time.perf_counter() - t0


#: task priorities in the shared pool (higher first among the ready ones): the numbers before
#: the figures, and a pair's coupled analysis (which a figure waits for) before any figure
PAIR_PRIORITY = 1.0
PLOT_PRIORITY = 0.5
PAIR_PLOT_PRIORITY = 0.4


def reproduce(
    airframe: Airframe | str | None = None,
    methods=METHODS,
    *,
    robust: bool = True,
    progress: Callable[[str], None] | None = None,
    jobs: int = 1,
    pool: PriorityPool | None = None,
    on_controller: Callable[[str, str, dict, dict], None] | None = None,
    on_pair: Callable[[str, dict], None] | None = None,
) -> dict:
    """Design and analyze every method × axis; return ``{"rows": [...], "results": {...}}``.

    Parameters
    ----------
    airframe : Airframe or str, optional
    methods : sequence of str
    robust : bool
        Include the µ analysis (RS, RP).
    progress : callable, optional
        Called with one line per finished step.
    jobs : int
        Worker processes when no ``pool`` is given: the method × axis jobs are independent and
        deterministic, so the result is the same for any ``jobs``; the longest (µ-synthesis)
        start first, and each method's coupled-rotor pair analysis starts as soon as both its
        axes are designed. 1: in this process.
    pool : PriorityPool, optional
        Run the jobs there instead (the caller's pool, shared with the tasks ``on_controller``
        and ``on_pair`` submit, e.g. the figures, at a lower priority); not shut down here.
    on_controller : callable(method, axis, document, analysis), optional
        Called in this process as soon as one controller's design and analysis are done.
    on_pair : callable(method, result), optional
        Called in this process as soon as one method's coupled-rotor pair analysis is done.

    Returns
    -------
    dict
        ``rows``, ``results``, ``airframe``, ``notes``, ``coupled`` (the methods with both
        axes) and ``timing``: per job ``design_s`` and ``analysis_s`` (in its process) and
        ``done_s`` (since the start), per pair ``analysis_s`` and ``done_s``, and ``total_s``
        [s, wall].
    """
    af = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
    say = progress or (lambda s: None)
    tasks = [(method, axis) for method in methods for axis in AXES]
    t_start = time.perf_counter()
    own = pool is None
    workers = pool if pool is not None else PriorityPool(min(jobs, len(tasks)))
    inline = workers.workers <= 1
    done: dict = {}
    pairs: dict = {}
    timing: dict = {"jobs": {}, "pairs": {}}
    pending: dict = {}
    try:
        for m, a in tasks:
            if inline:
                say(f"[{m} {a}] design and analysis")
            f = workers.submit(JOB_PRIORITY.get(m, 2.0), _design_and_analyze, m, a, af, robust)
            pending[f] = ("job", m, a)
        while pending:
            for f in sorted(workers.wait(pending), key=lambda f: pending[f][1:]):
                kind, m, a = pending.pop(f)
                now = time.perf_counter() - t_start
                if kind == "pair":
                    pairs[m], seconds = f.result()
                    timing["pairs"][m] = {"analysis_s": seconds, "done_s": now}
                    if on_pair is not None:
                        on_pair(m, pairs[m])
                    continue
                out, res, reason, seconds = f.result()
                done[m, a] = (out, res, reason)
                timing["jobs"][f"{m} {a}"] = {**{f"{k}_s": v for k, v in seconds.items()}, "done_s": now}
                if not inline:
                    say(f"[{m} {a}] design and analysis done")
                if out is not None and on_controller is not None:
                    on_controller(m, a, out.doc, res)
                both = [done.get((m, x)) for x in AXES]
                if all(b is not None and b[0] is not None for b in both):
                    say(f"[{m} pair] coupled rotor plant: margins and limits")
                    docs = [b[0].doc for b in both if b is not None]
                    pending[workers.submit(PAIR_PRIORITY, _pair_analysis, af, docs)] = ("pair", m, "")
    finally:
        if own:
            workers.shutdown(cancel=bool(pending))
    rows: list[dict] = []
    results: dict = {}
    for method, axis in tasks:
        out, res, reason = done[method, axis]
        if out is None:
            rows.append(comparison_row(method, axis, "design", None, note=f"not run: {reason}"))
            continue
        out = dataclasses.replace(out, K=ct.ss(*out.K)) if isinstance(out.K, tuple) else out
        results[(method, axis)] = {"outcome": out, "analysis": res}
        rows.extend(_rows_for(method, axis, out, res))
    rep = {"rows": rows, "results": results, "airframe": af.name, "notes": NOTES}
    # beyond the design model: each pair on the coupled rotor plant (docs/plant.md), in methods order
    if pairs:
        rep["coupled"] = {m: pairs[m] for m in methods if m in pairs}
    timing["total_s"] = time.perf_counter() - t_start
    rep["timing"] = timing
    return rep


def _rows_for(method, axis, out, res) -> list[dict]:
    """The comparison rows of one method x axis: its design figures, its controller's coefficients
    against the thesis's, the robust rows, then the step rows (attitude steps for DI)."""
    rows = _design_rows(method, axis, out.figures, res)
    if (method, axis) in CONTROLLERS:
        rows.append(_coefficient_row(method, axis, out))
    rows += _robust_rows(method, axis, out.figures, res)
    rows += _di_rows(method, axis, res) if res["kind"] == "di" else _step_rows(method, axis, res)
    return rows


def _design_rows(method, axis, f, res) -> list[dict]:
    """H-infinity's γ and NP peak, LSDP's emax and NP peak (``f``: the design's figures)."""
    rows: list[dict] = []
    if method == "hinf":
        rows.append(
            comparison_row(
                method,
                axis,
                "gamma (controller)",
                f["gamma"],
                thesis=REFERENCE[("hinf", "gamma_last_printed")][axis],
                source="Table 3",
                note="gamma",
            )
        )
        rows.append(comparison_row(method, axis, "gamma optimal", f["gamma_opt"], note="not printed in the thesis"))
        rows.append(comparison_row(method, axis, "NP peak", res["np_peak"]["peak"], ref_key="np_peak"))
    if method == "lsdp":
        rows.append(
            comparison_row(method, axis, "emax", f["emax"], ref_key="emax", note="w1_gain" if axis == "pitch" else None)
        )
        rows.append(comparison_row(method, axis, "NP peak (Wp, Wu)", res["np_peak"]["peak"], note="lsdp_np"))
    return rows


def _coefficient_row(method, axis, out) -> dict:
    """The controller's coefficients against the thesis's printed ones (largest relative error)."""
    num, den, src = CONTROLLERS[(method, axis)]
    errs = coefficient_errors(out.K, num, den)
    typo = None
    if (method, axis) == ("hinf", "pitch"):
        typo = "num s^2"
    worst = max((e for e in errs if e["coef"] != typo), key=lambda e: e["rel_err"])
    row = comparison_row(
        method,
        axis,
        f"controller coefficients ({src}), max rel. error",
        worst["rel_err"],
        thesis=0.0,
        tol=None,
        note="kpitch_typo" if typo else ("klsdp_roll_typo" if (method, axis) == ("lsdp", "roll") else None),
    )
    row["status"] = "match" if worst["rel_err"] <= 0.05 else "differs"
    row["tolerance"] = 0.05
    row["detail"] = errs
    return row


def _robust_rows(method, axis, f, res) -> list[dict]:
    """RS µ (with its margin), RP µ, and for µ-synthesis the order and whether RP is achieved."""
    rows: list[dict] = []
    if "rs" in res:
        rs = res["rs"]
        key = {"hinf": "grid_rs", "lsdp": "lsdp_rs", "mu": "mu_synthesis"}.get(method)
        rows.append(comparison_row(method, axis, "RS µ peak", rs.get("upper"), ref_key="rs_mu", note=key))
        rows[-1]["evidence"] = _rs_evidence(rs)
        if "margin" in rs:
            rows.append(
                comparison_row(
                    method,
                    axis,
                    "RS margin (robstab) = 1/µ",
                    rs["margin"],
                    note="the scaling of the δ box at which the loop first goes unstable",
                )
            )
    if "rp" in res:
        rp = res["rp"]
        ev = (
            f"bounds [{_fmt(rp.get('lower'))}, {_fmt(rp.get('upper'))}] at {_fmt(rp.get('peak_frequency_rad_s'))} rad/s "
            f"(peak refined to 1e-5 in ω; gap {_fmt(rp.get('gap'))})"
        )
        key = {"hinf": "grid_rs", "mu": "mu_synthesis"}.get(method)
        rows.append(comparison_row(method, axis, "RP µ peak", rp.get("upper"), ref_key="rp_mu", note=key))
        rows[-1]["evidence"] = ev
    if method == "mu":
        rows.append(comparison_row(method, axis, "controller order", f.get("order"), ref_key="order"))
        if "rp" in res:
            ok = bool(res["rp"]["upper"] < 1.0)
            rows.append(
                comparison_row(
                    method,
                    axis,
                    "robust performance achieved (RP µ upper bound < 1)",
                    ok,
                    thesis=True,
                    note=None if ok else "mu_synthesis",
                )
            )
            rows[-1]["status"] = "match" if ok else "differs"
    return rows


def _di_rows(method, axis, res) -> list[dict]:
    """Dynamic inversion: attitude step, the perturbed plant, the disturbance drift."""
    rows: list[dict] = []
    rows.append(
        comparison_row(
            method, axis, "attitude settling (2 %) [s]", res["step"]["settling_time_s"], ref_key="settling_time_s"
        )
    )
    rows.append(
        comparison_row(method, axis, "attitude overshoot [%]", res["step"]["overshoot_pct"], ref_key="overshoot_pct")
    )
    p = res["perturbed"]
    rows.append(
        comparison_row(
            method,
            axis,
            f"overshoot with wn {p['wn_pct']:+.0f} %, ζ {p['zeta_pct']:+.0f} % [%]",
            p["attitude"]["overshoot_pct"],
            note="degradation (figs 8/9)",
        )
    )
    rows.append(
        comparison_row(
            method,
            axis,
            "rate tracking error, perturbed [rad/s per rad]",
            p["rate_tracking_error_max"],
            note="nominal: < 1e-9",
        )
    )
    dd = res["disturbance_drift"]
    rows.append(
        comparison_row(
            method,
            axis,
            "0.1 rate-disturbance step: attitude drift [rad/s]",
            dd["attitude_drift_rad_s"],
            note="di_disturbance",
        )
    )
    return rows


def _step_rows(method, axis, res) -> list[dict]:
    """Rate steps, nominal and over the perturbed family, and the disturbance recovery."""
    rows: list[dict] = []
    rows.append(comparison_row(method, axis, "step overshoot, nominal [%]", res["step"]["overshoot_pct"]))
    rows.append(comparison_row(method, axis, "step settling (2 %), nominal [s]", res["step"]["settling_time_s"]))
    fam = res["family"]
    rows.append(
        comparison_row(
            method, axis, "step overshoot, worst of family [%]", fam["worst_overshoot_pct"], ref_key="overshoot_pct"
        )
    )
    rows.append(
        comparison_row(
            method,
            axis,
            "step settling, worst of family [s]",
            fam["worst_settling_time_s"],
            ref_key="settling_time_s",
        )
    )
    rows.append(
        comparison_row(
            method,
            axis,
            "family all stable",
            fam["all_stable"],
            thesis=True,
            note="hinf_family" if (method, axis) == ("hinf", "pitch") else None,
        )
    )
    rows[-1]["status"] = "match" if fam["all_stable"] else "differs"
    rows.append(
        comparison_row(
            method,
            axis,
            "0.1 disturbance recovery (2 %) [s]",
            res["disturbance"]["recovery_time_s"],
            thesis=1.0 if method == "hinf" else None,
            source="3.10.3 (within 1 s)" if method == "hinf" else None,
        )
    )
    return rows


def _rs_evidence(rs: dict) -> str:
    pc = rs.get("poles_check") or rs.get("plant_poles_check") or {}
    wd = rs.get("worst_delta")
    delta = "[" + ", ".join(f"{d:+.4f}" for d in wd) + "]" if wd else "—"
    pole = pc.get("pole")
    pole_s = f"; closed-loop pole {pole[0]:+.1e} {pole[1]:+.4f}j rad/s" if pole else ""
    return f"exact real µ at {_fmt(rs.get('peak_frequency_rad_s'))} rad/s; destabilizing (δm, δc, δk) = {delta}{pole_s}"


def _fmt(x):
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if math.isinf(x):
            return "∞"
        return f"{x:.5g}"
    return str(x)


def markdown(rep: dict, command: str = "fcsitl reproduce") -> str:
    lines = [
        "# Thesis comparison",
        "",
        f"Written by `{command}` (airframe `{rep['airframe']}`). Thesis values as printed; 'ours' computed now;",
        "'rel. diff' = |ours − thesis| / |thesis|; status 'match' within the tolerance, 'differs' outside it (each",
        "difference is explained in the notes), 'reported' where the thesis gives a number without a tolerance we can hold.",
        "",
        "| method | axis | quantity | thesis | ours | rel. diff | tol. | status | source | note |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rep["rows"]:
        note = r.get("note")
        note_ref = f"[{note}](#{note})" if note in rep["notes"] else (note or "")
        if r.get("evidence"):
            note_ref = f"{note_ref} {r['evidence']}".strip()
        lines.append(
            f"| {r['method']} | {r['axis']} | {r['quantity']} | {_fmt(r['thesis'])} | {_fmt(r['ours'])} | "
            f"{_fmt(r['rel_diff'])} | {_fmt(r['tolerance'])} | {r['status']} | {r.get('source') or ''} | {note_ref} |"
        )
    lines += ["", "## Notes", ""]
    for k, v in rep["notes"].items():
        lines += [f"### {k}", "", v, ""]
    mu = {k: v for k, v in rep["results"].items() if k[0] == "mu"}
    if mu:
        from .design.musyn import format_iterations

        lines += ["## µ-synthesis iterations (thesis Tables 7/8)", ""]
        thesis_tables = {
            "pitch": "order 4, 6, 22, 22; D-scale order 0, 2, 18, 18; γ 61.819, 1.845, 1.144, 0.987; peak µ 12.638, 1.647, 1.143, 0.975",
            "roll": "order 4, 6, 22, 22; D-scale order 0, 2, 18, 18; γ 64.57, 1.798, 1.1388, 0.925; peak µ 13.34, 1.567, 1.079, 0.966",
        }
        for (_, axis), r in mu.items():
            its = r["outcome"].details.get("iterations", [])
            lines += [
                f"### {axis}",
                "",
                "```",
                format_iterations(its),
                "```",
                "",
                f"Thesis: {thesis_tables[axis]}.",
                "",
            ]
    detail = [r for r in rep["rows"] if r.get("detail")]
    if detail:
        lines += ["## Controller coefficients", ""]
        for r in detail:
            lines += [
                f"### {r['method']} {r['axis']}",
                "",
                "| coefficient | thesis | ours | rel. error |",
                "|---|---|---|---|",
            ]
            for e in r["detail"]:
                lines.append(f"| {e['coef']} | {e['thesis']:.6g} | {e['ours']:.6g} | {e['rel_err']:.2e} |")
            lines.append("")
    if rep.get("coupled"):
        from .analysis.coupled import comparison_markdown

        lines += ["", comparison_markdown(rep["coupled"], rep.get("coupled_figures"))]
    return "\n".join(lines) + "\n"
