"""PNG plots of a flight: commands vs responses with the verdict drawn in, and actuator use.

Degrees at this user edge. :func:`plot_flight` draws from arrays; :func:`render_run_figures`
draws a run folder's figures from its ``plant.csv`` and ``summary.json`` (the step and
disturbance figures, the requirement bounds, the actuator limits, the controller files and the
scenario are all in the summary), writes each PNG under a temporary name renamed when complete,
and adds them to ``summary.json``. ``python -m fcsitl.sitl.plots RUN_FOLDER`` does the same in
its own process (``fcsitl sitl --figures background``, or to redraw a run).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from firmware_model.axes import AXES

from ..figures import lay_out
from ..plant import protocol

DEG = 180.0 / math.pi


def _bounds(summary: dict | None) -> dict[str, dict[str, float]]:
    """requirement name -> axis -> bound, from a summary's requirement checks."""
    out: dict[str, dict[str, float]] = {}
    for c in ((summary or {}).get("requirements") or {}).get("checks", []):
        out[c["name"]] = {a: e["bound"] for a, e in c["axes"].items()}
    return out


def title_of(summary: dict) -> str:
    """'SITL <scenario> (<source>): pitch <file> (<method>), roll <file> (<method>)'."""
    scn = summary.get("scenario") or {}
    ctl = summary.get("controllers") or {}
    parts = []
    for ax in AXES:
        if ax in ctl:
            parts.append(f"{ax} {Path(ctl[ax]['file']).name} ({ctl[ax]['method']})")
        elif ax in (summary.get("open_loop") or []):
            parts.append(f"{ax} open loop")
    return f"SITL {scn.get('name', '?')} ({scn.get('source', '?')}): " + ", ".join(parts)


def _annotate_step(a, ax_name: str, fig: dict, bounds: dict, scale: float) -> None:
    """Overshoot, 2 % band, settling time and their bounds on a response subplot (units x scale)."""
    st = fig.get("step")
    if not st or st.get("kind") != "step":
        return
    t0, t1 = st["window_s"]
    A = st["amplitude"]
    target = (fig.get("_r0", 0.0) + A) * scale
    band = st["settling_band"] * abs(A) * scale
    a.axvspan(t0, t1, color="tab:blue", alpha=0.04)
    a.fill_between([t0, t1], target - band, target + band, color="tab:green", alpha=0.15, lw=0, label="2 % band")
    ov = st.get("overshoot_pct")
    ob = bounds.get("overshoot_pct", {}).get(ax_name)
    if ob is not None:
        lim = (fig.get("_r0", 0.0) + A * (1 + ob / 100.0)) * scale
        a.hlines(lim, t0, t1, colors="tab:red", linestyles="--", lw=0.8, label=f"overshoot bound {ob:g} %")
    if ov is not None:
        peak = (fig.get("_r0", 0.0) + A * (1 + ov / 100.0)) * scale
        ok = ob is None or ov <= ob
        a.annotate(
            f"overshoot {ov:.1f} %" + (f" (<= {ob:g} %)" if ob is not None else ""),
            xy=(t0 + 0.05 * (t1 - t0), peak),
            fontsize=7,
            color="k" if ok else "tab:red",
            va="bottom",
        )
    ts = st.get("settling_time_s")
    sb = bounds.get("settling_time_s", {}).get(ax_name)
    if ts is not None:
        a.axvline(t0 + ts, color="tab:green", lw=0.8, ls=":")
        a.annotate(
            f"settled {ts:.2f} s" + (f" (<= {sb:g} s)" if sb is not None else ""),
            xy=(t0 + ts, target - 3 * band),
            fontsize=7,
            color="k" if sb is None or ts <= sb else "tab:red",
            va="top",
        )
    else:
        a.annotate("not settled in the window", xy=(t0, target - 3 * band), fontsize=7, color="tab:red", va="top")
    if sb is not None:
        a.axvline(t0 + sb, color="tab:red", lw=0.6, ls="--")


def _annotate_disturbance(a, ax_name: str, fig: dict, bounds: dict, scale: float) -> None:
    """The disturbance step's 10 % recovery band and recovery time with its bound."""
    d = fig.get("disturbance")
    if not d:
        return
    t0 = d["time_s"]
    band = d["recovery_band"] * abs(d["amplitude"]) * scale
    ref = fig.get("_r_dist", 0.0) * scale
    t_end = a.dataLim.x1 if a.dataLim.x1 > t0 else t0 + 1.0
    a.fill_between(
        [t0, t_end], ref - band, ref + band, color="tab:purple", alpha=0.12, lw=0, label="10 % recovery band"
    )
    rec = d.get("recovery_s")
    rb = bounds.get("recovery_s", {}).get(ax_name)
    if rec is not None:
        a.axvline(t0 + rec, color="tab:purple", lw=0.8, ls=":")
    text = f"recovered {rec:.2f} s" if rec is not None else "not recovered"
    if rb is not None:
        text += f" (<= {rb:g} s)"
        a.axvline(t0 + rb, color="tab:red", lw=0.6, ls="--")
    a.annotate(
        text,
        xy=(t0, ref + 2 * band),
        fontsize=7,
        color="k" if rec is not None and (rb is None or rec <= rb) else "tab:red",
        va="bottom",
    )


