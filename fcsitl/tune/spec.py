"""The ``[tune]`` table of a campaign file: what is tunable, its bounds and the loop's budget (pure).

TOML (docs/tune.md)::

    [tune]
    method = "pid"            # the method tuned (the command's --method wins when both are given)
    style = "px4"             # pid: px4 or ardupilot
    plant = "flown"           # the plant the start design is tuned by its rule on: flown or design
    flights = 64              # sampled flights of each outer iteration's campaign (+ the box's vertices)
    evaluations = 30          # objective evaluations per outer iteration (the optimiser's budget)
    max_outer = 4             # outer iterations at most (--max-outer wins)
    max_vertices = 16         # box vertices in the starting model set (a fixed subset when 2^P is larger)
    added_per_iteration = 4   # worst failing feasible flights added to the model set per campaign
    actuator_weight = 0.05    # weight of the summary term (mean peak actuator command)
    search = true             # the outer campaigns' worst-case search
    baseline = true           # fly the start pair on the final campaign's flights too (the comparison)
    [tune.pid]                # gain = [lo, hi]: tuned on each axis, within [lo, hi]
    K = [1.0, 10.0]

Every key is checked; :class:`TuneError` names it in one line.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import FcsitlError

#: the methods ``fcsitl tune`` knows, and those with tunables in this version
METHODS = ("hinf", "lsdp", "mu", "pid")
STYLES = ("px4", "ardupilot")
PLANTS = ("flown", "design")
#: the tunable keys of each PID style (the law's generic keys, firmware_model.lawspec) and their
#: domain: what the law accepts (>= 0; filter corners below the Nyquist frequency, checked at run time)
PID_KEYS = {
    "px4": ("P", "I", "D", "FF", "K", "INT_LIM", "DGYRO_CUTOFF"),
    "ardupilot": ("P", "I", "D", "FF", "IMAX", "ILMI", "FLTT", "FLTE", "FLTD"),
}
#: the default tunables (the rule-tuned start is clipped into them)
PID_DEFAULTS = {
    "px4": {"K": (1.0, 10.0), "I": (0.05, 1.0), "FF": (0.0, 0.5)},
    "ardupilot": {"P": (0.2, 4.0), "I": (0.1, 3.0), "D": (0.0, 0.3), "FF": (0.5, 1.5)},
}
#: why the robust methods have no tunables yet (the design entry exposes no weight parameters)
NO_TUNABLES = {
    "hinf": "the H-infinity design takes its weights from the airframe file (wp, wu), not as parameters",
    "lsdp": "the LSDP design takes its shaping weights from the airframe file (w1, w2)",
    "mu": "the mu design takes its weights from the airframe file",
}
SCALARS = {
    "flights": (64, 0, 1_000_000),
    "evaluations": (30, 1, 100_000),
    "max_outer": (4, 1, 100),
    "max_vertices": (16, 0, 4096),
    "added_per_iteration": (4, 1, 1000),
}


class TuneError(FcsitlError):
    """A bad ``[tune]`` table or option (one line naming the key)."""


@dataclass
class TuneSpec:
    """A validated ``[tune]`` table."""

    method: str = "pid"
    style: str = "px4"
    plant: str = "flown"
    flights: int = 64
    evaluations: int = 30
    max_outer: int = 4
    max_vertices: int = 16
    added_per_iteration: int = 4
    actuator_weight: float = 0.05
    search: bool = True
    baseline: bool = True
    tunables: dict[str, tuple[float, float]] = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["tunables"] = {k: list(v) for k, v in self.tunables.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TuneSpec:
        return cls(**{**d, "tunables": {k: (float(a), float(b)) for k, (a, b) in d["tunables"].items()}})


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def parse_tune(tbl: dict | None, method: str | None = None, style: str | None = None) -> TuneSpec:
    """Validate a ``[tune]`` table (None: the defaults); ``method`` / ``style``: the command's options."""
    tbl = {} if tbl is None else tbl
    if not isinstance(tbl, dict):
        raise TuneError("'tune' must be a table")
    allowed = {"method", "style", "plant", "actuator_weight", "search", "baseline", "pid", *SCALARS, *NO_TUNABLES}
    for k in tbl:
        if k not in allowed:
            raise TuneError(f"unknown key 'tune.{k}' (allowed: {', '.join(sorted(allowed))})")
    m = method or tbl.get("method", "pid")
    if m not in METHODS:
        raise TuneError(f"'tune.method' / --method: unknown method {m!r} (choose one of {', '.join(METHODS)})")
    if m in NO_TUNABLES or any(k in tbl for k in NO_TUNABLES):
        bad = m if m in NO_TUNABLES else next(k for k in NO_TUNABLES if k in tbl)
        raise TuneError(f"method {bad}: no tunable parameter in this version ({NO_TUNABLES[bad]}); tune pid")
    st = style or tbl.get("style", "px4")
    if st not in STYLES:
        raise TuneError(f"'tune.style' / --style: unknown style {st!r} (choose one of {', '.join(STYLES)})")
    plant = tbl.get("plant", "flown")
    if plant not in PLANTS:
        raise TuneError(f"'tune.plant' must be one of {', '.join(PLANTS)}, got {plant!r}")
    out = TuneSpec(method=m, style=st, plant=plant)
    for k, (default, lo, hi) in SCALARS.items():
        v = tbl.get(k, default)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise TuneError(f"'tune.{k}' must be a whole number in [{lo}, {hi}], got {v!r}")
        setattr(out, k, int(v))
    w = tbl.get("actuator_weight", 0.05)
    if not _number(w) or w < 0:
        raise TuneError(f"'tune.actuator_weight' must be a number >= 0, got {w!r}")
    out.actuator_weight = float(w)
    s = tbl.get("search", True)
    if not isinstance(s, bool):
        raise TuneError(f"'tune.search' must be true or false, got {s!r}")
    out.search = s
    b = tbl.get("baseline", True)
    if not isinstance(b, bool):
        raise TuneError(f"'tune.baseline' must be true or false, got {b!r}")
    out.baseline = b
    out.tunables = _pid_tunables(tbl.get("pid"), st)
    return out


