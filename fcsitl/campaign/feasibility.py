"""Controller-independent floors: which requirement no controller can meet, and where (pure).

Some failures of a campaign are not the controller's. Before flying, :func:`assess` compares each
requirement's bound with a *floor* that holds for every controller the firmware can fly, given
the scenario, the airframe and the campaign's parameter box, and returns one :class:`Floor` per
requirement x axis x cause: its value over the box, whether (and on which part of the box) the
requirement is infeasible, and the argument in one line. :func:`infeasible_flights` marks the
flights of a plan that lie in an infeasible region, so a pass fraction can be stated over the
feasible part (``pass_fraction_feasible``) beside the whole box's.

The floors (rate mode; in attitude mode the gyro bias is corrected by the outer loop, which
regulates the true attitude, so only the command floors apply):

``gyro_bias_band`` (rigorous over the region, in steady state)
    The loop regulates the *measured* rate ``x + d + b``. In steady state an LTI loop holds the
    true rate at ``T0 (r - b)`` (``T0`` its DC gain from the setpoint), so after a step ``A`` the
    error is ``(T0 - 1) A - T0 b``; on a pair of flights with biases ``+b`` and ``-b`` the worse
    of the two is ``|T0 - 1| |A| + |T0| |b| >= min(|A|, |b|)``, whatever ``T0``: no controller
    settles both inside the 2 % band ``0.02 |A|`` once ``|b|`` reaches it, and a controller with
    integral action (``T0 = 1``) misses it on every such flight. After a disturbance step ``D``
    (``r = 0``) the same argument gives ``|S0| |D| + |1 - S0| |b| >= min(|D|, |b|)`` against the
    10 % recovery band ``0.1 |D|``. ``final_error`` is bounded below the same way by ``|b|``. The
    region ``|b| >= band`` of a box that holds both signs can therefore not be cleared by any
    controller; the floor assumes the window is long enough for the loop to reach its steady
    state (a slow loop may cross the band by chance at the window's end).
``command_limit`` (rigorous, per flight)
    Holding a true rate ``A - b`` needs the steady command ``|A - b| k / K`` (``K`` the airframe's
    DC gain, ``k = 1 + pk dk`` the LFT's stiffness); cancelling a disturbance step ``D`` on the
    rate needs ``|D| k / K``. Above the ``peak_actuator`` bound that requirement fails whatever
    the controller; above the deflection limit the step or the disturbance cannot be held at all
    (settling and recovery then fail too).
``slew_time`` (rigorous lower bound, box-wide)
    A command that starts at rest and moves at most ``S`` per second (the servo slew limit) and
    stays within the deflection limit: the rate response to it is bounded by
    ``integral |h(t - s)| min(S (s - tau)+, u_max) ds`` (``h`` the rate model's impulse response,
    ``tau`` the transport plus the loop's computation delay). The first time that bound reaches
    ``98 %`` of the step is a floor on the settling time; reported at the fastest corner of the box
    (largest slew, smallest delay, the ``dm, dc, dk`` vertex that reaches soonest).
``delay_bandwidth`` (a loop-shape bound, box-wide; never used to exclude flights)
    Recovering to 10 % within ``t`` takes a crossover of about ``ln(10) / t`` (a first-order loop);
    a loop whose other parts give at most -90 deg at crossover keeps a 45 deg phase margin only
    below the frequency where the total delay and the servo lag cost 45 deg:
    ``w tau_total + atan(w / w_servo) = pi / 4`` (``tau_total`` = transport + one sample + half a
    sample of zero-order hold). Reported at the slowest corner (largest delay, lowest servo
    bandwidth) as a bound, flagged only when the required crossover is above it.

Every floor is returned, feasible or not, so a report can show how far each requirement is from
its physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model.axes import AXES

from ..requirements import RECOVERY_BAND, SETTLE_BAND, scenario_windows

#: the causes a floor can have (docstring above)
KINDS = ("gyro_bias_band", "command_limit", "slew_time", "delay_bandwidth")


@dataclass(frozen=True)
class Floor:
    """One requirement x axis x cause: the controller-independent floor against the bound.

    ``floor``: the floor's worst value over the box (the metric's unit; ``inf`` never settles);
    ``bound``: the requirement's bound on that axis; ``infeasible``: the floor is beyond the bound
    somewhere in the box; ``fraction``: the share of the plan's flights where it is (without a
    plan: of the box's volume for a per-flight floor, 1 or 0 for a box-wide one, None for a
    loop-shape estimate); ``region``: parameter name -> list of [lo, hi] intervals where it is (empty when
    nowhere, ``{"box": ...}`` when the whole box is); ``rigorous``: the floor holds for every
    controller (False: a loop-shape estimate, reported only); ``reason``: one line.
    """

    requirement: str
    axis: str
    kind: str
    floor: float
    bound: float
    unit: str
    infeasible: bool
    rigorous: bool
    reason: str
    region: dict = field(default_factory=dict)
    fraction: float | None = None
    #: how a flight is tested against this floor (:func:`infeasible_flights`): ``bias`` (``|b| >=
    #: threshold``, ``> threshold`` when ``strict``), ``step`` / ``dist`` (the steady command that
    #: event needs ``> threshold``), ``box`` (every flight)
    test: str = "box"
    threshold: float = math.inf
    strict: bool = False

    def as_json(self) -> dict:
        def num(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "requirement": self.requirement,
            "axis": self.axis,
            "kind": self.kind,
            "floor": num(self.floor),
            "bound": num(self.bound),
            "unit": self.unit,
            "infeasible": self.infeasible,
            "rigorous": self.rigorous,
            "fraction": num(self.fraction),
            "region": self.region,
            "reason": self.reason,
        }

    def line(self) -> str:
        """The one-line statement a campaign prints on stderr for an infeasible floor."""
        where = "the whole box" if "box" in self.region else _region_text(self.region)
        share = "" if self.fraction is None else f" ({100 * self.fraction:.1f} % of the flights)"
        return f"infeasible for any controller: {self.requirement} on {self.axis} where {where}{share}: {self.reason}"


def _region_text(region: dict) -> str:
    parts = []
    for name, ivs in region.items():
        parts.append(" or ".join(f"{name} in [{lo:.6g}, {hi:.6g}]" for lo, hi in ivs))
    return "; ".join(parts) if parts else "nowhere"


# --------------------------------------------------------------------------- the box
@dataclass(frozen=True)
class _Axis:
    """Per-flight (or per-corner) values of what the floors depend on, for one axis."""

    bias: np.ndarray  # gyro bias [rad/s]
    k: np.ndarray  # LFT stiffness 1 + pk dk [-]
    dm: np.ndarray
    dc: np.ndarray
    dk: np.ndarray
    slew: np.ndarray  # [normalized/s]
    servo_bw: np.ndarray  # [rad/s]
    delay: np.ndarray  # transport delay [s]


def _targets(params) -> dict:
    """(kind, path) -> parameter index."""
    out = {}
    for i, p in enumerate(params):
        for t in p.targets:
            out[(t.kind, tuple(t.path))] = i
    return out


def _axis_values(ax: str, params, V: np.ndarray, scn, af) -> _Axis:
    """The floors' inputs for axis ``ax`` at the parameter values ``V`` (N, P)."""
    n = V.shape[0]
    tg = _targets(params)
    axis = af.axis(ax)

    def col(key, base):
        i = tg.get(key)
        return V[:, i].astype(float) if i is not None else np.full(n, float(base))

    bias = col(("bias", (ax,)), scn.gyro_bias_rad_s.get(ax, 0.0))
    pert = scn.perturbation.get(ax)
    base_delta = pert.delta if pert is not None and pert.delta is not None else (0.0, 0.0, 0.0)
    dm, dc, dk = (col(("delta", (ax, i)), base_delta[i]) for i in range(3))
    slew = col(("airframe", ("axes", ax, "actuator", "rate_limit_per_s")), axis.u_rate_limit)
    servo_bw = col(("airframe", ("axes", ax, "actuator", "servo_bandwidth_rad_s")), axis.servo_bandwidth)
    delay = col(("delay", ()), scn.delay_s)
    return _Axis(bias, 1.0 + axis.pk * dk, dm, dc, dk, slew, servo_bw, delay)


