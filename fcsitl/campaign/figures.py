"""The campaign's PNG figures (degrees and percent at this user edge).

* ``hist_<requirement>.png``: per requirement, the distribution of its value for each pair with
  the bound drawn;
* ``scatter_<pair>.png``: per requirement, pass/fail over the two most influential parameters
  (largest absolute Spearman rank correlation with the requirement's value);
* ``sensitivity_<pair>.png``: the ranked summary: per requirement, a tornado of each parameter's
  Spearman rank correlation with the requirement's value; behind it
  ``sensitivity_<pair>_<requirement>.png``: the value against its four most influential
  parameters, with the bound;

(scatter panels draw a bounded sample: every ``stride``-th flight and failing flights, at most
:data:`SCATTER_POINTS` per panel; histograms count every flight);
* ``worst_<pair>.png``: the worst flight of each requirement as flown in its SITL replay (body
  rate, reference, actuator command).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from firmware_model.axes import AXES

from .. import figures as fs

DEG = 180.0 / math.pi
_DISPLAY = {"rad/s": ("deg/s", DEG), "rad": ("deg", DEG)}


SCATTER_POINTS = 6000  #: points per scatter panel at most: every failure (up to half), then passes


def scatter_subset(ok: np.ndarray, rng: np.random.Generator, cap: int = SCATTER_POINTS) -> np.ndarray:
    """Indices to draw: all flights when few, else every failing flight (up to cap/2) and passes."""
    n = ok.size
    if n <= cap:
        return np.arange(n)
    fail, good = np.flatnonzero(~ok), np.flatnonzero(ok)
    f = fail if fail.size <= cap // 2 else rng.choice(fail, cap // 2, replace=False)
    g = rng.choice(good, min(good.size, cap - f.size), replace=False)
    return np.sort(np.concatenate([f, g]))


def _rank_correlations(tab: dict, params, key: str) -> list[tuple[float, str]]:
    """Signed Spearman rank correlation of each parameter with ``tab[key]`` over its finite values
    (0 where it is undefined: fewer than 3 finite values, or a constant parameter or value)."""
    from scipy.stats import spearmanr

    y = tab[key]
    good = np.isfinite(y)
    out = []
    for p in params:
        x = tab[p.name]
        if good.sum() < 3 or np.ptp(x[good]) == 0 or np.ptp(y[good]) == 0:
            out.append((0.0, p.name))
            continue
        r = spearmanr(x[good], y[good]).statistic
        out.append((float(r) if np.isfinite(r) else 0.0, p.name))
    return out


def ranked_influence(tab: dict, params, key: str) -> list[tuple[float, str]]:
    """(|Spearman rho|, parameter) largest first (see :func:`_rank_correlations`)."""
    return sorted(((abs(r), n) for r, n in _rank_correlations(tab, params, key)), reverse=True)


def _unit(r) -> str:
    return r.unit or "-"


def _never_word(r) -> str:
    """What a flight without a finite value did: 'never' settles or recovers; else 'not finite'."""
    return "never" if r.metric in ("settling_time_s", "recovery_s") else "not finite"


def _bounds_of(r) -> dict[float, list[str]]:
    """The requirement's distinct bounds -> the axes each applies to."""
    out: dict[float, list[str]] = {}
    for a in AXES:
        if r.name == "stability" or a in r.bounds:
            out.setdefault(r.bound(a), []).append(a)
    return out


def _draw_bounds(a, r, *, vertical: bool) -> None:
    bs = _bounds_of(r)
    for b, axes in bs.items():
        who = "" if len(bs) == 1 else f" ({', '.join(axes)})"
        label = fs.bound_label(r.name, f"{b:g} {r.unit}".rstrip(), "bound") + who
        (fs.vline(a, b, "bound", label) if vertical else fs.hline(a, b, "bound", label))


