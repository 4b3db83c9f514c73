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

from .. import figures as fs
from ..plant import protocol
from .metrics import SLEW_FRACTION

DEG = 180.0 / math.pi


def _bounds(summary: dict | None) -> dict[str, dict[str, float]]:
    """requirement name -> axis -> bound, from a summary's requirement checks."""
    out: dict[str, dict[str, float]] = {}
    for c in ((summary or {}).get("requirements") or {}).get("checks", []):
        out[c["name"]] = {a: e["bound"] for a, e in c["axes"].items()}
    return out


def _enforced(summary: dict | None) -> dict[str, bool]:
    """requirement name -> whether the verdict enforces it (a check without the flag: enforced)."""
    return {
        c["name"]: bool(c.get("enforced", True)) for c in ((summary or {}).get("requirements") or {}).get("checks", [])
    }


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


def _verdict_colour(ok: bool, kind: str) -> str:
    """Black when met; red when an enforced bound is missed, orange when an advisory one is."""
    return "k" if ok else ("tab:red" if kind == "bound" else "tab:orange")


def _annotate_step(a, ax_name: str, fig: dict, bounds: dict, kinds: dict, scale: float) -> list:
    """Overshoot, 2 % band, settling time and their bounds on a response subplot (units x scale);
    the result lines for the panel's box."""
    st = fig.get("step")
    if not st or st.get("kind") != "step":
        return []
    t0, t1 = st["window_s"]
    A = st["amplitude"]
    target = (fig.get("_r0", 0.0) + A) * scale
    band = st["settling_band"] * abs(A) * scale
    a.fill_between(
        [t0, t1], target - band, target + band, color=fs.COLORS["band"], alpha=0.18, lw=0, label="2 % settling band"
    )
    box = []
    ov = st.get("overshoot_pct")
    ob = bounds.get("overshoot_pct", {}).get(ax_name)
    ok_kind = kinds.get("overshoot_pct", "bound")
    if ob is not None:
        lim = (fig.get("_r0", 0.0) + A * (1 + ob / 100.0)) * scale
        fs.hline(a, lim, ok_kind, fs.bound_label("overshoot", f"{ob:g} %", ok_kind), xmin=t0, xmax=t1)
    if ov is not None:
        ok = ob is None or ov <= ob
        cmp = "" if ob is None else (f" <= {ob:g} %" if ok else f" > {ob:g} %")
        adv = " (advisory)" if ob is not None and ok_kind == "advisory" else ""
        box.append((f"overshoot {ov:.1f} %{cmp}{adv}", _verdict_colour(ok, ok_kind)))
    ts = st.get("settling_time_s")
    sb = bounds.get("settling_time_s", {}).get(ax_name)
    sk = kinds.get("settling_time_s", "bound")
    cmp_b = f" (<= {sb:g} s)" if sb is not None else ""
    if ts is not None:
        fs.marker_line(a, t0 + ts, "settling time (measured)", fs.COLORS["band"])
        box.append((f"settled {ts:.2f} s{cmp_b}", _verdict_colour(sb is None or ts <= sb, sk)))
    else:
        box.append((f"not settled in the window{cmp_b}", _verdict_colour(False, sk)))
    if sb is not None:
        fs.vline(a, t0 + sb, sk, fs.bound_label("settling", f"{sb:g} s after the step", sk))
    return box


def _annotate_disturbance(a, ax_name: str, fig: dict, bounds: dict, kinds: dict, scale: float, t_end: float) -> list:
    """The disturbance step's 10 % recovery band and recovery time with its bound; the box lines."""
    d = fig.get("disturbance")
    if not d:
        return []
    t0 = d["time_s"]
    band = d["recovery_band"] * abs(d["amplitude"]) * scale
    ref = fig.get("_r_dist", 0.0) * scale
    t_end = t_end if t_end > t0 else t0 + 1.0
    a.fill_between(
        [t0, t_end],
        ref - band,
        ref + band,
        color=fs.COLORS["recovery_band"],
        alpha=0.14,
        lw=0,
        label="10 % recovery band",
    )
    rec = d.get("recovery_s")
    rb = bounds.get("recovery_s", {}).get(ax_name)
    rk = kinds.get("recovery_s", "bound")
    if rec is not None:
        fs.marker_line(a, t0 + rec, "recovery time (measured)", fs.COLORS["recovery_band"])
    text = f"recovered {rec:.2f} s" if rec is not None else "not recovered"
    if rb is not None:
        text += f" (<= {rb:g} s)"
        fs.vline(a, t0 + rb, rk, fs.bound_label("recovery", f"{rb:g} s after the disturbance", rk))
    return [(text, _verdict_colour(rec is not None and (rb is None or rec <= rb), rk))]