def _corners(params) -> np.ndarray:
    """Every vertex of the box (2^P, P) in parameter values (P <= 16, as the campaign's vertices)."""
    lo = np.array([p.lo for p in params], float)
    hi = np.array([p.hi for p in params], float)
    P = len(params)
    if P == 0:
        return np.zeros((1, 0))
    bits = (np.arange(2**P)[:, None] >> np.arange(P)[None, :]) & 1
    return np.where(bits == 1, hi, lo)


def _box_points(params) -> np.ndarray:
    """The box's vertices, and each again with every gyro bias at its value nearest zero: the
    floors are monotonic in every parameter but ``|b|``, whose extremes are the ends and zero."""
    C = _corners(params)
    near0 = C.copy()
    for i, p in enumerate(params):
        if any(t.kind == "bias" for t in p.targets):
            near0[:, i] = min(max(0.0, p.lo), p.hi)
    return np.concatenate([C, near0])


def _bias_param(ax: str, params):
    tg = _targets(params)
    i = tg.get(("bias", (ax,)))
    return (i, params[i]) if i is not None else (None, None)


def _bias_region(name: str, lo: float, hi: float, band: float) -> list[list[float]]:
    """The intervals of [lo, hi] where |b| >= band."""
    out = []
    if lo <= -band:
        out.append([lo, min(hi, -band)])
    if hi >= band:
        out.append([max(lo, band), hi])
    return out


