"""The identified axes as an airframe file (the existing schema) and as the ``--json`` report. Pure.

The airframe is the base airframe's own text (``--airframe``, default the shipped Joker 3) with,
for every identified axis, ``natural_frequency_rad_s``, ``damping``, ``dc_gain`` and the
``uncertainty`` ``pm`` / ``pc`` / ``pk`` replaced (a fitted first-order servo also replaces
``actuator.servo_bandwidth_rad_s``), each with a comment naming its provenance, and an
``[identification.<axis>]`` table appended: the log, the segment, the method, the delay and
every parameter's 95 % interval, Cramer-Rao bound and insensitivity, the cost, the band, the
warnings. (The airframe schema has no delay key: a flight's transport delay is the scenario's
``plant.delay_s``; the identified one is recorded here.) The result is parsed back with
:func:`fcsitl.airframe.parse_airframe` before it is returned, so ``design``, ``sitl``,
``campaign`` and ``tune`` take it as it is.

Uncertainty from the intervals. The thesis's form is ``m y'' + c y' + k y = K0 u`` with
``m = m0 (1 + pm dm)``, ``c = c0 (1 + pc dc)``, ``k = k0 (1 + pk dk)``, ``|d| <= 1``; a rate model
``K wn^2 / (s^2 + 2 zeta wn s + wn^2)`` is ``m = K0 / (K wn^2)``, ``c = 2 zeta K0 / (K wn)``,
``k = K0 / K``. Over the box of the three 95 % intervals each of ``m, c, k`` moves at most
``pm, pc, pk`` relative to its nominal (the corners of the box bound it: each is monotonic in
every parameter).
"""

from __future__ import annotations

import itertools
import math
import re

from ..airframe import Airframe, parse_airframe
from ..errors import AirframeError
from ..inputs import parse_toml
from .fit import PARAM_NAMES
from .pipeline import AxisResult

#: largest relative uncertainty the airframe accepts (its parser refuses >= 1)
P_MAX = 0.99


def uncertainty(res: AxisResult) -> dict[str, float]:
    """``pm``, ``pc``, ``pk`` covering the box of the wn, zeta, K 95 % intervals."""
    f = res.fit
    wn0, z0, k0 = f.value("natural_frequency_rad_s"), f.value("damping"), f.value("dc_gain")
    boxes = [f.ci95(n) for n in ("natural_frequency_rad_s", "damping", "dc_gain")]
    m0, c0 = 1.0 / wn0**2, 2.0 * z0 / wn0
    pm = pc = pk = 0.0
    for wn, z, k in itertools.product(*boxes):
        if wn <= 0 or k <= 0:
            return {"pm": math.inf, "pc": math.inf, "pk": math.inf}
        pm = max(pm, abs(k0 / (k * wn**2) / m0 - 1.0))
        pc = max(pc, abs(2.0 * z * k0 / (k * wn) / c0 - 1.0))
        pk = max(pk, abs(k0 / k - 1.0))
    return {"pm": pm, "pc": pc, "pk": pk}


def _fmt(x: float) -> str:
    return repr(float(f"{x:.6g}"))


def _set(text: str, table: str, key: str, value: str, comment: str) -> str:
    """``key = value  # comment`` inside ``[table]`` of the TOML ``text`` (added if absent)."""
    lines = text.splitlines()
    head = re.compile(r"^\s*\[\s*" + re.escape(table) + r"\s*\]\s*(#.*)?$")
    start = next((i for i, ln in enumerate(lines) if head.match(ln)), None)
    new = f"{key} = {value}  # {comment}"
    if start is None:
        return text.rstrip("\n") + f"\n\n[{table}]\n{new}\n"
    end = next((i for i in range(start + 1, len(lines)) if lines[i].lstrip().startswith("[")), len(lines))
    kre = re.compile(r"^\s*" + re.escape(key) + r"\s*=")
    for i in range(start + 1, end):
        if kre.match(lines[i]):
            lines[i] = new
            return "\n".join(lines) + "\n"
    lines.insert(start + 1, new)
    return "\n".join(lines) + "\n"


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


MARK = "# [identification]: what `fcsitl identify` found, and how (docs/identify.md)."


def _split_identification(text: str) -> tuple[str, dict[str, str]]:
    """A base airframe written by identify: (its text without the identification part, the
    earlier ``[identification.<axis>]`` blocks by axis), so re-identifying one axis keeps the
    other's record."""
    lines = text.splitlines()
    try:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == "[identification]")
    except StopIteration:
        return text, {}
    cut = start
    while (
        cut > 0
        and lines[cut - 1].startswith("#")
        and ("identification" in lines[cut - 1] or "=" * 20 in lines[cut - 1])
    ):
        cut -= 1
    blocks: dict[str, str] = {}
    cur: str | None = None
    for ln in lines[start + 1 :]:
        m = re.match(r"^\s*\[identification\.(\w+)\]\s*$", ln)
        if m:
            cur = m.group(1)
            blocks[cur] = ln + "\n"
        elif ln.lstrip().startswith("[") and not ln.lstrip().startswith("[identification"):
            cur = None
        elif cur is not None:
            blocks[cur] += ln + "\n"
    return "\n".join(lines[:cut]).rstrip("\n") + "\n", {k: v.rstrip("\n") for k, v in blocks.items()}