def _pid_tunables(tbl, style: str) -> dict[str, tuple[float, float]]:
    if tbl is None:
        return dict(PID_DEFAULTS[style])
    if not isinstance(tbl, dict):
        raise TuneError("'tune.pid' must be a table of gain = [lo, hi]")
    if not tbl:
        raise TuneError("'tune.pid' is empty: name at least one gain to tune (method pid without tunables)")
    keys = PID_KEYS[style]
    out = {}
    for k, v in tbl.items():
        where = f"tune.pid.{k}"
        if k not in keys:
            raise TuneError(f"unknown key '{where}': not a {style} gain (tunable: {', '.join(keys)})")
        if not (isinstance(v, list) and len(v) == 2 and all(_number(x) for x in v)):
            raise TuneError(f"'{where}' must be [lo, hi] (two numbers), got {v!r}")
        lo, hi = float(v[0]), float(v[1])
        if lo < 0:
            raise TuneError(f"'{where}': the law's gains are >= 0, got lo = {lo:g}")
        if not lo < hi:
            raise TuneError(f"'{where}': bounds reversed or empty (lo {lo:g} >= hi {hi:g})")
        if style == "px4" and k == "K" and lo <= 0:
            raise TuneError(f"'{where}': K must be > 0 (MC_*RATE_K), got lo = {lo:g}")
        out[k] = (lo, hi)
    return out


def load_tune(path: str | Path | None, method: str | None = None, style: str | None = None):
    """(campaign spec, tune spec) of a campaign file with a ``[tune]`` table (None: the shipped default
    campaign). Raises :class:`TuneError` or :class:`fcsitl.campaign.params.CampaignError`, one line."""
    from .. import inputs
    from ..campaign.params import CampaignError
    from ..campaign.spec import parse_campaign

    if path is None:
        return parse_campaign({}, "<default campaign>"), parse_tune(None, method, style)
    p = Path(path)
    data = inputs.read_toml(p, what="campaign file", error=TuneError)
    tbl = data.pop("tune", None)
    try:
        tune = parse_tune(tbl, method, style)
    except TuneError as e:
        raise TuneError(f"{p}: {e}") from None
    data.setdefault("controllers", {"tuned": "hinf"})  # replaced by the tuned pair; skips the default four
    try:
        camp = parse_campaign(data, str(p), str(p.parent))
    except CampaignError as e:
        raise TuneError(f"{p}: {e}") from None
    return camp, tune


__all__ = ["METHODS", "PID_KEYS", "TuneError", "TuneSpec", "load_tune", "parse_tune"]