# --------------------------------------------------------------------------- the floors
def _req_bound(req, ax: str) -> float | None:
    if ax not in req.bounds or req.name == "stability":
        return None
    return float(req.bounds[ax])


def _bias_floors(reqs, ax, windows, params, vals: _Axis, n_total) -> list[Floor]:
    out = []
    w = windows[ax]
    i, p = _bias_param(ax, params)
    bmax = float(np.max(np.abs(vals.bias))) if vals.bias.size else 0.0
    cases = []
    if w.step is not None:
        A = abs(w.step[2])
        cases.append(("settling_time_s", SETTLE_BAND * A, f"the 2 % band of the {A:g} rad/s step"))
        cases.append(("final_error", None, ""))
    if w.dist is not None:
        D = abs(w.dist[1])
        cases.append(("recovery_s", RECOVERY_BAND * D, f"the 10 % band of the {D:g} rad/s disturbance step"))
    for req in reqs:
        for metric, band, what in cases:
            if req.metric != metric:
                continue
            bound = _req_bound(req, ax)
            if bound is None:
                continue
            if metric == "final_error":
                floor = bmax
                band_eff = bound  # |final error| >= |b| > bound
                unit = "rad/s"
            else:
                floor = math.inf if bmax >= band else 0.0
                band_eff = band
                unit = "s"
            infeasible = bmax > bound if metric == "final_error" else bmax >= band_eff
            region: dict = {}
            frac: float | None = 0.0
            if infeasible and p is not None:
                ivs = _bias_region(p.name, p.lo, p.hi, band_eff)
                region = {p.name: ivs}
                if n_total is None:  # the box's volume (the parameter is uniform over its range)
                    frac = sum(b - a for a, b in ivs) / (p.hi - p.lo) if p.hi > p.lo else 1.0
                else:
                    frac = float(np.mean(np.abs(vals.bias) >= band_eff))
            elif infeasible:
                region = {"box": "the scenario's gyro bias"}
                frac = 1.0
            reason = (
                f"the loop regulates the measured rate, so in steady state the true rate sits off by the gyro "
                f"bias (up to {bmax:.4g} rad/s; no controller settles both +b and -b, one with integral action "
                f"neither) against {what or 'the bound'} ({band_eff:.4g} rad/s)"
            )
            strict = metric == "final_error"
            out.append(
                Floor(
                    req.name,
                    ax,
                    "gyro_bias_band",
                    floor,
                    bound,
                    unit,
                    bool(infeasible),
                    True,
                    reason,
                    region,
                    frac,
                    test="bias",
                    threshold=band_eff,
                    strict=strict,
                )
            )
    return out


def _command_floors(reqs, ax, windows, af, vals: _Axis) -> list[Floor]:
    axis = af.axis(ax)
    w = windows[ax]
    lim = min(abs(axis.u_min), abs(axis.u_max))
    needs = []  # (source, what, command (N,))
    if w.step is not None:
        needs.append(("step", f"holding the {abs(w.step[2]):g} rad/s step", _needed_command("step", w, axis, vals)))
    if w.dist is not None:
        needs.append(
            (
                "dist",
                f"cancelling the {abs(w.dist[1]):g} rad/s disturbance step",
                _needed_command("dist", w, axis, vals),
            )
        )
    out = []
    for source, what, u in needs:
        umax = float(np.max(u)) if u.size else 0.0
        for req in reqs:
            bound = _req_bound(req, ax)
            if bound is None:
                continue
            if req.metric == "peak_actuator":
                infeasible = umax > bound
            elif req.metric in ("settling_time_s", "recovery_s", "overshoot_pct"):
                infeasible = umax > lim
                if not infeasible:
                    continue  # within the deflection limit: no floor on these
            else:
                continue
            threshold = bound if req.metric == "peak_actuator" else lim
            region = {"box": "the stiffest corner"} if infeasible else {}
            frac = float(np.mean(u > threshold)) if u.size else 0.0
            reason = (
                f"{what} needs a steady command of up to {umax:.4g} (k/K), "
                f"against {'the bound' if req.metric == 'peak_actuator' else 'the deflection limit'} "
                f"{bound if req.metric == 'peak_actuator' else lim:.4g}"
            )
            out.append(
                Floor(
                    req.name,
                    ax,
                    "command_limit",
                    umax if req.metric == "peak_actuator" else (math.inf if infeasible else 0.0),
                    bound,
                    req.unit,
                    bool(infeasible),
                    True,
                    reason,
                    region,
                    frac if infeasible else 0.0,
                    test=source,
                    threshold=threshold,
                    strict=True,
                )
            )
    return out


