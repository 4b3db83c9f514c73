"""The campaign file: what to clear, over which uncertainty, against which requirements (pure).

TOML (docs/campaign.md has the full schema)::

    [campaign]
    name = "clearance"
    flights = 10000            # sampled flights per controller pair (the box's vertices come on top)
    sampling = "sobol"         # or "lhs" (scipy.stats.qmc)
    seed = 1                   # sampling, noise seeds and search
    chunk = 1000               # flights per task
    scenario = "default"       # a shipped scenario or a scenario file (or inline tables, below)
    airframe = "joker3"        # a shipped airframe or an airframe file

    [controllers]              # the pairs to clear: a method (designed once, cached) or two files
    hinf = "hinf"
    mine = ["my_pitch.json", "my_roll.json"]

    [parameters]               # fcsitl.campaign.params
    delta = { scale = 1.0 }

    [requirements]             # fcsitl.requirements
    overshoot_pct = 20.0

    [search]                   # worst-case search per requirement (differential evolution)
    enabled = true
    maxiter = 15
    population = 48

    [replay]                   # SITL replays of the worst cases
    enabled = true

    [crosscheck]               # robstab margin vs the first unstable flight along its direction
    enabled = true

    [figures]                  # figures/*.png (the statistics and summary.json come either way)
    enabled = true

A scenario may also be given inline with the scenario format's own tables (``[scenario]``,
``[noise]``, ``[plant]``, ``[[events]]``) instead of ``campaign.scenario``.

Every key is checked; :class:`~.params.CampaignError` names the key in one line.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from .. import inputs
from ..airframe import load_airframe
from ..errors import FcsitlError
from ..requirements import Requirement, RequirementError, parse_requirements
from ..scenario import ScenarioError, check_gyro_range, load_scenario, parse_scenario
from .params import CampaignError, Param, parse_parameters

METHODS = ("hinf", "lsdp", "mu", "di")
SAMPLINGS = ("sobol", "lhs")
#: the shipped default campaign (``fcsitl campaign`` with no file)
DEFAULT_CONTROLLERS = {m: m for m in METHODS}
DEFAULT_FLIGHTS = 10_000
DEFAULT_PARAMETERS = {
    "delta": {"scale": 1.0},
    "servo_bandwidth_rad_s": [40.0, 80.0],
    "delay_s": [0.0, 0.005],
    "gyro_noise_rad_s": [0.0, 0.002],
    "gyro_bias_rad_s": [-0.005, 0.005],
}
MAX_VERTEX_PARAMS = 16  #: 2^16 vertices at most


@dataclass
class CampaignSpec:
    """A validated campaign (see the module docstring)."""

    name: str
    flights: int
    sampling: str
    seed: int
    chunk: int
    airframe_ref: str
    scenario_ref: str  #: shipped name, file path, or "inline"
    scenario_data: dict | None  #: the inline scenario tables
    controllers: dict[str, object]  #: name -> method name or [pitch file, roll file]
    parameters_tbl: dict
    requirements_tbl: dict | None
    search: dict = field(default_factory=lambda: {"enabled": True, "maxiter": 15, "population": 48})
    replay: dict = field(default_factory=lambda: {"enabled": True})
    crosscheck: dict = field(default_factory=lambda: {"enabled": True})
    figures: dict = field(default_factory=lambda: {"enabled": True})
    source: str = "<default>"
    base_dir: str = "."

    # resolved objects (load())
    def load(self):
        """(airframe, scenario, params, requirements), validated; CampaignError names the key."""
        try:
            af = load_airframe(self._path(self.airframe_ref))
        except FcsitlError as e:
            raise CampaignError(f"campaign.airframe: {e}") from None
        try:
            if self.scenario_data is not None:
                scn = parse_scenario(self.scenario_data, f"{self.source}:inline")
            else:
                scn = load_scenario(self._path(self.scenario_ref))
        except ScenarioError as e:
            raise CampaignError(f"campaign.scenario: {e}") from None
        params = parse_parameters(self.parameters_tbl, af)
        _check_gyro_range(scn, params)
        try:
            reqs = parse_requirements(self.requirements_tbl)
        except RequirementError as e:
            raise CampaignError(str(e)) from None
        return af, scn, params, reqs

    def _path(self, ref: str) -> str:
        """A file reference relative to the campaign file's folder (shipped names unchanged)."""
        p = Path(ref)
        if p.is_absolute() or "/" not in ref and not ref.endswith(".toml") and not ref.endswith(".json"):
            return ref
        return str(Path(self.base_dir) / p)

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "flights": self.flights,
            "sampling": self.sampling,
            "seed": self.seed,
            "chunk": self.chunk,
            "airframe": self.airframe_ref,
            "scenario": self.scenario_ref,
            "scenario_data": self.scenario_data,
            "controllers": self.controllers,
            "parameters": self.parameters_tbl,
            "requirements": self.requirements_tbl,
            "search": self.search,
            "replay": self.replay,
            "crosscheck": self.crosscheck,
            "figures": self.figures,
            "source": self.source,
            "base_dir": self.base_dir,
        }

    @classmethod
    def from_dict(cls, d: dict) -> CampaignSpec:
        return cls(
            name=d["name"],
            flights=d["flights"],
            sampling=d["sampling"],
            seed=d["seed"],
            chunk=d["chunk"],
            airframe_ref=d["airframe"],
            scenario_ref=d["scenario"],
            scenario_data=d["scenario_data"],
            controllers=d["controllers"],
            parameters_tbl=d["parameters"],
            requirements_tbl=d["requirements"],
            search=d["search"],
            replay=d["replay"],
            crosscheck=d.get("crosscheck", {"enabled": True}),
            figures=d.get("figures", {"enabled": True}),
            source=d["source"],
            base_dir=d["base_dir"],
        )

    def digest(self) -> str:
        """Hash of everything that decides the flights and their results (the figures do not: a
        campaign resumed with or without them is the same campaign, and so are folders written
        before the ``figures`` table existed)."""
        d = {k: v for k, v in self.as_dict().items() if k != "figures"}
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