def _response_figure(t, c, data, *, mode, bounds, kinds, axes_figs, st_checks, title):
    """The commands-and-responses figure (upper: rates, lower: attitudes)."""
    import numpy as np

    plt = fs.pyplot()

    def window_ref(ax, t_at):
        sp = data[:, c[f"sp_{ax}"]]
        i = int(np.searchsorted(t, t_at - 1e-9)) - 1
        return float(sp[i]) if 0 <= i < len(sp) else 0.0

    fig, axs = plt.subplots(2, 2, figsize=(13, 8.6), sharex=True)
    t_end = float(t[-1]) if len(t) else 1.0
    for j, ax in enumerate(AXES):
        f = dict(axes_figs.get(ax) or {})
        if f.get("step"):
            f["_r0"] = window_ref(ax, f["step"]["time_s"])
        if f.get("disturbance"):
            f["_r_dist"] = window_ref(ax, f["disturbance"]["time_s"] + 1e-6)
        a = axs[0, j]
        if mode == "rate":
            a.plot(t, data[:, c[f"sp_{ax}"]] * DEG, color=fs.COLORS["command"], ls="--", lw=1, label="rate command")
        a.plot(t, data[:, c[f"gyro_{ax}"]] * DEG, color=fs.COLORS["measured"], lw=0.6, label="gyro (measured)")
        a.plot(
            t,
            data[:, c[f"rate_{ax}"]] * DEG,
            color=fs.COLORS["response"],
            lw=1.4,
            label="body rate (incl. disturbance)",
        )
        a.plot(
            t, data[:, c[f"d_{ax}"]] * DEG, color=fs.COLORS["disturbance"], ls=":", lw=1, label="output disturbance d"
        )
        box = []
        if mode == "rate":
            box += _annotate_step(a, ax, f, bounds, kinds, DEG)
            box += _annotate_disturbance(a, ax, f, bounds, kinds, DEG, t_end)
        a.set_ylabel(f"{ax} rate [deg/s]")
        a.set_title(f"{ax}: body rate")
        b = axs[1, j]
        if mode == "attitude":
            b.plot(t, data[:, c[f"sp_{ax}"]] * DEG, color=fs.COLORS["command"], ls="--", lw=1, label="attitude command")
        b.plot(t, data[:, c[ax]] * DEG, color=fs.COLORS["response"], lw=1.4, label="attitude angle")
        if mode == "attitude":
            box += _annotate_step(b, ax, f, bounds, kinds, DEG)
        e = st_checks.get(ax)
        if e and e.get("attitude_bound_rad") is not None:  # the divergence check's attitude bound
            lim = e["attitude_bound_rad"] * DEG
            k = kinds.get("stability", "bound")
            fs.hline(b, lim, k, fs.bound_label("divergence", f"±{lim:.0f} deg", k), symmetric=True)
        b.set_ylabel(f"{ax} attitude [deg]")
        b.set_xlabel("time [s]")
        b.set_title(f"{ax}: attitude")
        if box:
            fs.result_box(axs[0 if mode == "rate" else 1, j], box)
    fs.figure_legend(fig, axs.ravel(), ncol=5)
    fs.suptitle(
        fig,
        (title or "SITL flight") + "\ncommands and responses; red dashed: enforced bound, orange dash-dot: advisory"
        " bound (reported, not enforced)",
    )
    return fig