def _degenerate(edges, counts) -> float | None:
    """The one value every finite flight had, when the histogram is the report's widened
    single-value range (report.scan_results: lo - 0.5 .. hi + 0.5 when lo == hi), else None."""
    nz = np.flatnonzero(counts)
    if nz.size == 1 and abs((edges[-1] - edges[0]) - 1.0) < 1e-12 and nz[0] in (len(counts) // 2 - 1, len(counts) // 2):
        return float(edges[0] + 0.5)
    return None


def _histogram_figure(camp, tables: dict, summary: dict, r, title: str):
    """One requirement's histograms, a row per pair, with a 'never' (not finite) bar beside."""
    plt = fs.pyplot()
    names = list(tables)
    nonfinite_any = any(tables[n][1][r.name][2] for n in names)
    ratios = [6, 1] if nonfinite_any else [1]
    fig, axs = plt.subplots(
        len(names),
        len(ratios),
        figsize=(9, 2.3 * len(names) + 1.3),
        squeeze=False,
        gridspec_kw={"width_ratios": ratios},
        sharey="row",
    )
    word = _never_word(r)
    for i, name in enumerate(names):
        a = axs[i, 0]
        edges, counts, nonfinite = tables[name][1][r.name]
        st = summary["controllers"][name]["requirements"].get(r.name, {})
        n = st.get("flights", int(np.sum(counts)) + nonfinite)
        ci = st.get("pass_ci95", [0, 0])
        value = _degenerate(edges, counts)
        if int(np.sum(counts)) == 0:
            a.set_xlim(0, 1)
            what = f"all {nonfinite} flights: {word}" if nonfinite else "no flight measured this requirement"
            fs.note(a, f"no finite {r.name}: {what}")
        elif value is not None:
            fs.note(a, f"every one of the {int(np.sum(counts))} finite flights: {value:g} {r.unit}", where="top")
            a.bar(
                [value],
                [int(np.sum(counts))],
                width=0.0,
                edgecolor=fs.COLORS["response"],
                lw=6,
                color=fs.COLORS["response"],
                label="flights",
            )
            lo, hi = min(value, *_bounds_of(r)), max(value, *_bounds_of(r))
            pad = 0.25 * (hi - lo) if hi > lo else 0.5
            a.set_xlim(lo - pad, hi + pad)
        else:
            a.stairs(counts, edges, fill=True, color=fs.COLORS["response"], alpha=0.8, label="flights")
        _draw_bounds(a, r, vertical=True)
        extra = f", {nonfinite} {word}" if nonfinite else ""
        a.set_title(
            f"{name}: {st.get('passed', 0)}/{n} pass (95 % CI {100 * ci[0]:.2f}-{100 * ci[1]:.2f} %){extra}", loc="left"
        )
        a.set_ylabel("flights [count]")
        a.set_xlabel(f"{r.name} [{_unit(r)}]")
        fs.legend(a, loc="upper right")
        if nonfinite_any:
            b = axs[i, 1]
            b.bar([0], [nonfinite], color=fs.COLORS["never"], width=0.6)
            b.set_xticks([0], [word])
            b.set_xlim(-0.6, 0.6)
            b.set_xlabel("flights [count]")
            b.set_title(f"{nonfinite}", fontsize=fs.RC["legend.fontsize"])
            b.tick_params(labelleft=False)
            b.grid(False, axis="x")
    fs.suptitle(fig, f"{r.name} [{_unit(r)}] over the envelope: {title}")
    return fig


def _scatter_figure(camp, tab: dict, reqs, rng, name: str, title: str):
    """Pass/fail over the two most influential parameters, a panel per requirement."""
    plt = fs.pyplot()
    cols = min(3, len(reqs))
    rows = math.ceil(len(reqs) / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.9 * rows + 0.9), squeeze=False)
    units = {p.name: p.unit or "-" for p in camp.params}
    for a, r in zip(axs.ravel(), reqs, strict=False):
        key = f"req.{r.name}.value"
        inf = ranked_influence(tab, camp.params, key)
        ok_all = tab[f"req.{r.name}.passed"]
        verdict = f"{int(ok_all.sum())}/{ok_all.size} pass"
        if inf[0][0] == 0.0:  # no parameter ranks the value: the axes would be an arbitrary choice
            a.set_title(f"{r.name}: {verdict}")
            a.set_xlabel("parameter [-]")
            a.set_ylabel("parameter [-]")
            a.set_xticks([])
            a.set_yticks([])
            fin = tab[key][np.isfinite(tab[key])]
            why = (
                f"every finite value is {fin[0]:g} {r.unit}"
                if fin.size and np.ptp(fin) == 0
                else "too few finite values"
            )
            fs.note(a, f"no parameter correlates with {r.name} (|ρ| = 0: {why}); nothing to rank")
            continue
        px = inf[0][1]
        py = inf[1][1] if len(inf) > 1 and inf[1][0] > 0 else None
        sel = scatter_subset(ok_all, rng)
        ok = ok_all[sel]
        x = tab[px][sel]
        y = (tab[py] if py else tab[key])[sel]
        a.scatter(x[ok], y[ok], s=3, c=fs.COLORS["pass"], label="pass", alpha=0.5)
        a.scatter(x[~ok], y[~ok], s=5, c=fs.COLORS["fail"], label="fail", alpha=0.8)
        a.set_xlabel(f"{px} [{units[px]}] (|ρ| {inf[0][0]:.2f})")
        a.set_ylabel(f"{py} [{units[py]}] (|ρ| {inf[1][0]:.2f})" if py else f"{r.name} [{_unit(r)}]")
        shown = "" if sel.size == ok_all.size else f" ({sel.size} drawn)"
        a.set_title(f"{r.name}: {verdict}{shown}")
    for a in axs.ravel()[len(reqs) :]:
        a.axis("off")
    handles = [
        plt.Line2D([], [], ls="", marker="o", color=fs.COLORS["pass"], label="pass"),
        plt.Line2D([], [], ls="", marker="o", color=fs.COLORS["fail"], label="fail"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=2, frameon=False)
    fs.suptitle(fig, f"{name}: pass/fail over the two parameters with the largest |Spearman ρ| - {title}")
    return fig


def _tornado_figure(camp, tab: dict, reqs, name: str, title: str):
    """Rank correlation of every requirement with every parameter, ranked (a tornado per requirement)."""
    plt = fs.pyplot()
    cols = min(3, len(reqs))
    rows = math.ceil(len(reqs) / cols)
    P = len(camp.params)
    fig, axs = plt.subplots(rows, cols, figsize=(4.8 * cols, (0.28 * P + 1.3) * rows + 0.8), squeeze=False)
    for a, r in zip(axs.ravel(), reqs, strict=False):
        rho = sorted(_rank_correlations(tab, camp.params, f"req.{r.name}.value"), key=lambda t: abs(t[0]))
        vals = [v for v, _ in rho]
        a.barh(range(P), vals, color=[fs.COLORS["fail"] if v > 0 else fs.COLORS["response"] for v in vals])
        a.set_yticks(range(P), [n for _, n in rho])
        a.set_xlim(-1, 1)
        a.axvline(0, color="k", lw=0.8)
        a.set_xlabel("Spearman ρ with the value [-]")
        a.set_ylabel("parameter [name]")
        a.set_title(f"{r.name}")
        if max(abs(v) for v in vals) == 0.0:
            fs.note(a, f"|ρ| = 0 for every parameter: {r.name} does not vary with them")
    for a in axs.ravel()[len(reqs) :]:
        a.axis("off")
    fs.suptitle(
        fig,
        f"{name}: which parameter drives each requirement (rank correlation over finite values; red: larger value"
        f" with larger parameter) - {title}; details: sensitivity_{name}_<requirement>.png",
    )
    return fig


def _detail_figure(camp, tab: dict, r, rng, name: str, title: str, top: int = 4):
    """One requirement's value against its ``top`` most influential parameters, with the bound."""
    plt = fs.pyplot()
    inf = ranked_influence(tab, camp.params, f"req.{r.name}.value")[:top]
    units = {p.name: p.unit or "-" for p in camp.params}
    fig, axs = plt.subplots(1, len(inf), figsize=(3.6 * len(inf) + 0.6, 3.8), squeeze=False, sharey=True)
    sel = scatter_subset(tab[f"req.{r.name}.passed"], rng)
    v = tab[f"req.{r.name}.value"][sel]
    ok = tab[f"req.{r.name}.passed"][sel]
    for a, (rho, pn) in zip(axs[0], inf, strict=True):
        x = tab[pn][sel]
        a.scatter(x[ok], v[ok], s=3, c=fs.COLORS["pass"], alpha=0.5, label="pass")
        a.scatter(x[~ok], v[~ok], s=4, c=fs.COLORS["fail"], alpha=0.7, label="fail")
        _draw_bounds(a, r, vertical=False)
        a.set_xlabel(f"{pn} [{units[pn]}]")
        a.set_title(f"|ρ| {rho:.2f}")
    axs[0, 0].set_ylabel(f"{r.name} [{_unit(r)}]")
    nf = int((~np.isfinite(v)).sum())
    fs.figure_legend(fig, axs[0], ncol=4)
    fs.suptitle(
        fig,
        f"{name}: {r.name} against its {len(inf)} most influential parameters"
        + (f" ({nf} drawn flights {_never_word(r)}, not shown)" if nf else "")
        + f" - {title}",
    )
    return fig


def _fmt_params(params: dict, units: dict) -> str:
    parts = []
    for k, v in params.items():
        u = units.get(k, "")
        parts.append(f"{k} {v:.3g}" + (f" {u}" if u and u != "-" else ""))
    return ", ".join(parts)


def _worst_figure(camp, summary: dict, reps, name: str, title: str):
    """The worst flight of each requirement as replayed in the SITL."""
    from ..plant.core import read_csv

    plt = fs.pyplot()
    units = {p.name: p.unit for p in camp.params}
    by_name = {r.name: r for r in camp.reqs}
    fig, axs = plt.subplots(len(reps), 2, figsize=(13, 3.0 * len(reps) + 1.2), squeeze=False, sharex=True)
    for i, (rn, st) in enumerate(reps):
        rp = st["replay"]
        worst = st.get(f"worst_{rp.get('of', 'sampled')}") or st.get("worst_sampled") or {}
        r = by_name.get(rn)
        cols, data = read_csv(Path(rp["folder"]) / "plant.csv")
        c = {n: k for k, n in enumerate(cols)}
        t = data[:, c["t_s"]]
        for j, ax in enumerate(AXES):
            a = axs[i, j]
            a.plot(t, data[:, c[f"sp_{ax}"]] * DEG, color=fs.COLORS["command"], ls="--", lw=1, label="reference")
            if camp.scn.mode == "rate":
                a.plot(t, data[:, c[f"rate_{ax}"]] * DEG, color=fs.COLORS["response"], lw=1.1, label="body rate")
                a.set_ylabel(f"{ax} rate [deg/s]")
            else:
                a.plot(t, data[:, c[ax]] * DEG, color=fs.COLORS["response"], lw=1.1, label="attitude")
                a.set_ylabel(f"{ax} attitude [deg]")
            b = a.twinx()
            b.plot(t, data[:, c[f"u_{ax}"]], color=fs.COLORS["deflection"], lw=0.7, label="actuator command u")
            b.set_ylim(-1.05, 1.05)
            b.set_ylabel("actuator command u [normalized]")
            b.grid(False)
            if j == 0:
                val = worst.get("value")
                unit = r.unit if r else ""
                val_txt = (
                    f"{val:.4g} {unit}" if isinstance(val, (int, float)) else f"{_never_word(r) if r else 'not finite'}"
                )
                bound = r.bound(worst.get("axis") or AXES[0]) if r else None
                dev = rp.get("deviation") or {}
                a.set_title(
                    fs.wrap(
                        f"worst {rn} ({rp.get('of', 'sampled')}): {val_txt} on {worst.get('axis', '?')}"
                        + (f", bound {bound:g} {unit}" if bound is not None else "")
                        + f"; SITL vs batch {dev.get('rate_rad_s', float('nan')):.1e} rad/s\n"
                        + _fmt_params(worst.get("parameters") or {}, units),
                        0.92 * fig.get_figwidth(),
                        fs.RC["legend.fontsize"],
                    ),
                    loc="left",
                    fontsize=fs.RC["legend.fontsize"],
                )
            if i == 0 and j == 0:
                lines = [*a.get_lines(), *b.get_lines()]
                a.legend(lines, [ln.get_label() for ln in lines], loc="upper right")
    for a in axs[-1]:
        a.set_xlabel("time [s]")
    fs.suptitle(fig, f"{name}: worst flights as replayed in the SITL - {title}")
    return fig


def _campaign_title(camp) -> str:
    name = camp.spec.name
    who = "the campaign" if name == "campaign" else f"campaign {name!r}"
    return f"{who}, scenario {camp.scn.name}, {camp.plan.n} flights per pair"


def campaign_figures(camp, tables: dict, summary: dict) -> list[str]:
    """Write every figure under ``out/figures``; their paths."""
    out = camp.out / "figures"
    out.mkdir(parents=True, exist_ok=True)
    paths: list[str] = []
    reqs = [r for r in camp.reqs if any(r.name in t[1] for t in tables.values())]
    names = list(tables)
    title = _campaign_title(camp)

    def save(fig, fname: str) -> None:
        p = out / fname
        fs.save(fig, p, dpi=90)
        paths.append(str(p))

    with fs.style():
        for r in reqs:  # histograms with the bound (every flight: counted chunk by chunk)
            save(_histogram_figure(camp, tables, summary, r, title), f"hist_{r.name}.png")
        rng = np.random.default_rng(camp.spec.seed)
        for name in names:
            tab = tables[name][0]  # a bounded sample of the flights (report.scan_results)
            if len(camp.params) >= 1:
                save(_scatter_figure(camp, tab, reqs, rng, name, title), f"scatter_{name}.png")
                save(_tornado_figure(camp, tab, reqs, name, title), f"sensitivity_{name}.png")
                for r in reqs:
                    save(_detail_figure(camp, tab, r, rng, name, title), f"sensitivity_{name}_{r.name}.png")
            reps = [
                (rn, st)
                for rn, st in summary["controllers"][name]["requirements"].items()
                if st.get("replay") and (Path(st["replay"]["folder"]) / "plant.csv").exists()
            ]
            if reps:
                save(_worst_figure(camp, summary, reps, name, title), f"worst_{name}.png")
    return paths


__all__ = ["campaign_figures"]