def _check_keys(tbl: dict, allowed: set, where: str) -> None:
    for k in tbl:
        if k not in allowed:
            raise CampaignError(
                f"unknown key '{where}{k}' (allowed: {', '.join(sorted(allowed))})" if where else f"unknown key '{k}'"
            )


def _int(tbl: dict, key: str, where: str, default: int, *, lo: int, hi: int | None = None) -> int:
    v = tbl.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and math.isfinite(v) and v == int(v):
            v = int(v)
        else:
            raise CampaignError(f"'{where}{key}' must be a whole number, got {v!r}")
    if v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise CampaignError(f"'{where}{key}' must be {rng}, got {v}")
    return int(v)


def _bool(tbl: dict, key: str, where: str, default: bool) -> bool:
    v = tbl.get(key, default)
    if not isinstance(v, bool):
        raise CampaignError(f"'{where}{key}' must be true or false, got {v!r}")
    return v


def _controllers(tbl, where: str = "controllers") -> dict[str, object]:
    if not isinstance(tbl, dict) or not tbl:
        raise CampaignError(f"'{where}' must be a table of name = method or [pitch file, roll file]")
    out: dict[str, object] = {}
    for name, v in tbl.items():
        w = f"{where}.{name}"
        if isinstance(v, str):
            if v not in METHODS:
                import difflib

                close = difflib.get_close_matches(str(v).lower(), list(METHODS), n=1, cutoff=0.5)
                hint = f"; did you mean {close[0]}?" if close else ""
                raise CampaignError(
                    f"'{w}': unknown method {v!r} (methods: {', '.join(METHODS)}; or give two files){hint}"
                )
            out[name] = v
        elif isinstance(v, list) and v and all(isinstance(x, str) for x in v):
            out[name] = list(v)
        else:
            raise CampaignError(f"'{w}' must be a method name or a list of coefficient files, got {v!r}")
    return out


