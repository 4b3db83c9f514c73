"""The campaign's PNG figures (degrees and percent at this user edge).

* ``hist_<requirement>.png``: per requirement, the distribution of its value for each pair with
  the bound drawn;
* ``scatter_<pair>.png``: per requirement, pass/fail over the two most influential parameters
  (largest absolute Spearman rank correlation with the requirement's value);
* ``sensitivity_<pair>.png``: each requirement's value against each parameter;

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

from ..figures import lay_out

DEG = 180.0 / math.pi
_DISPLAY = {"rad/s": ("deg/s", DEG), "rad": ("deg", DEG)}


SCATTER_POINTS = 6000  #: points per scatter panel at most: every failure (up to half), then passes


def _subset(ok: np.ndarray, rng: np.random.Generator, cap: int = SCATTER_POINTS) -> np.ndarray:
    """Indices to draw: all flights when few, else every failing flight (up to cap/2) and passes."""
    n = ok.size
    if n <= cap:
        return np.arange(n)
    fail, good = np.flatnonzero(~ok), np.flatnonzero(ok)
    f = fail if fail.size <= cap // 2 else rng.choice(fail, cap // 2, replace=False)
    g = rng.choice(good, min(good.size, cap - f.size), replace=False)
    return np.sort(np.concatenate([f, g]))


def _influence(tab: dict, params, key: str) -> list[tuple[float, str]]:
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
        out.append((abs(float(r)) if np.isfinite(r) else 0.0, p.name))
    return sorted(out, reverse=True)


def campaign_figures(camp, tables: dict, summary: dict) -> list[str]:
    """Write every figure under ``out/figures``; their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = camp.out / "figures"
    out.mkdir(parents=True, exist_ok=True)
    paths: list[str] = []
    reqs = [r for r in camp.reqs if any(r.name in t[1] for t in tables.values())]
    names = list(tables)
    title = f"campaign {camp.spec.name}: scenario {camp.scn.name}, {camp.plan.n} flights per pair"

    # histograms with the bound (every flight: counted chunk by chunk)
    for r in reqs:
        fig, axs = plt.subplots(len(names), 1, figsize=(8, 1.9 * len(names) + 1), squeeze=False)
        for a, name in zip(axs[:, 0], names, strict=True):
            edges, counts, nonfinite = tables[name][1][r.name]
            a.stairs(counts, edges, fill=True, color="tab:blue", alpha=0.8)
            bound = r.bound(AXES[0])
            a.axvline(bound, color="tab:red", lw=2, label=f"bound {bound:g}")
            st = summary["controllers"][name]["requirements"].get(r.name, {})
            ci = st.get("pass_ci95", [0, 0])
            a.set_title(
                f"{name}: {st.get('passed', 0)}/{st.get('flights', 0)} pass "
                f"(95 % CI {100 * ci[0]:.2f}-{100 * ci[1]:.2f} %), {nonfinite} not finite",
                fontsize=9,
            )
            a.legend(fontsize=8)
            a.grid(alpha=0.3)
        axs[-1, 0].set_xlabel(f"{r.name} [{r.unit}]")
        fig.suptitle(title, fontsize=9)
        lay_out(fig)
        p = out / f"hist_{r.name}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(str(p))

    rng = np.random.default_rng(camp.spec.seed)
    for name in names:
        tab = tables[name][0]  # a bounded sample of the flights (report.scan_results)
        if len(camp.params) >= 1:
            # pass/fail over the two most influential parameters, per requirement
            cols = min(3, len(reqs))
            rows = math.ceil(len(reqs) / cols)
            fig, axs = plt.subplots(rows, cols, figsize=(4.3 * cols, 3.6 * rows), squeeze=False)
            for a, r in zip(axs.ravel(), reqs, strict=False):
                key = f"req.{r.name}.value"
                inf = _influence(tab, camp.params, key)
                px = inf[0][1]
                py = inf[1][1] if len(inf) > 1 else None
                ok_all = tab[f"req.{r.name}.passed"]
                sel = _subset(ok_all, rng)
                ok = ok_all[sel]
                x = tab[px][sel]
                y = (tab[py] if py else tab[key])[sel]
                a.scatter(x[ok], y[ok], s=3, c="tab:green", label="pass", alpha=0.5)
                a.scatter(x[~ok], y[~ok], s=5, c="tab:red", label="fail", alpha=0.8)
                a.set_xlabel(f"{px} (|rho| {inf[0][0]:.2f})", fontsize=8)
                a.set_ylabel(f"{py} (|rho| {inf[1][0]:.2f})" if py else r.name, fontsize=8)
                shown = "" if sel.size == ok_all.size else f" ({sel.size} drawn)"
                a.set_title(f"{r.name}: {int(ok_all.sum())}/{ok_all.size} pass{shown}", fontsize=9)
                a.legend(fontsize=7, markerscale=3)
            for a in axs.ravel()[len(reqs) :]:
                a.axis("off")
            fig.suptitle(f"{name}: pass/fail over the two most influential parameters - {title}", fontsize=9)
            lay_out(fig)
            p = out / f"scatter_{name}.png"
            fig.savefig(p, dpi=90)
            plt.close(fig)
            paths.append(str(p))
            # metric vs each parameter
            P = len(camp.params)
            fig, axs = plt.subplots(len(reqs), P, figsize=(2.6 * P + 1, 2.2 * len(reqs) + 0.8), squeeze=False)
            for i, r in enumerate(reqs):
                sel = _subset(tab[f"req.{r.name}.passed"], rng)
                v = tab[f"req.{r.name}.value"][sel]
                for j, prm in enumerate(camp.params):
                    a = axs[i, j]
                    a.scatter(tab[prm.name][sel], v, s=1, alpha=0.4)
                    a.axhline(r.bound(AXES[0]), color="tab:red", lw=1)
                    if i == len(reqs) - 1:
                        a.set_xlabel(f"{prm.name} [{prm.unit}]", fontsize=7)
                    if j == 0:
                        a.set_ylabel(r.name, fontsize=7)
                    a.tick_params(labelsize=6)
            fig.suptitle(f"{name}: requirement values against each parameter (red: bound)", fontsize=9)
            lay_out(fig)
            p = out / f"sensitivity_{name}.png"
            fig.savefig(p, dpi=80)
            plt.close(fig)
            paths.append(str(p))
        # worst flights as replayed in the SITL
        reps = [
            (rn, st["replay"])
            for rn, st in summary["controllers"][name]["requirements"].items()
            if st.get("replay") and (Path(st["replay"]["folder"]) / "plant.csv").exists()
        ]
        if reps:
            from ..plant.core import read_csv

            fig, axs = plt.subplots(len(reps), 2, figsize=(12, 2.3 * len(reps) + 0.8), squeeze=False, sharex=True)
            for i, (rn, rp) in enumerate(reps):
                names, data = read_csv(Path(rp["folder"]) / "plant.csv")
                c = {n: k for k, n in enumerate(names)}
                t = data[:, c["t_s"]]
                for j, ax in enumerate(AXES):
                    a = axs[i, j]
                    if camp.scn.mode == "rate":
                        a.plot(t, data[:, c[f"sp_{ax}"]] * DEG, "k--", lw=1, label="reference")
                        a.plot(t, data[:, c[f"rate_{ax}"]] * DEG, lw=1.1, label="body rate")
                        a.set_ylabel(f"{ax} [deg/s]", fontsize=7)
                    else:
                        a.plot(t, data[:, c[f"sp_{ax}"]] * DEG, "k--", lw=1, label="reference")
                        a.plot(t, data[:, c[ax]] * DEG, lw=1.1, label="attitude")
                        a.set_ylabel(f"{ax} [deg]", fontsize=7)
                    b = a.twinx()
                    b.plot(t, data[:, c[f"u_{ax}"]], color="tab:orange", lw=0.7, label="actuator")
                    b.set_ylim(-1.05, 1.05)
                    b.tick_params(labelsize=6)
                    dev = rp.get("deviation") or {}
                    a.set_title(
                        f"worst {rn} ({ax}); SITL vs batch: rate {dev.get('rate_rad_s', float('nan')):.1e} rad/s, "
                        f"u {dev.get('command', float('nan')):.1e}",
                        fontsize=8,
                    )
                    a.tick_params(labelsize=6)
                    if i == 0 and j == 0:
                        a.legend(fontsize=6, loc="upper right")
                        b.legend(fontsize=6, loc="lower right")
            for a in axs[-1]:
                a.set_xlabel("t [s]")
            fig.suptitle(f"{name}: worst flights as replayed in the SITL - {title}", fontsize=9)
            lay_out(fig)
            p = out / f"worst_{name}.png"
            fig.savefig(p, dpi=80)
            plt.close(fig)
            paths.append(str(p))
    return paths


__all__ = ["campaign_figures"]