def plot_flight(
    cols,
    data,
    out_dir,
    *,
    mode: str = "rate",
    limits: dict | None = None,
    title: str = "",
    summary: dict | None = None,
    slew: dict | None = None,
) -> list[Path]:
    """Write ``response.png`` and ``actuators.png`` into ``out_dir`` (each complete or absent).

    Parameters
    ----------
    cols, data : ``plant.csv`` columns and rows.
    mode : ``"rate"`` or ``"attitude"`` (which signal the step figures are measured on).
    limits : axis -> (u_min, u_max) deflection limits [normalized].
    title : figure title (the controller files and the scenario).
    summary : the run's ``summary.json`` (``axes`` figures and requirement bounds to annotate).
    slew : axis -> servo slew limit [normalized/s] (None: not drawn, e.g. an ideal servo).

    Returns
    -------
    list of Path
        The files written. OSError (a full disk) propagates with no partial file left.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    c = {n: i for i, n in enumerate(cols)}
    t = data[:, c["t_s"]]
    t = t - t[0] if len(t) else t
    out = Path(out_dir)
    paths = []
    bounds = _bounds(summary)
    axes_figs = (summary or {}).get("axes") or {}
    st_checks = {
        ax: e
        for ch in ((summary or {}).get("requirements") or {}).get("checks", [])
        if ch["name"] == "stability"
        for ax, e in ch["axes"].items()
    }

    def window_ref(ax, key, t_at):
        sp = data[:, c[f"sp_{ax}"]]
        i = int(np.searchsorted(t, t_at - 1e-9)) - 1
        return float(sp[i]) if 0 <= i < len(sp) else 0.0

    fig, axs = plt.subplots(2, 2, figsize=(12, 7.5), sharex=True)
    for j, ax in enumerate(AXES):
        f = dict(axes_figs.get(ax) or {})
        if f.get("step"):
            f["_r0"] = window_ref(ax, "step", f["step"]["time_s"])
        if f.get("disturbance"):
            f["_r_dist"] = window_ref(ax, "dist", f["disturbance"]["time_s"] + 1e-6)
        a = axs[0, j]
        if mode == "rate":
            a.plot(t, data[:, c[f"sp_{ax}"]] * DEG, "k--", lw=1, label="rate command")
        a.plot(t, data[:, c[f"gyro_{ax}"]] * DEG, color="0.7", lw=0.6, label="gyro (measured)")
        a.plot(t, data[:, c[f"rate_{ax}"]] * DEG, lw=1.2, label="body rate x + d")
        a.plot(t, data[:, c[f"d_{ax}"]] * DEG, ":", lw=1, label="output disturbance d")
        if mode == "rate":
            _annotate_step(a, ax, f, bounds, DEG)
            _annotate_disturbance(a, ax, f, bounds, DEG)
        a.set_ylabel(f"{ax} rate [deg/s]")
        a.set_title(ax, fontsize=9)
        a.grid(alpha=0.3)
        a.legend(fontsize=6, loc="best")
        b = axs[1, j]
        if mode == "attitude":
            b.plot(t, data[:, c[f"sp_{ax}"]] * DEG, "k--", lw=1, label="attitude command")
        b.plot(t, data[:, c[ax]] * DEG, lw=1.2, label=f"{ax} angle")
        if mode == "attitude":
            _annotate_step(b, ax, f, bounds, DEG)
        e = st_checks.get(ax)
        if e and not e.get("passed", True):  # divergence: draw the attitude bound it crossed
            lim = e["attitude_bound_rad"] * DEG
            b.axhline(lim, color="tab:red", ls="--", lw=0.8, label=f"divergence bound ±{lim:.0f} deg")
            b.axhline(-lim, color="tab:red", ls="--", lw=0.8)
        b.set_ylabel(f"{ax} [deg]")
        b.set_xlabel("time [s]")
        b.grid(alpha=0.3)
        b.legend(fontsize=6, loc="best")
    fig.suptitle((title or "SITL flight") + "\ncommands and responses (verdict bounds dashed red)", fontsize=9)
    lay_out(fig)
    p = out / protocol.RESPONSE_PNG
    protocol.write_atomic(p, lambda fh: fig.savefig(fh, dpi=110, format="png"), binary=True)
    plt.close(fig)
    paths.append(p)

    fig, axs = plt.subplots(2, 2, figsize=(12, 6.5), sharex=True)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    for j, ax in enumerate(AXES):
        a = axs[0, j]
        u = data[:, c[f"u_{ax}"]]
        dfl = data[:, c[f"defl_{ax}"]]
        a.plot(t, u, lw=1, label="command u (firmware)")
        a.plot(t, dfl, lw=1, label="servo deflection")
        if limits and ax in limits:
            lo, hi = limits[ax]
            a.axhline(lo, color="r", lw=0.8, ls="--")
            a.axhline(hi, color="r", lw=0.8, ls="--", label="deflection limits")
            at = (u >= hi - 1e-6) | (u <= lo + 1e-6)
            if at.any():
                a.fill_between(t, lo, hi, where=at, color="tab:red", alpha=0.08, lw=0, label="command at a limit")
        pk = bounds.get("peak_actuator", {}).get(ax)
        if pk is not None:
            a.axhline(pk, color="tab:orange", lw=0.7, ls=":", label=f"peak |u| bound {pk:g}")
            a.axhline(-pk, color="tab:orange", lw=0.7, ls=":")
        a.set_ylabel(f"{ax} cyclic [normalized]")
        a.set_title(ax, fontsize=9)
        a.grid(alpha=0.3)
        a.legend(fontsize=6, loc="best")
        b = axs[1, j]
        b.plot(t[1:], np.diff(dfl) / dt, lw=0.8, label="deflection rate")
        if slew and slew.get(ax):
            r = slew[ax]
            b.axhline(r, color="r", lw=0.8, ls="--", label=f"slew limit ±{r:g} /s")
            b.axhline(-r, color="r", lw=0.8, ls="--")
        b.set_ylabel(f"{ax} rate [normalized/s]")
        b.set_xlabel("time [s]")
        b.grid(alpha=0.3)
        b.legend(fontsize=6, loc="best")
    fig.suptitle((title or "SITL flight") + "\nactuator use: deflection limits and servo slew limit", fontsize=9)
    lay_out(fig)
    p = out / protocol.ACTUATORS_PNG
    protocol.write_atomic(p, lambda fh: fig.savefig(fh, dpi=110, format="png"), binary=True)
    plt.close(fig)
    paths.append(p)
    return paths


def render_run_figures(out_dir, summary: dict, t0: float | None = None) -> dict:
    """Draw a run folder's figures and add them to its ``summary.json`` (rewritten atomically).

    Returns the updated summary: ``figures`` = ``{"state": "done", "files": [...]}`` or
    ``{"state": "failed", "error": ...}`` (one line; a figure that could not be written is
    absent, the others and the summary stay), ``files`` with the PNGs, ``run.phases.figures``.
    """
    from ..plant.core import read_csv

    out = Path(out_dir)
    t0 = time.perf_counter() if t0 is None else t0
    done: list[str] = []
    fig_state: dict = {"state": "done"}
    try:
        cols, data = read_csv(out / protocol.PLANT_CSV)
        lim = summary.get("actuator_limits") or {}
        limits = {ax: (v["min"], v["max"]) for ax, v in lim.items()}
        servo_ideal = (summary.get("scenario") or {}).get("servo") == "ideal"
        slew = None if servo_ideal else {ax: v.get("rate_limit_per_s") for ax, v in lim.items()}
        mode = (summary.get("scenario") or {}).get("mode", "rate")
        paths = plot_flight(
            cols, data, out, mode=mode, limits=limits, title=title_of(summary), summary=summary, slew=slew
        )
        done = [p.name for p in paths]
    except OSError as e:
        fig_state = {"state": "failed", "error": f"cannot write a figure: {protocol.oserror_text(e)}"}
    except Exception as e:  # noqa: BLE001 - a figure must never lose the flight's result
        fig_state = {"state": "failed", "error": f"{type(e).__name__}: {e}"}
    fig_state["files"] = done
    summary = dict(summary)
    summary["figures"] = fig_state
    files = dict(summary.get("files") or {})
    for name, key in ((protocol.RESPONSE_PNG, "response_png"), (protocol.ACTUATORS_PNG, "actuators_png")):
        if (out / name).exists():
            files[key] = str(out / name)
    summary["files"] = files
    run = summary.setdefault("run", {})
    run.setdefault("phases", {})["figures"] = time.perf_counter() - t0
    text = json.dumps(summary, indent=1) + "\n"
    try:
        protocol.write_atomic(out / protocol.SUMMARY, lambda f: f.write(text))
    except OSError:
        pass  # the summary written before the figures stays (it lists them as pending)
    return summary


def main(argv: list[str] | None = None) -> int:
    """``python -m fcsitl.sitl.plots RUN_FOLDER``: (re)draw a run's figures into it."""
    args = sys.argv[1:] if argv is None else list(argv)
    if len(args) != 1 or args[0].startswith("-"):
        print("usage: python -m fcsitl.sitl.plots RUN_FOLDER", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    out = Path(args[0])
    try:
        summary = json.loads((out / protocol.SUMMARY).read_text())
    except (OSError, ValueError) as e:
        print(f"fcsitl.sitl.plots: cannot read {out / protocol.SUMMARY}: {e}", file=sys.stderr)
        return 2
    s = render_run_figures(out, summary, t0)
    if s["figures"]["state"] != "done":
        print(f"fcsitl.sitl.plots: {s['figures'].get('error')}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