def parse_campaign(data: dict, source: str = "<dict>", base_dir: str = ".") -> CampaignSpec:
    """Validate a parsed campaign file (see the module docstring)."""
    if not isinstance(data, dict):
        raise CampaignError("a campaign must be a TOML table")
    inline = {"scenario", "noise", "plant", "events"}
    _check_keys(
        data,
        {"campaign", "controllers", "parameters", "requirements", "search", "replay", "crosscheck", "figures"} | inline,
        "",
    )
    c = data.get("campaign", {})
    if not isinstance(c, dict):
        raise CampaignError("'campaign' must be a table")
    w = "campaign."
    _check_keys(c, {"name", "flights", "sampling", "seed", "chunk", "scenario", "airframe"}, w)
    name = c.get("name", "campaign")
    if not isinstance(name, str) or not name or "/" in name:
        raise CampaignError(f"'campaign.name' must be a non-empty name without '/', got {name!r}")
    flights = _int(c, "flights", w, DEFAULT_FLIGHTS, lo=0, hi=10_000_000)
    sampling = c.get("sampling", "sobol")
    if sampling not in SAMPLINGS:
        raise CampaignError(f"'campaign.sampling' must be one of {', '.join(SAMPLINGS)}, got {sampling!r}")
    seed = _int(c, "seed", w, 1, lo=0, hi=2**32 - 1)
    chunk = _int(c, "chunk", w, 1000, lo=1, hi=100_000)
    scn_inline = {k: data[k] for k in inline if k in data}
    if scn_inline and "scenario" in c:
        raise CampaignError("give the scenario either as 'campaign.scenario' or as inline tables, not both")
    scenario_ref = c.get("scenario", "default") if not scn_inline else "inline"
    if not isinstance(scenario_ref, str):
        raise CampaignError(f"'campaign.scenario' must be a shipped scenario name or a file, got {scenario_ref!r}")
    airframe_ref = c.get("airframe", "joker3")
    if not isinstance(airframe_ref, str):
        raise CampaignError(f"'campaign.airframe' must be a shipped airframe name or a file, got {airframe_ref!r}")
    controllers = _controllers(data.get("controllers", DEFAULT_CONTROLLERS))
    params = data.get("parameters", DEFAULT_PARAMETERS)
    if not isinstance(params, dict):
        raise CampaignError("'parameters' must be a table")
    reqs = data.get("requirements")
    if reqs is not None and not isinstance(reqs, dict):
        raise CampaignError("'requirements' must be a table")
    s = data.get("search", {})
    if not isinstance(s, dict):
        raise CampaignError("'search' must be a table")
    _check_keys(s, {"enabled", "maxiter", "population"}, "search.")
    search = {
        "enabled": _bool(s, "enabled", "search.", True),
        "maxiter": _int(s, "maxiter", "search.", 15, lo=1, hi=10_000),
        "population": _int(s, "population", "search.", 48, lo=5, hi=100_000),
    }
    r = data.get("replay", {})
    if not isinstance(r, dict):
        raise CampaignError("'replay' must be a table")
    _check_keys(r, {"enabled"}, "replay.")
    replay = {"enabled": _bool(r, "enabled", "replay.", True)}
    x = data.get("crosscheck", {})
    if not isinstance(x, dict):
        raise CampaignError("'crosscheck' must be a table")
    _check_keys(x, {"enabled"}, "crosscheck.")
    crosscheck = {"enabled": _bool(x, "enabled", "crosscheck.", True)}
    g = data.get("figures", {})
    if not isinstance(g, dict):
        raise CampaignError("'figures' must be a table")
    _check_keys(g, {"enabled"}, "figures.")
    figures = {"enabled": _bool(g, "enabled", "figures.", True)}
    spec = CampaignSpec(
        name=name,
        flights=flights,
        sampling=sampling,
        seed=seed,
        chunk=chunk,
        airframe_ref=airframe_ref,
        scenario_ref=scenario_ref,
        scenario_data=scn_inline or None,
        controllers=controllers,
        parameters_tbl=params,
        requirements_tbl=reqs,
        search=search,
        replay=replay,
        crosscheck=crosscheck,
        figures=figures,
        source=source,
        base_dir=base_dir,
    )
    return spec


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign file (read by the input rules of :mod:`fcsitl.inputs`).

    Raises
    ------
    CampaignError
        One line naming the file and the key.
    """
    p = Path(path)
    data = inputs.read_toml(p, what="campaign file", error=CampaignError)
    try:
        return parse_campaign(data, str(p), str(p.parent))
    except CampaignError as e:
        raise CampaignError(f"{p}: {e}") from None


def _check_gyro_range(scn, params: list[Param]) -> None:
    """The scenario's gyro noise and bias, at the extremes of their campaign ranges, within the
    firmware's gyro validation limit (:func:`fcsitl.scenario.check_gyro_range`)."""
    from firmware_model.link.contract import MAX_RATE_RAD_S

    std, bias = scn.gyro_std_rad_s, dict(scn.gyro_bias_rad_s)
    for p in params:
        for t in p.targets:
            if t.kind == "noise":
                std = max(abs(p.lo), abs(p.hi))
            elif t.kind == "bias":
                bias[t.path[0]] = max(abs(p.lo), abs(p.hi))
    try:
        check_gyro_range(scn, MAX_RATE_RAD_S)
        check_gyro_range(replace(scn, gyro_std_rad_s=std, gyro_bias_rad_s=bias), MAX_RATE_RAD_S)
    except ScenarioError as e:
        raise CampaignError(f"campaign.scenario and parameters: {e}") from None


def check_vertices(params: list[Param]) -> None:
    if len(params) > MAX_VERTEX_PARAMS:
        raise CampaignError(
            f"'parameters': {len(params)} parameters have 2^{len(params)} box vertices; at most {MAX_VERTEX_PARAMS}"
        )


__all__ = ["CampaignSpec", "Requirement", "check_vertices", "load_campaign", "parse_campaign"]
