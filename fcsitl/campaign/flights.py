"""From parameter values to flights: each flight's scenario and airframe, N flights as batch inputs.

A flight is ``(airframe, scenario, seed)``: the base airframe and scenario with the flight's
parameter values written in (:mod:`.params`). :class:`FlightBuilder` makes

* one flight's :class:`~fcsitl.scenario.Scenario` and airframe TOML table (what a SITL
  replay flies: :func:`scenario_to_dict` writes the scenario back as TOML data, in SI units, so
  the replay parses exactly the numbers the batch flew);
* N flights' batch inputs (:class:`BatchInputs`): plant data (:func:`fcsitl.plant.batch.lft_plant_params`),
  setpoint, disturbance and noise tables (:func:`fcsitl.plant.core.flight_tables`, the SITL
  plant's own draws from each flight's seed) and gyro biases.

Airframe parameters: a key the airframe parser maps one-to-one onto a field of an axis (found
by probing the parser once) is applied as an array over flights; any other key is applied by
parsing each flight's airframe (slower, about 1 ms per flight, but it needs no code).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_model.axes import ARRAY_ORDER, AXES

from ..airframe import Airframe, parse_airframe
from ..errors import AirframeError
from ..plant.batch import BatchPlantParams, coupled_plant_params, lft_plant_params
from ..plant.core import flight_tables, time_usec
from ..scenario import (
    SWEEP_KEYS,
    AxisPerturbation,
    Scenario,
    ScenarioError,
    n_cycles,
    parse_scenario,
    setpoint_table,
)
from .params import CampaignError, Param

GUST_KINDS = ("gust", "turbulence")


def scenario_to_dict(scn: Scenario) -> dict:
    """The TOML data of a scenario (SI units, every event per axis): ``parse_scenario`` of it
    gives back ``scn`` (tested)."""
    plant: dict = {"model": scn.model, "servo": scn.servo, "delay_s": scn.delay_s, "substeps": scn.substeps}
    for ax in AXES:
        p = scn.perturbation[ax]
        if p.delta is not None:
            plant[ax] = {"delta": [float(x) for x in p.delta]}
        elif p.wn_pct or p.zeta_pct:
            plant[ax] = {"wn_pct": p.wn_pct, "zeta_pct": p.zeta_pct}
    events = []
    for e in scn.events:
        d = {"time_s": e.time_s, "axis": e.axis, "kind": e.kind, "amplitude": e.amplitude}
        if e.kind == "doublet":
            d["width_s"] = e.width_s
        if e.kind in ("gust", "turbulence"):
            d["duration_s"] = e.duration_s
        if e.kind == "turbulence":
            d["bandwidth_rad_s"] = e.bandwidth_rad_s
        events.append(d)
    for sw in scn.sweeps:  # the sysid events (scenario.SWEEP_KEYS)
        events.append({"kind": "sysid", **{k: getattr(sw, k) for k in SWEEP_KEYS if k != "kind"}})
    d = {
        "scenario": {"name": scn.name, "description": scn.description, "duration_s": scn.duration_s, "mode": scn.mode},
        "noise": {"gyro_std_rad_s": scn.gyro_std_rad_s, "gyro_bias_rad_s": dict(scn.gyro_bias_rad_s)},
        "plant": plant,
        "events": events,
    }
    if scn.requirements_table is not None:  # the flight's verdict travels with it (fcsitl sitl judges it)
        d["requirements"] = scn.requirements_table
    return d


@dataclass
class BatchInputs:
    """Everything the batch simulator needs for N flights of one scenario.

    Attributes
    ----------
    scenario : the base scenario (mode, duration, events' timing are shared).
    plant : :class:`~fcsitl.plant.batch.BatchPlantParams`.
    sp : setpoints per cycle, ``(n, 2)`` (roll, pitch) [rad/s or rad] (shared).
    dist : output disturbance per cycle [rad/s], ``(n, 2, N)`` or ``(n, 2)`` when shared.
    noise : gyro noise per cycle [rad/s], ``(n, 2, N)``, or None.
    bias : gyro bias [rad/s], ``(2, N)``.
    seeds : per flight.
    t_s : simulation time of each cycle [s], ``(n,)`` (``time_usec * 1e-6``, as plant.csv).
    """

    scenario: Scenario
    plant: BatchPlantParams
    sp: np.ndarray
    dist: np.ndarray
    noise: np.ndarray | None
    bias: np.ndarray
    seeds: np.ndarray
    t_s: np.ndarray

    @property
    def n_flights(self) -> int:
        return int(self.seeds.shape[0])


def _drop_design_range(raw: dict, path: tuple) -> None:
    """Drop the design range of the key at ``path`` (``servo_bandwidth_range_rad_s`` beside
    ``servo_bandwidth_rad_s``, ``transport_delay_range_s`` beside ``transport_delay_s``): the
    range is the design's statement of the value's uncertainty (µ on the flown plant), which the
    airframe checks contains the nominal value; a flight flies one value, anywhere in the
    campaign's own box, and its plant reads no range."""
    node = raw
    for k in path[:-1]:
        node = node.get(k, {}) if isinstance(node, dict) else {}
    if not isinstance(node, dict):
        return
    key = path[-1]
    for other in list(node):
        if other != key and "_range" in other and other.replace("_range", "", 1) == key:
            del node[other]


def _set(d: dict, path: tuple, value: float) -> None:
    for p in path[:-1]:
        d = d[p]
    d[path[-1]] = value


def _float_leaves(af: Airframe) -> dict[tuple[str, str], float]:
    """(axis, field) -> value of every float field of every axis."""
    out = {}
    for ax, a in af.axes.items():
        for f in dataclasses.fields(a):
            v = getattr(a, f.name)
            if isinstance(v, float):
                out[(ax, f.name)] = v
    return out


class FlightBuilder:
    """Flights of one base airframe and scenario over a list of parameters.

    Parameters
    ----------
    airframe : the base :class:`~fcsitl.airframe.Airframe` (its ``raw`` TOML data is varied).
    scenario : the base scenario.
    params : the campaign's :class:`~.params.Param` list (the columns of the value arrays).
    rate_hz : loop rate [Hz].

    Raises
    ------
    CampaignError
        When a parameter's range gives an invalid airframe or scenario (the parser's message, with
        the parameter named), or conflicts with the scenario (a sampled delta on an axis the
        scenario perturbs by percent; a gust scale without gust events).
    """

    def __init__(self, airframe: Airframe, scenario: Scenario, params: list[Param], rate_hz: float):
        self.af = airframe
        self.scn = scenario
        self.params = list(params)
        self.rate_hz = float(rate_hz)
        self.names = [p.name for p in self.params]
        self.n = n_cycles(scenario, rate_hz)
        kinds = {t.kind for p in self.params for t in p.targets}
        for p in self.params:
            for t in p.targets:
                if t.kind == "delta":
                    ax = t.path[0]
                    pert = scenario.perturbation[ax]
                    if pert.delta is None and (pert.wn_pct or pert.zeta_pct):
                        raise CampaignError(
                            f"parameter {p.name}: the scenario perturbs {ax} by percent "
                            f"(plant.{ax}.wn_pct / zeta_pct); sample delta or use the percentages, not both"
                        )
        if "gust" in kinds and not any(e.kind in GUST_KINDS for e in scenario.events):
            raise CampaignError("parameter gust_scale: the scenario has no gust or turbulence event to scale")
        # airframe keys: probe the parser for a one-to-one field mapping
        self._fast: dict[tuple, tuple[str, str]] = {}
        self._slow = False
        base = _float_leaves(airframe)
        for p in self.params:
            for t in p.targets:
                if t.kind != "airframe":
                    continue
                probe = p.hi if p.hi != _get(airframe.raw, t.path) else p.lo
                if probe == _get(airframe.raw, t.path):
                    probe = probe * 1.5 + 1.0
                if p.integer:
                    probe = int(round(probe))
                raw = copy.deepcopy(airframe.raw)
                _set(raw, t.path, probe)
                _drop_design_range(raw, t.path)
                try:
                    probed = parse_airframe(raw, "probe")
                    changed = {k: v for k, v in _float_leaves(probed).items() if base[k] != v}
                except AirframeError:
                    changed = {}
                    self._slow = True
                    continue
                if not changed and probed.plant != airframe.plant:  # a [plant] key: the coupled plant flies it
                    self._slow = True
                    continue
                if not changed:
                    # e.g. a design weight, or a section the batch plant does not fly: sampling it
                    # would change nothing, so say so instead of reporting flights that ignore it
                    key = ".".join(t.path)
                    raise CampaignError(
                        f"parameter {p.name}: airframe key {key!r} changes no quantity of an axis the flights "
                        "fly (plant, servo, limits, outer loop); it cannot be campaigned"
                    )
                if len(changed) == 1 and next(iter(changed.values())) == float(probe):
                    self._fast[t.path] = next(iter(changed))
                else:
                    self._slow = True
        # the coupled plant (rotor model, second-order servo, gyro path: docs/plant.md) flies when
        # the scenario or a [plant] airframe key needs it; the batch must then fly each flight's
        # CoupledParams (what it cannot vectorize flies flight by flight: plant.batch.ScalarFlights)
        from ..plant.model import uses_legacy

        self._coupled = not uses_legacy(airframe, scenario) or any(
            t.kind == "airframe" and t.path[0] == "plant" for p in self.params for t in p.targets
        )
        # every parameter's range must give a valid airframe and scenario at both ends
        for p in self.params:
            for end in (p.lo, p.hi):
                v = {q.name: (end if q is p else q.value(0.5)) for q in self.params}
                try:
                    af_v = parse_airframe(self.airframe_raw(v), "check")
                    scn_v = self.scenario(v)
                    if self._coupled:
                        self._coupled_plant([af_v], [scn_v])
                except (AirframeError, ScenarioError, ValueError) as e:
                    raise CampaignError(f"parameter {p.name} = {end:g}: {e}") from None
        if self._coupled and not self.params:
            try:
                self._coupled_plant([airframe], [scenario])
            except ValueError as e:
                raise CampaignError(f"scenario {scenario.name}: {e}") from None

    def _coupled_plant(self, afs: list, scns: list) -> BatchPlantParams:
        """Batch data of the coupled plant of each flight (:func:`fcsitl.plant.model.coupled_params`)."""
        from ..errors import FcsitlError
        from ..plant.model import coupled_params

        try:
            flights = [coupled_params(a, s, self.rate_hz) for a, s in zip(afs, scns, strict=True)]
        except FcsitlError as e:
            raise ValueError(str(e)) from None
        return coupled_plant_params(flights, np.array([s.delay_s for s in scns]))

    # -- one flight -------------------------------------------------------------------------
    def scenario(self, v: dict[str, float]) -> Scenario:
        """The flight's scenario for parameter values ``v`` (name -> value)."""
        s = self.scn
        pert = dict(s.perturbation)
        delta: dict[str, list[float] | None] = {
            ax: list(d) if (d := pert[ax].delta) is not None else None for ax in AXES
        }
        delay, std = s.delay_s, s.gyro_std_rad_s
        bias = dict(s.gyro_bias_rad_s)
        gust = 1.0
        for p in self.params:
            x = float(v[p.name])
            for t in p.targets:
                if t.kind == "delta":
                    ax, i = t.path
                    old = delta[ax]
                    dl: list[float] = old if old is not None else [0.0, 0.0, 0.0]
                    dl[i] = x
                    delta[ax] = dl
                elif t.kind == "delay":
                    delay = x
                elif t.kind == "noise":
                    std = x
                elif t.kind == "bias":
                    bias[t.path[0]] = x
                elif t.kind == "gust":
                    gust = x
        for ax in AXES:
            d3 = delta[ax]
            if d3 is not None:
                pert[ax] = AxisPerturbation((d3[0], d3[1], d3[2]))
        events = s.events
        if gust != 1.0:
            events = tuple(
                dataclasses.replace(e, amplitude=e.amplitude * gust) if e.kind in GUST_KINDS else e for e in events
            )
        out = dataclasses.replace(
            s, perturbation=pert, delay_s=delay, gyro_std_rad_s=std, gyro_bias_rad_s=bias, events=events
        )
        if not 0.0 <= out.delay_s <= 1.0:
            raise ScenarioError(f"'plant.delay_s' = {out.delay_s} must be within [0, 1] s")
        return out

    def scenario_dict(self, v: dict[str, float]) -> dict:
        """The flight's scenario as TOML data (what a replay writes)."""
        return scenario_to_dict(self.scenario(v))

    def airframe_raw(self, v: dict[str, float]) -> dict:
        """The flight's airframe as TOML data (the base file with the flight's values; a value the
        flight sets loses its design range, :func:`_drop_design_range`)."""
        raw = copy.deepcopy(self.af.raw)
        for p in self.params:
            for t in p.targets:
                if t.kind == "airframe":
                    _set(raw, t.path, int(v[p.name]) if p.integer else float(v[p.name]))
                    _drop_design_range(raw, t.path)
        return raw

    def airframe(self, v: dict[str, float]) -> Airframe:
        return parse_airframe(self.airframe_raw(v), self.af.source)

    def values(self, row) -> dict[str, float]:
        """name -> value of one row of a value array."""
        return {n: float(x) for n, x in zip(self.names, row, strict=True)}

    # -- N flights --------------------------------------------------------------------------
    def _axes(self, V: np.ndarray) -> dict:
        """axis -> Axis whose varied fields are arrays over the flights."""
        N = V.shape[0]
        col = {p.name: V[:, j] for j, p in enumerate(self.params)}
        if not self._slow:
            fields: dict[str, dict[str, Any]] = {ax: {} for ax in AXES}
            for p in self.params:
                for t in p.targets:
                    if t.kind == "airframe":
                        ax, name = self._fast[t.path]
                        fields[ax][name] = np.asarray(col[p.name], float)
            return {ax: dataclasses.replace(self.af.axis(ax), **fields[ax]) for ax in AXES}
        afs = [self.airframe(self.values(V[i])) for i in range(N)]
        out = {}
        for ax in AXES:
            base = self.af.axis(ax)
            varied: dict[str, Any] = {}
            for fld in dataclasses.fields(base):
                vals = [getattr(a.axis(ax), fld.name) for a in afs]
                if isinstance(getattr(base, fld.name), float) and any(x != getattr(base, fld.name) for x in vals):
                    varied[fld.name] = np.array(vals, float)
            out[ax] = dataclasses.replace(base, **varied)
        return out

    def batch(self, V: np.ndarray, seeds) -> BatchInputs:
        """Batch inputs of the flights ``V`` (N, P) with noise/turbulence seeds ``seeds`` (N,)."""
        V = np.atleast_2d(np.asarray(V, float))
        seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
        N = V.shape[0]
        if seeds.shape[0] != N:
            raise ValueError("one seed per flight")
        scns = [self.scenario(self.values(V[i])) for i in range(N)]
        deltas, percent = {}, {}
        for ax in AXES:
            pe = [s.perturbation[ax] for s in scns]
            if pe[0].delta is None and (pe[0].wn_pct or pe[0].zeta_pct):
                percent[ax] = (pe[0].wn_pct, pe[0].zeta_pct)
            else:
                deltas[ax] = np.array([p.delta if p.delta is not None else (0.0, 0.0, 0.0) for p in pe], float)
        if self._coupled:
            try:
                plant = self._coupled_plant([self.airframe(self.values(V[i])) for i in range(N)], scns)
            except ValueError as e:
                raise CampaignError(str(e)) from None
        else:
            plant = lft_plant_params(
                self._axes(V),
                deltas,
                servo=self.scn.servo,
                delay_s=np.array([s.delay_s for s in scns]),
                percent=percent,
            )
        dist: list[np.ndarray] = []
        noise: list[np.ndarray | None] = []
        shared_dist = not any(e.kind == "turbulence" for e in self.scn.events) and not any(
            t.kind == "gust" for p in self.params for t in p.targets
        )
        for s, seed in zip(scns, seeds, strict=True):
            _, d, nz, _ = flight_tables(
                s, self.rate_hz, int(seed), setpoints=False, disturbance=not shared_dist or not dist
            )
            if d is not None:
                dist.append(d)
            noise.append(nz)
        dist_arr = dist[0] if shared_dist else np.ascontiguousarray(np.stack(dist, -1))
        if all(nz is None for nz in noise):
            noise_arr = None
        else:
            noise_arr = np.ascontiguousarray(
                np.stack([nz if nz is not None else np.zeros((self.n, 2)) for nz in noise], -1)
            )
        bias = np.array([[s.gyro_bias_rad_s[a] for s in scns] for a in ARRAY_ORDER], float)
        t_s = np.array([time_usec(k, self.rate_hz) * 1e-6 for k in range(self.n)])
        return BatchInputs(
            scenario=self.scn,
            plant=plant,
            sp=setpoint_table(self.scn, self.rate_hz),
            dist=dist_arr,
            noise=noise_arr,
            bias=bias,
            seeds=seeds,
            t_s=t_s,
        )


def _get(d: dict, path: tuple):
    for p in path:
        d = d[p]
    return d


def check_scenario(scn: Scenario) -> Scenario:
    """Round-trip a scenario through :func:`scenario_to_dict` and the parser (what a replay does)."""
    return parse_scenario(scenario_to_dict(scn), scn.source)


__all__ = ["BatchInputs", "FlightBuilder", "check_scenario", "scenario_to_dict"]