def _needed_command(source: str, w, axis, vals: _Axis) -> np.ndarray:
    """The steady command [normalized] that holds the step (``step``: a true rate ``|A| - |b|``) or
    cancels the disturbance step (``dist``), per flight."""
    if source == "step":
        return np.maximum(abs(w.step[2]) - np.abs(vals.bias), 0.0) * vals.k / axis.dc_gain
    return abs(w.dist[1]) * vals.k / axis.dc_gain


def reach_time_floor(
    wn: float,
    zeta: float,
    dc_gain: float,
    k: float,
    m_scale: float,
    c_scale: float,
    target: float,
    slew: float,
    u_max: float,
    delay_s: float,
    horizon_s: float,
    dt: float = 2.5e-4,
) -> float:
    """The earliest time [s] at which the rate can reach ``target`` [rad/s] from rest, for any
    command that starts at 0, moves at most ``slew`` [1/s] and stays within ``u_max``, delayed by
    ``delay_s``: the first ``t`` with ``integral_0^t |h(t - s)| min(slew (s - delay)+, u_max) ds >=
    target``, ``h`` the impulse response of ``K / (m s^2 + c s + k)`` with ``m = m_scale / wn^2``,
    ``c = c_scale 2 zeta / wn`` (the LFT's perturbed mass and damping). ``inf`` if not within
    ``horizon_s``. A rigorous floor on the settling time (the bound exceeds any admissible response)."""
    from scipy.signal import fftconvolve, impulse, lti

    m = m_scale / wn**2
    c = c_scale * 2.0 * zeta / wn
    t = np.arange(0.0, horizon_s + dt, dt)
    _, h = impulse(lti([dc_gain], [m, c, k]), T=t)
    u = np.minimum(slew * np.maximum(t - delay_s, 0.0), u_max)
    bound = fftconvolve(np.abs(h), u)[: t.size] * dt
    hit = np.nonzero(bound >= target)[0]
    return float(t[hit[0]]) if hit.size else math.inf


def _slew_floors(reqs, ax, windows, params, scn, af) -> list[Floor]:
    w = windows[ax]
    if w.step is None:
        return []
    reqs = [r for r in reqs if r.metric == "settling_time_s" and _req_bound(r, ax) is not None]
    if not reqs:
        return []
    axis = af.axis(ax)
    C = _corners(params)
    cv = _axis_values(ax, params, C, scn, af)
    A = abs(w.step[2])
    lim = min(abs(axis.u_min), abs(axis.u_max))
    compute = 1.0 / af.loop_rate_hz  # one sample of computation before the command leaves
    best = math.inf
    slew = float(np.max(cv.slew))
    delay = float(np.min(cv.delay)) + compute
    seen = set()
    for j in range(C.shape[0]):
        key = (float(cv.dm[j]), float(cv.dc[j]), float(cv.dk[j]), float(cv.bias[j]))
        if key in seen:
            continue
        seen.add(key)
        target = (1.0 - SETTLE_BAND) * A - abs(cv.bias[j])
        if target <= 0:
            best = 0.0
            continue
        t = reach_time_floor(
            axis.wn,
            axis.zeta,
            axis.dc_gain,
            float(cv.k[j]),
            1.0 + axis.pm * key[0],
            1.0 + axis.pc * key[1],
            target,
            slew,
            lim,
            delay,
            horizon_s=max(0.5, w.step[3] - w.step[1]),
        )
        best = min(best, t)
    out = []
    for req in reqs:
        bound = _req_bound(req, ax)
        assert bound is not None  # reqs were filtered on it above
        reason = (
            f"a command slewing at most {slew:g}/s within +-{lim:g}, {1e3 * delay:.2f} ms late, brings the rate "
            f"to 98 % of the {A:g} rad/s step no sooner than {best:.4g} s (fastest corner of the box)"
        )
        inf = best > bound
        out.append(
            Floor(
                req.name,
                ax,
                "slew_time",
                best,
                bound,
                "s",
                bool(inf),
                True,
                reason,
                {"box": "every corner"} if inf else {},
                1.0 if inf else 0.0,
                test="box",
            )
        )
    return out


