"""Presentation of the coupled-loop analysis as text: the human-readable report of
:func:`fcsitl.analysis.coupled.analyze_pair` and the thesis comparison's markdown section.
"""

from __future__ import annotations

import math
from pathlib import Path

from firmware_model.axes import AXES


def _f(x, spec=".4g") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "inf"
    return format(x, spec)


def format_report(res: dict) -> str:
    """Human-readable summary of :func:`analyze_pair`."""
    lines = []
    c = res["controllers"]
    lines.append(
        f"coupled pair at {res['loop_rate_hz']:g} Hz ({res['mode']} mode): "
        + ", ".join(f"{a} {c[a]['method']} (order {c[a]['order']})" for a in AXES)
    )
    pl = res["plant"]
    r = pl["rotor"]
    lines.append(
        f"  plant          rotor A_b {r['A_b']:.4g}, B_a {r['B_a']:.4g}; servo {pl['servo']}; gyro latency "
        f"{pl['gyro_latency_s'] * 1e3:.3g} ms; transport delay {pl['transport_delay_s'] * 1e3:.3g} ms"
    )
    lines.append(
        f"  MIMO stability {'stable' if res['stable'] else 'UNSTABLE'} (spectral radius {res['spectral_radius']:.6f})"
    )
    if not res["stable"]:
        return "\n".join(lines)
    dm = res["disk_margins"]
    for a in AXES:
        d = dm["loop_at_a_time"][a]
        lines.append(
            f"  disk {a:9s} alpha {_f(d['alpha'])}: gain [{_f(d['gain_margin'][0])}, {_f(d['gain_margin'][1])}], "
            f"phase ±{_f(d['phase_margin_deg'], '.3g')}° at {_f(d['frequency_rad_s'])} rad/s"
        )
    d = dm["simultaneous"]
    lines.append(
        f"  disk both      alpha {_f(d['alpha'])}: gain [{_f(d['gain_margin'][0])}, {_f(d['gain_margin'][1])}], "
        f"phase ±{_f(d['phase_margin_deg'], '.3g')}° at {_f(d['frequency_rad_s'])} rad/s"
    )
    lim = res.get("limits", {})
    if "coupling_scale" in lim:
        cl = lim["coupling_scale"]
        if cl.get("not_computed"):
            lines.append(f"  coupling limit not computed: {cl['not_computed']}")
        elif math.isfinite(cl["limit"]):
            lines.append(f"  coupling limit {_f(cl['limit'])} x typical (A_b {_f(cl['A_b'])}, B_a {_f(cl['B_a'])})")
        else:
            lines.append(f"  coupling limit none found up to {_f(cl['searched_to'])} x typical")
    if "servo" in lim:
        sv = lim["servo"]
        bw = sv.get("bandwidth_rad_s") or sv.get("natural_frequency_rad_s")
        if sv["scale"] == 0:
            lines.append(f"  servo limit    none found down to {_f(sv['searched_to_scale'])} x nominal")
        else:
            lines.append(
                f"  servo limit    {_f(sv['scale'])} x nominal ("
                + ", ".join(f"{a} {_f(bw[a])} rad/s" for a in AXES)
                + ")"
            )
    gl = lim.get("gyro_latency")
    if gl and not math.isfinite(gl["latency_s"]):
        lines.append(f"  latency limit  none found up to {_f(gl['searched_to_s'] * 1e3)} ms")
    elif gl:
        lines.append(
            f"  latency limit  {_f(gl['latency_s'] * 1e3)} ms ({_f(gl['gyro_samples'], '.3g')} gyro samples, "
            f"{_f(gl['loop_periods'], '.3g')} loop periods)"
        )
    if "mu" in res:
        m = res["mu"]
        lo_m, hi_m = m.get("margin_bounds", [m["margin"], None])
        lines.append(
            f"  RS µ           upper {_f(m['upper'])} at {_f(m['peak_frequency_rad_s'])} rad/s, lower {_f(m['lower'])} "
            f"({len(m['blocks'])} real parameters; margin {_f(m['margin'])}, bounds [{_f(lo_m)}, {_f(hi_m)}])"
        )
        chk = m.get("bounds_check") or {}
        if chk.get("note"):
            lines.append(f"  bounds check   {chk['note']}")
    said = {"plant.rotor.typical_coupling"} if lim.get("coupling_scale", {}).get("not_computed") else set()
    for d in res.get("defaults", []):
        if d["key"] in said:  # the coupling-limit line said it already
            continue
        lines.append(f"  default        {d['key']}: {d['default']} ({d['means']})")
    return "\n".join(lines)


def comparison_markdown(comp: dict, figures: dict | None = None) -> str:
    """The thesis comparison's section on the coupled rotor plant (a markdown table per quantity)."""
    lines = [
        "## Beyond the design model: the coupled rotor plant",
        "",
        "Each method's pair flown in the exactly discretized 2x2 loop on the airframe's rotor-fuselage model",
        "(first-order servo, ideal gyro; docs/plant.md). The thesis analysed each axis alone on its design model;",
        "these numbers are ours. Coupling limit: the largest multiple of the typical cross coupling (A_b, B_a of",
        "[plant.rotor.typical_coupling]) the pair stays stable with; servo: the smallest bandwidth (scaling both",
        "servos); latency: the largest gyro latency; each by bisection on the closed-loop poles (rel. 1e-6).",
        "",
        "| pair | MIMO stable | disk margin α (both loops) | gain margin | phase margin [deg] | coupling limit [x typical] | min. servo bandwidth [rad/s] | max. gyro latency [ms] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for method, r in comp.items():
        if not r["stable"]:
            lines.append(f"| {method} pair | no (spectral radius {r['spectral_radius']:.6f}) | | | | | | |")
            continue
        d = r["disk_margins"]["simultaneous"]
        lim = r["limits"]
        cs = lim.get("coupling_scale", {})
        cl = cs.get("limit")
        if cs.get("not_computed"):
            cl = None
        cl_txt = _f(cl) if cl is None or math.isfinite(cl) else f"> {_f(cs['searched_to'])} (none found)"
        sv = lim.get("servo", {})
        bw = sv.get("bandwidth_rad_s") or sv.get("natural_frequency_rad_s") or {}
        if sv.get("scale") == 0:
            bw_txt = f"< {_f(sv['searched_to_scale'])} x nominal (none found)"
        else:
            bw_txt = ", ".join(f"{a} {_f(bw.get(a), '.3g')}" for a in AXES)
        gl = lim["gyro_latency"]
        lat = gl["latency_s"]
        lat_txt = _f(lat * 1e3) if math.isfinite(lat) else f"> {_f(gl['searched_to_s'] * 1e3)} (none found)"
        mark = f" ({r['marginal_poles_at_1']} pole(s) at z = 1 set aside)" if r.get("marginal_poles_at_1") else ""
        lines.append(
            f"| {method} pair | yes{mark} | {_f(d['alpha'])} | [{_f(d['gain_margin'][0], '.3g')}, {_f(d['gain_margin'][1], '.3g')}] "
            f"| ±{_f(d['phase_margin_deg'], '.3g')} | {cl_txt} | {bw_txt} | {lat_txt} |"
        )
    lines.append("")
    for method, figs in (figures or {}).items():
        for f in figs:
            lines.append(f"![{method}: {Path(f).stem}](figures/{Path(f).name})")
        lines.append("")
    return "\n".join(lines) + "\n"