def airframe_text(base_text: str, base_source: str, results: dict[str, AxisResult], *, forced: list[str]) -> str:
    """The airframe TOML: ``base_text`` with the identified axes (see the module docstring)."""
    text, earlier = _split_identification(base_text)
    for axis, res in results.items():
        f = res.fit
        seg = res.segment
        prov = f"identified: {seg.source} segment {seg.index}, CIFER fit"
        t = f"axes.{axis}"
        text = _set(text, t, "natural_frequency_rad_s", _fmt(f.value("natural_frequency_rad_s")), prov)
        text = _set(text, t, "damping", _fmt(f.value("damping")), prov)
        text = _set(text, t, "dc_gain", _fmt(f.value("dc_gain")), prov)
        for p, v in uncertainty(res).items():
            text = _set(text, f"{t}.uncertainty", p, _fmt(min(v, P_MAX)), "from the identified 95 % intervals")
        if f.servo.kind == "fit":
            text = _set(text, f"{t}.actuator", "servo_bandwidth_rad_s", _fmt(f.value("servo_bandwidth_rad_s")), prov)
    parts = [text.rstrip("\n"), "", "# " + "=" * 94]
    parts.append(MARK)
    parts.append("[identification]")
    parts.append(f"base_airframe = {_toml_str(base_source)}")
    parts.append('method = "composite-window frequency response G = Gry/Gru, CIFER-cost fit, Cramer-Rao bounds"')
    if forced:
        parts.append("forced = true  # written with --force although: " + "; ".join(forced).replace("\n", " "))
    for axis, block in earlier.items():
        if axis not in results:
            parts += ["", block]
    for axis, res in results.items():
        f, seg = res.fit, res.segment
        parts += ["", f"[identification.{axis}]"]
        parts.append(f"log = {_toml_str(seg.source)}")
        parts.append(f"segment = {seg.index}")
        parts.append(f"found_by = {_toml_str(seg.how)}")
        parts.append(f"injection = {_toml_str(seg.injection)}")
        parts.append(f"segment_s = [{_fmt(float(seg.t[0]))}, {_fmt(float(seg.t[-1]))}]")
        parts.append(f"servo = {_toml_str(f.servo.kind)}")
        parts.append("# delay_s below: a flight's transport delay is the scenario's plant.delay_s (no airframe key)")
        parts.append(f"cost_j = {_fmt(f.cost)}")
        parts.append(f"band_hz = [{_fmt(f.band_hz[0])}, {_fmt(f.band_hz[1])}]")
        parts.append(f"points = {f.n_points}")
        for name in f.names:
            lo, hi = f.ci95(name)
            parts.append(
                f"{name} = {{ value = {_fmt(f.value(name))}, ci95 = [{_fmt(lo)}, {_fmt(hi)}], "
                f"cr_pct = {_fmt(f.cr_pct(name))}, insensitivity_pct = {_fmt(f.insens_pct(name))} }}"
            )
        if res.check is not None:
            parts.append(
                f"time_check = {{ tic = {_fmt(res.check.tic)}, held_out = {str(res.check.held_out).lower()} }}"
            )
        parts.append("warnings = [" + ", ".join(_toml_str(w) for w in f.warnings) + "]")
    return "\n".join(parts) + "\n"


def check_airframe(text: str, source: str) -> Airframe:
    """Parse the written text as every command will (raises AirframeError)."""
    return parse_airframe(parse_toml(text, source, what="airframe", error=AirframeError), source)


def report(results: dict[str, AxisResult]) -> dict:
    """The ``--json`` object's ``axes``: the airframe's key names, value and 95 % interval each."""
    out: dict[str, dict] = {}
    for axis, res in results.items():
        f = res.fit
        d: dict = {}
        for name in f.names:
            lo, hi = f.ci95(name)
            d[name] = {
                "value": f.value(name),
                "ci95": [lo, hi],
                "cramer_rao": float(f.cr[f.names.index(name)]),
                "cr_pct": f.cr_pct(name),
                "insensitivity_pct": f.insens_pct(name),
            }
        d["uncertainty"] = uncertainty(res)
        d["servo"] = f.servo.kind
        d["cost_j"] = f.cost
        d["band_hz"] = list(f.band_hz)
        d["points"] = f.n_points
        d["correlation"] = {
            f"{a}~{b}": float(f.correlation[i, j])
            for i, a in enumerate(f.names)
            for j, b in enumerate(f.names)
            if j > i
        }
        d["warnings"] = list(f.warnings)
        d["segment"] = {
            "log": res.segment.source,
            "index": res.segment.index,
            "found_by": res.segment.how,
            "start_s": float(res.segment.t[0]),
            "end_s": float(res.segment.t[-1]),
        }
        if res.check is not None:
            d["time_check"] = {
                "tic": res.check.tic,
                "r2": res.check.r2,
                "rms_rad_s": res.check.rms_rad_s,
                "held_out": res.check.held_out,
            }
        out[axis] = d
    return out


__all__ = ["P_MAX", "PARAM_NAMES", "airframe_text", "check_airframe", "report", "uncertainty"]