def crossover_limit(delay_total_s: float, servo_bw_rad_s: float) -> float:
    """The crossover [rad/s] where the total delay and a first-order servo lag cost 45 deg of
    phase: the root of ``w tau + atan(w / w_s) = pi / 4``."""
    from scipy.optimize import brentq

    def f(w):
        return w * delay_total_s + math.atan(w / servo_bw_rad_s) - math.pi / 4

    hi = servo_bw_rad_s  # atan(1) = pi/4 alone
    return float(brentq(f, 0.0, hi)) if f(hi) > 0 else hi


def _bandwidth_floors(reqs, ax, windows, params, scn, af) -> list[Floor]:
    w = windows[ax]
    need = []
    for r in reqs:
        b = _req_bound(r, ax)
        if not b:
            continue
        if w.dist is not None and r.metric == "recovery_s":
            need.append((r, math.log(1.0 / RECOVERY_BAND) / b, "recover to 10 %"))
        elif w.step is not None and r.metric == "settling_time_s":
            need.append((r, math.log(1.0 / SETTLE_BAND) / b, "settle to 2 %"))
    if not need:
        return []
    C = _corners(params)
    cv = _axis_values(ax, params, C, scn, af)
    ts = 1.0 / af.loop_rate_hz
    tau = float(np.max(cv.delay)) + 1.5 * ts
    ws = float(np.min(cv.servo_bw))
    wmax = crossover_limit(tau, ws)
    out = []
    for req, wreq, what in need:
        bound = _req_bound(req, ax)
        reason = (
            f"to {what} within {bound:g} s a loop needs a crossover of about {wreq:.3g} rad/s; with "
            f"{1e3 * tau:.2f} ms of delay and a {ws:g} rad/s servo it keeps 45 deg of phase margin only "
            f"below {wmax:.3g} rad/s (loop-shape estimate)"
        )
        inf = wreq > wmax
        out.append(
            Floor(
                req.name,
                ax,
                "delay_bandwidth",
                wmax,
                wreq,
                "rad/s",
                bool(inf),
                False,
                reason,
                {"box": "the slowest corner"} if inf else {},
                None,
            )
        )
    return out


def assess(params, reqs, scn, af, V: np.ndarray | None = None) -> list[Floor]:
    """Every controller-independent floor of a campaign (see the module docstring).

    Parameters
    ----------
    params : the campaign's :class:`~fcsitl.campaign.params.Param` list.
    reqs : its :class:`~fcsitl.requirements.Requirement` list.
    scn : its :class:`~fcsitl.scenario.Scenario`; af: its :class:`~fcsitl.airframe.Airframe`.
    V : (N, P) parameter values of the plan's flights (the fractions are then the flights');
        None: the box's vertices stand in for the box.

    Returns
    -------
    list of Floor
        Infeasible ones first.
    """
    windows = scenario_windows(scn)
    rate_mode = scn.mode == "rate"
    flights = V if V is not None else _box_points(params)
    out: list[Floor] = []
    for ax in AXES:
        vals = _axis_values(ax, params, flights, scn, af)
        if rate_mode:
            out += _bias_floors(reqs, ax, windows, params, vals, None if V is None else V.shape[0])
            out += _slew_floors(reqs, ax, windows, params, scn, af)
            out += _bandwidth_floors(reqs, ax, windows, params, scn, af)
        out += _command_floors(reqs, ax, windows, af, vals)
    out.sort(key=lambda f: (not f.infeasible, f.requirement, f.axis, KINDS.index(f.kind)))
    return out


def infeasible_flights(floors: list[Floor], params, V: np.ndarray, scn, af) -> dict[str, np.ndarray]:
    """Requirement name -> (N,) bool: the flight lies where a *rigorous* floor makes that
    requirement infeasible (per flight for the bias and command floors; a box-wide floor marks
    every flight). Requirements without an infeasible floor are absent."""
    n = V.shape[0]
    out: dict[str, np.ndarray] = {}
    windows = scenario_windows(scn)
    for f in floors:
        if not (f.infeasible and f.rigorous):
            continue
        m = out.setdefault(f.requirement, np.zeros(n, bool))
        if f.test == "box":
            m[:] = True
            continue
        vals = _axis_values(f.axis, params, V, scn, af)
        if f.test == "bias":
            b = np.abs(vals.bias)
            m |= b > f.threshold if f.strict else b >= f.threshold
        else:
            m |= _needed_command(f.test, windows[f.axis], af.axis(f.axis), vals) > f.threshold
    return out


__all__ = ["Floor", "KINDS", "assess", "crossover_limit", "infeasible_flights", "reach_time_floor"]