def _actuator_figure(t, c, data, *, limits, slew, bounds, kinds, axes_figs, title):
    """The actuator figure (upper: command and deflection, lower: deflection rate)."""
    import numpy as np

    plt = fs.pyplot()
    fig, axs = plt.subplots(2, 2, figsize=(13, 7.6), sharex=True)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    for j, ax in enumerate(AXES):
        a = axs[0, j]
        u = data[:, c[f"u_{ax}"]]
        dfl = data[:, c[f"defl_{ax}"]]
        a.plot(t, u, color=fs.COLORS["response"], lw=1, label="command u (firmware)")
        a.plot(t, dfl, color=fs.COLORS["deflection"], lw=1, label="servo deflection")
        box = []
        if limits and ax in limits:
            lo, hi = limits[ax]
            fs.hline(a, lo, "limit", f"deflection limits [{lo:g}, {hi:g}]")
            fs.hline(a, hi, "limit", "_nolegend_")
            at = (u >= hi - 1e-6) | (u <= lo + 1e-6)
            if at.any():
                a.fill_between(t, lo, hi, where=at, color="tab:red", alpha=0.08, lw=0, label="command at a limit")
        pk = bounds.get("peak_actuator", {}).get(ax)
        if pk is not None:
            k = kinds.get("peak_actuator", "bound")
            fs.hline(a, pk, k, fs.bound_label("peak |u|", f"{pk:g}", k), symmetric=True)
        fig_ax = axes_figs.get(ax) or {}
        sat, slew_s = fig_ax.get("saturation_s"), fig_ax.get("slew_limited_s")
        if sat is not None:
            box.append((f"deflection-limited {sat:.3f} s", "k"))
        if slew_s is not None:
            box.append((f"slew-limited {slew_s:.3f} s", "k"))
        a.set_ylabel(f"{ax} cyclic [normalized]")
        a.set_title(f"{ax}: command and servo deflection")
        if box:
            fs.result_box(a, box, loc="center right")
        b = axs[1, j]
        rate = np.diff(dfl) / dt
        b.plot(t[1:], rate, color=fs.COLORS["deflection"], lw=0.8, label="servo deflection rate")
        if slew and slew.get(ax):
            r = slew[ax]
            fs.hline(b, r, "limit", fs.bound_label("slew", f"±{r:g} /s", "limit"), symmetric=True)
            hit = np.abs(rate) >= SLEW_FRACTION * r
            if hit.any():
                b.plot(t[1:][hit], rate[hit], "o", color="tab:red", ms=3, label="at the slew limit")
        b.set_ylabel(f"{ax} deflection rate [normalized/s]")
        b.set_xlabel("time [s]")
        b.set_title(f"{ax}: servo deflection rate (not the body rate)")
    fs.figure_legend(fig, axs.ravel(), ncol=4)
    fs.suptitle(fig, (title or "SITL flight") + "\nactuator use: deflection limits and servo slew limit")
    return fig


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
    summary : the run's ``summary.json`` (``axes`` figures and requirement bounds to annotate;
        a requirement the verdict does not enforce is drawn as an advisory bound).
    slew : axis -> servo slew limit [normalized/s] (None: not drawn, e.g. an ideal servo).

    Returns
    -------
    list of Path
        The files written. OSError (a full disk) propagates with no partial file left.
    """
    c = {n: i for i, n in enumerate(cols)}
    t = data[:, c["t_s"]]
    t = t - t[0] if len(t) else t
    out = Path(out_dir)
    bounds = _bounds(summary)
    kinds = {n: fs.kind_of(e) for n, e in _enforced(summary).items()}
    axes_figs = (summary or {}).get("axes") or {}
    st_checks = {
        ax: e
        for ch in ((summary or {}).get("requirements") or {}).get("checks", [])
        if ch["name"] == "stability"
        for ax, e in ch["axes"].items()
    }
    paths = []
    with fs.style():
        fig = _response_figure(
            t, c, data, mode=mode, bounds=bounds, kinds=kinds, axes_figs=axes_figs, st_checks=st_checks, title=title
        )
        p = out / protocol.RESPONSE_PNG
        protocol.write_atomic(p, lambda fh: fs.save(fig, fh), binary=True)
        paths.append(p)
        fig = _actuator_figure(
            t, c, data, limits=limits, slew=slew, bounds=bounds, kinds=kinds, axes_figs=axes_figs, title=title
        )
        p = out / protocol.ACTUATORS_PNG
        protocol.write_atomic(p, lambda fh: fs.save(fig, fh), binary=True)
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
