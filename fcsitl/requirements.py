"""Flight metrics and requirements: the one definition, vectorized over flights (pure).

The SITL figures (:mod:`fcsitl.sitl.metrics`, one flight), the clearance campaign
(:mod:`fcsitl.campaign`, N flights) and the SITL verdict use these functions; nothing else
defines a metric.

Metrics, per axis and flight (``y`` is the true body rate ``x + d`` in rate mode and the
attitude angle in attitude mode; ``r`` the setpoint; times from the start of the flight):

``overshoot_pct``
    For the axis's first setpoint event (a step of amplitude ``A`` at ``t0``, the window running
    to the axis's next event or the end): ``100 max(0, max_w(sign(A) (y - r0)) / |A| - 1)``, ``r0``
    the setpoint before the step [%].
``settling_time_s``
    Time from ``t0`` after which ``|y - r| <= 2 % |A|`` for the rest of the window; ``inf`` when
    the last sample of the window is still outside the band [s].
``final_error``
    ``y - r`` at the last sample of the step window.
``peak_deviation``, ``recovery_s``
    For the axis's first ``disturbance_step`` of size ``D`` at ``td``: ``max |y - r|`` over its
    window, and the time after which ``|y - r| <= 10 % |D|`` for the rest of it (``inf`` if never).
``iae``
    ``sum |r - y| dt`` over the flight.
``peak_actuator``, ``saturation_s``
    ``max |u|`` [normalized] and the time with ``u`` within 1e-6 of a deflection limit [s].
``peak_rate_rad_s``, ``peak_attitude_rad``
    ``max |rate|`` and ``max |attitude|`` over the flight (divergence).
``growth_rate_1_s``
    ``ln(max_W2 |y - r| / max_W1 |y - r|) / T`` over the last two windows ``W1, W2`` of length
    ``T = min(1 s, (end - the end of the last event) / 2)`` (a gust or turbulence ends after its
    ``duration_s``, a doublet after its two half-widths): negative while the response decays, positive when
    it grows (an unstable loop); 0 when both are zero.
``tail_amplitude``
    Half the peak-to-peak of ``y - r`` over ``W2`` (an oscillation's amplitude; a constant
    offset such as a gyro bias's does not count).
``tail_limited_fraction``
    Fraction of the samples of ``W1`` and ``W2`` with the actuator command at a deflection limit
    (within 1e-6) or the servo moving at its slew limit (the deflection changed by the slew
    limit's full step over the period, within 1e-6; needs the deflections).
``spectral_radius``, ``linear_growth_rate_1_s``
    Of the flight's linearized discrete closed loop (:mod:`fcsitl.stability`; set by whoever
    knows the loop, NaN here): ``max |eig|`` and ``ln(rho) / dt``.

Metrics a scenario cannot measure (no step, no disturbance step on the axis) are NaN.

Requirements (TOML table ``[requirements]``, :func:`parse_requirements`): an upper bound on a
metric, for both axes or per axis. The shipped defaults (:data:`DEFAULT_REQUIREMENTS`) are the
thesis's transient specifications where it gives one.

``stability`` (:func:`stability_check`) fails for any of four named reasons, whatever the
scenario's length:

``bound``
    the peak rate or the peak attitude beyond its bound (divergence within the flight);
``linear_unstable``
    the linearized loop's spectral radius above 1 (+ :data:`RHO_TOL`);
``growth``
    the error grows over the last windows faster than the windows resolve
    (:func:`growth_resolution`: ``ln(1.1) / T``) with an amplitude above the tail floor
    (:data:`TAIL_FLOOR` of the axis's largest event; noise stays below it);
``limit_cycle``
    a sustained oscillation: the amplitude not decaying (growth >= 0, amplitude above the floor)
    or the actuator saturated or slew-limited for more than :data:`LIMITED_MAX` of the last two
    windows.

Its value (what the histograms and the worst-case search rank) is the largest of four ratios,
each above 1 (the tail's: at 1 or above) when its check fails: peak rate / bound and peak
attitude / bound; ``exp(linear growth rate x 1 s)`` (the slowest linear mode's amplitude factor
over a second); ``exp(growth_rate_1_s x 1 s)`` when the tail amplitude is above the floor (else
0); the limited fraction / :data:`LIMITED_MAX`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model.axes import AXES

from .errors import FcsitlError

SETTLE_BAND = 0.02
RECOVERY_BAND = 0.10
LIMIT_TOL = 1e-6
GROWTH_WINDOW_S = 1.0
#: the growth a flight's last two windows resolve: a 10 % change of the amplitude between them
GROWTH_TOL = 0.1
#: an oscillation counts when its amplitude is above this fraction of the axis's largest event
TAIL_FLOOR = RECOVERY_BAND
#: the floor when the axis has no event [rad/s or rad]
TAIL_FLOOR_MIN = 1e-3
#: saturated or slew-limited for more than this fraction of the tail: a limit cycle
LIMITED_MAX = 0.5
#: the growth rate a campaign's flights must be able to see [1/s] (shorter tails warn)
GROWTH_TO_SEE_1_S = 0.1
#: a spectral radius this close above 1 is rounding of a pole on the unit circle, not instability
RHO_TOL = 1e-9
STABILITY_REASONS = ("bound", "linear_unstable", "growth", "limit_cycle")
_EPS = 1e-9

#: metric name -> (unit, one-line description)
METRICS: dict[str, tuple[str, str]] = {
    "overshoot_pct": ("%", "step overshoot beyond the commanded step"),
    "settling_time_s": ("s", "2 % settling time of the step"),
    "final_error": ("rad/s or rad", "tracking error at the end of the step window"),
    "peak_deviation": ("rad/s or rad", "peak deviation after the disturbance step"),
    "recovery_s": ("s", "time to return within 10 % of the disturbance"),
    "iae": ("rad or rad/s times s", "integral of the absolute tracking error"),
    "peak_actuator": ("normalized", "largest actuator command"),
    "saturation_s": ("s", "time with the actuator command at a deflection limit"),
    "peak_rate_rad_s": ("rad/s", "largest body rate"),
    "peak_attitude_rad": ("rad", "largest attitude angle"),
    "growth_rate_1_s": ("1/s", "exponential growth rate of the error at the end of the flight"),
    "tail_amplitude": ("rad/s or rad", "half peak-to-peak of the error over the last window"),
    "tail_limited_fraction": ("-", "fraction of the last two windows saturated or slew-limited"),
    "spectral_radius": ("-", "spectral radius of the linearized discrete closed loop"),
    "linear_growth_rate_1_s": ("1/s", "growth rate of the linearized loop's slowest mode, ln(rho)/dt"),
}
#: metrics of the linearized loop, not of the time series (NaN unless set, :mod:`fcsitl.stability`)
LOOP_METRICS = ("spectral_radius", "linear_growth_rate_1_s")
STEP_METRICS = ("overshoot_pct", "settling_time_s", "final_error")
DISTURBANCE_METRICS = ("peak_deviation", "recovery_s")


class RequirementError(FcsitlError):
    """A malformed ``[requirements]`` table; the message names the key."""


# --------------------------------------------------------------------------- windows
@dataclass(frozen=True)
class AxisWindows:
    """Where one axis's metrics are measured, from the scenario (times in s from the start).

    ``step``: (kind, t0, amplitude, t1) of the first setpoint event or None; ``dist``:
    (t0, amplitude, t1) of the first ``disturbance_step`` or None; ``last_event_s``;
    ``scale``: the largest event amplitude of the axis; ``duration_s`` of the flight (0: unknown).
    """

    step: tuple[str, float, float, float] | None
    dist: tuple[float, float, float] | None
    last_event_s: float
    scale: float = 0.0
    duration_s: float = 0.0

    @property
    def tail_s(self) -> float:
        """Length ``T`` of each of the last two windows [s] (0: no tail)."""
        return min(GROWTH_WINDOW_S, max(0.0, self.duration_s - self.last_event_s) / 2.0)

    @property
    def tail_floor(self) -> float:
        """The amplitude an oscillation of the tail must exceed to count [rad/s or rad]."""
        return TAIL_FLOOR * self.scale if self.scale > 0 else TAIL_FLOOR_MIN


def growth_resolution(windows: AxisWindows) -> float:
    """The slowest growth [1/s] the last two windows resolve: ``ln(1 + GROWTH_TOL) / T``
    (``inf`` without a tail). The linearized loop's verdict has no such limit."""
    T = windows.tail_s
    return math.log1p(GROWTH_TOL) / T if T > 0 else math.inf


def _window_end(scn, axis: str, t0: float) -> float:
    later = [e.time_s for e in scn.events if e.axis == axis and e.time_s > t0 + _EPS]
    return min(later) if later else scn.duration_s


def _event_end(e) -> float:
    """When an event's excitation ends [s]: a step's at once, a doublet's after its two half-widths,
    a gust's or turbulence's after its ``duration_s``."""
    return e.time_s + max(e.duration_s, 2.0 * e.width_s)


def scenario_windows(scn) -> dict[str, AxisWindows]:
    """The measuring windows of every axis of a :class:`~fcsitl.scenario.Scenario`."""
    out = {}
    for ax in AXES:
        steps = [e for e in scn.events if e.axis == ax and e.kind in ("step", "doublet")]
        step = None
        if steps and steps[0].amplitude != 0:
            e = steps[0]
            step = (e.kind, e.time_s, e.amplitude, _window_end(scn, ax, e.time_s))
        dists = [e for e in scn.events if e.axis == ax and e.kind == "disturbance_step"]
        dist = None
        if dists and dists[0].amplitude != 0:
            e = dists[0]
            dist = (e.time_s, e.amplitude, _window_end(scn, ax, e.time_s))
        # the tail starts when the last excitation ends: a gust or turbulence lasts its duration_s,
        # a doublet its two half-widths, a sweep until its fade-out
        last = max([_event_end(e) for e in scn.events if e.axis == ax] + [scn.sweeps_end_s])
        scale = max(
            [abs(e.amplitude) for e in scn.events if e.axis == ax]
            + [sw.magnitude for sw in scn.sweeps if sw.injection == "rate"]
            + [0.0]
        )  # a rate sweep excites the vehicle like a step: the tail noise floor scales with it
        out[ax] = AxisWindows(step, dist, last, scale, float(scn.duration_s))
    return out


# --------------------------------------------------------------------------- metrics
class MetricAccumulator:
    """The metrics of N flights of one axis, fed in time blocks (streaming; memory O(N)).

    Parameters
    ----------
    windows : :class:`AxisWindows` of the axis.
    duration_s : flight length [s] (the growth-rate windows end there).
    dt : loop period [s].
    u_min, u_max : deflection limits [normalized]: numbers or arrays (N,).
    n_flights : N.
    slew_per_s : servo slew limit [normalized/s], number or (N,), for ``tail_limited_fraction``
        (None: the deflections are not fed; only saturation counts).

    :meth:`update` takes consecutive blocks of samples; :meth:`result` gives each metric as an
    array of shape (N,). Feeding the whole flight in one block gives exactly the values of
    feeding it in pieces except ``iae`` (a sum: its rounding depends on the blocks).
    """

    def __init__(
        self, windows: AxisWindows, duration_s: float, dt: float, u_min, u_max, n_flights: int, slew_per_s=None
    ):
        self.w = windows
        self.dt = float(dt)
        self.u_min, self.u_max = np.asarray(u_min, float), np.asarray(u_max, float)
        N = int(n_flights)
        self.N = N
        z = lambda: np.zeros(N)  # noqa: E731
        self.iae = z()
        self.peak_u = z()
        self.sat_n = np.zeros(N, dtype=np.int64)
        self.peak_rate = z()
        self.peak_att = z()
        # step window
        self.r0 = z()  # the setpoint at the last sample before the step
        self.step_peak = np.full(N, -np.inf)
        self.step_seen = False
        self.step_last_out = np.full(N, -1, dtype=np.int64)  # global sample index
        self.step_last_idx = -1
        self.step_final = np.full(N, np.nan)
        # disturbance window
        self.dist_peak = np.full(N, -np.inf)
        self.dist_seen = False
        self.dist_last_out = np.full(N, -1, dtype=np.int64)
        self.dist_last_idx = -1
        # growth windows [end - 2T, end - T), [end - T, end)
        T = min(GROWTH_WINDOW_S, max(0.0, duration_s - windows.last_event_s) / 2.0)
        self.grow_T = T
        self.grow_edges = (duration_s - 2 * T, duration_s - T)
        self.grow1 = z()
        self.grow2 = z()
        self.tail_hi = np.full(N, -np.inf)
        self.tail_lo = np.full(N, np.inf)
        self.tail_lim = np.zeros(N, dtype=np.int64)
        self.tail_n = 0
        self.slew_step = None if slew_per_s is None else np.asarray(slew_per_s, float) * self.dt
        self.last_defl: np.ndarray | None = None
        self.t_index: dict[int, float] = {}  # sample index -> time, for the settling times
        self.k = 0

    def update(self, t, sp, y, u, rate, att, defl=None) -> None:
        """Add samples ``t`` (T,) [s] with ``sp, y, u, rate, att`` (and the servo deflections
        ``defl``) of shape (T, N) (or (T,))."""
        t = np.asarray(t, float)
        T = t.shape[0]
        if T == 0:
            return
        sh = (T, self.N)
        sp, y, u, rate, att = (np.broadcast_to(np.asarray(a, float).reshape(T, -1), sh) for a in (sp, y, u, rate, att))
        slewing = None
        if defl is not None and self.slew_step is not None:
            dfl = np.broadcast_to(np.asarray(defl, float).reshape(T, -1), sh)
            prev = dfl[:1] if self.last_defl is None else self.last_defl[None, :]
            step = np.abs(np.diff(np.concatenate([prev, dfl]), axis=0))  # change over the period before
            slewing = step >= self.slew_step * (1.0 - LIMIT_TOL)
            self.last_defl = dfl[-1].copy()
        idx = np.arange(self.k, self.k + T)
        err = y - sp
        self.iae += np.sum(np.abs(sp - y), axis=0) * self.dt
        self.peak_u = np.maximum(self.peak_u, np.max(np.abs(u), axis=0))
        self.sat_n += np.count_nonzero((u >= self.u_max - LIMIT_TOL) | (u <= self.u_min + LIMIT_TOL), axis=0)
        self.peak_rate = np.maximum(self.peak_rate, np.max(np.abs(rate), axis=0))
        self.peak_att = np.maximum(self.peak_att, np.max(np.abs(att), axis=0))
        if self.w.step is not None:
            kind, t0, A, t1 = self.w.step
            pre = t < t0 - _EPS
            if pre.any():
                self.r0 = sp[np.flatnonzero(pre)[-1]].copy()
            win = (t >= t0 - _EPS) & (t < t1 - _EPS)
            if win.any():
                wi = np.flatnonzero(win)
                yw, rw = y[wi], sp[wi]
                self.step_peak = np.maximum(self.step_peak, np.max(np.sign(A) * (yw - self.r0), axis=0))
                out = np.abs(yw - rw) > SETTLE_BAND * abs(A)
                last = np.where(out.any(axis=0), idx[wi][out.shape[0] - 1 - np.argmax(out[::-1], axis=0)], -1)
                self.step_last_out = np.where(last >= 0, last, self.step_last_out)
                self.step_last_idx = int(idx[wi[-1]])
                self.step_final = yw[-1] - rw[-1]
                self.step_seen = True
                for j in range(len(wi)):
                    self.t_index[int(idx[wi[j]])] = float(t[wi[j]])
        if self.w.dist is not None:
            t0, D, t1 = self.w.dist
            win = (t >= t0 - _EPS) & (t < t1 - _EPS)
            if win.any():
                wi = np.flatnonzero(win)
                ew = err[wi]
                self.dist_peak = np.maximum(self.dist_peak, np.max(np.abs(ew), axis=0))
                out = np.abs(ew) > RECOVERY_BAND * abs(D)
                last = np.where(out.any(axis=0), idx[wi][out.shape[0] - 1 - np.argmax(out[::-1], axis=0)], -1)
                self.dist_last_out = np.where(last >= 0, last, self.dist_last_out)
                self.dist_last_idx = int(idx[wi[-1]])
                self.dist_seen = True
                for j in range(len(wi)):
                    self.t_index[int(idx[wi[j]])] = float(t[wi[j]])
        if self.grow_T > 0:
            a, b = self.grow_edges
            w1 = (t >= a - _EPS) & (t < b - _EPS)
            w2 = t >= b - _EPS
            if w1.any():
                self.grow1 = np.maximum(self.grow1, np.max(np.abs(err[w1]), axis=0))
            if w2.any():
                self.grow2 = np.maximum(self.grow2, np.max(np.abs(err[w2]), axis=0))
                self.tail_hi = np.maximum(self.tail_hi, np.max(err[w2], axis=0))
                self.tail_lo = np.minimum(self.tail_lo, np.min(err[w2], axis=0))
            tail = w1 | w2
            if tail.any():
                ut = u[tail]
                lim = (ut >= self.u_max - LIMIT_TOL) | (ut <= self.u_min + LIMIT_TOL)
                if slewing is not None:
                    lim |= slewing[tail]
                self.tail_lim += np.count_nonzero(lim, axis=0)
                self.tail_n += int(tail.sum())
        self.k += T

    def _settle(self, last_out: np.ndarray, last_idx: int, t0: float) -> np.ndarray:
        """Settling time per flight from the last out-of-band sample (see the module docstring)."""
        out = np.full(self.N, np.inf)
        out[last_out < 0] = 0.0
        inside = (last_out >= 0) & (last_out < last_idx)
        for i in np.flatnonzero(inside):
            out[i] = self.t_index[int(last_out[i]) + 1] - t0
        return out

    def result(self) -> dict[str, np.ndarray]:
        """Every metric of :data:`METRICS`, shape (N,) each (NaN where the scenario cannot measure it)."""
        nan = np.full(self.N, np.nan)
        res = {
            "iae": self.iae.copy(),
            "peak_actuator": self.peak_u.copy(),
            "saturation_s": self.sat_n * self.dt,
            "peak_rate_rad_s": self.peak_rate.copy(),
            "peak_attitude_rad": self.peak_att.copy(),
            "overshoot_pct": nan.copy(),
            "settling_time_s": nan.copy(),
            "final_error": nan.copy(),
            "peak_deviation": nan.copy(),
            "recovery_s": nan.copy(),
        }
        if self.w.step is not None and self.step_seen:
            kind, t0, A, _ = self.w.step
            res["final_error"] = self.step_final.copy()
            if kind == "step":
                res["overshoot_pct"] = np.maximum(0.0, self.step_peak / abs(A) - 1.0) * 100.0
                res["settling_time_s"] = self._settle(self.step_last_out, self.step_last_idx, t0)
        if self.w.dist is not None and self.dist_seen:
            t0, _, _ = self.w.dist
            res["peak_deviation"] = self.dist_peak.copy()
            res["recovery_s"] = self._settle(self.dist_last_out, self.dist_last_idx, t0)
        if self.grow_T > 0:
            g1, g2 = self.grow1, self.grow2
            with np.errstate(divide="ignore", invalid="ignore"):
                g = np.log(g2 / g1) / self.grow_T
            g = np.where((g1 == 0) & (g2 == 0), 0.0, g)
            res["growth_rate_1_s"] = np.where(np.isnan(g2) | np.isnan(g1), np.inf, g)
            with np.errstate(invalid="ignore"):
                amp = 0.5 * (self.tail_hi - self.tail_lo)
            res["tail_amplitude"] = np.where(np.isnan(amp), np.inf, amp) if self.tail_n else nan.copy()
            res["tail_limited_fraction"] = self.tail_lim / self.tail_n if self.tail_n else nan.copy()
        else:
            res["growth_rate_1_s"] = nan.copy()
            res["tail_amplitude"] = nan.copy()
            res["tail_limited_fraction"] = nan.copy()
        for k in LOOP_METRICS:
            res[k] = nan.copy()
        return res


def measurable(windows: AxisWindows, metric: str) -> bool:
    """Whether the scenario measures ``metric`` on the axis with these windows."""
    if metric in STEP_METRICS:
        return windows.step is not None and (metric == "final_error" or windows.step[0] == "step")
    if metric in DISTURBANCE_METRICS:
        return windows.dist is not None
    if metric in ("growth_rate_1_s", "tail_amplitude", "tail_limited_fraction", *LOOP_METRICS):
        return True
    return metric in METRICS


# --------------------------------------------------------------------------- requirements
@dataclass(frozen=True)
class Requirement:
    """An upper bound on a metric (``stability``: on the peak rate and the peak attitude).

    ``bounds`` maps axis -> bound (``stability``: axis -> (rate_rad_s, attitude_rad)).
    """

    name: str
    metric: str
    bounds: dict = field(default_factory=dict)
    unit: str = ""
    source: str = ""

    def value(self, m: dict[str, np.ndarray], axis: str, windows: AxisWindows | None = None) -> np.ndarray:
        """The requirement's value per flight on ``axis`` from that axis's metrics (``stability``:
        :func:`stability_check`'s value; without ``windows`` its bound ratios only)."""
        if self.name == "stability":
            if windows is None:
                rb, ab = self.bounds[axis]
                return np.maximum(m["peak_rate_rad_s"] / rb, m["peak_attitude_rad"] / ab)
            return stability_check(m, self.bounds[axis], windows)["value"]
        return m[self.metric]

    def bound(self, axis: str) -> float:
        return 1.0 if self.name == "stability" else float(self.bounds[axis])


def stability_check(m: dict[str, np.ndarray], bounds: tuple[float, float], windows: AxisWindows) -> dict:
    """The stability verdict of one axis per flight (module docstring: the four reasons).

    Parameters
    ----------
    m : the axis's metrics (:meth:`MetricAccumulator.result`, with :data:`LOOP_METRICS` where the
        loop is known: NaN there means not computed, and ``linear_unstable`` is then not judged).
    bounds : (rate_rad_s, attitude_rad).
    windows : the axis's :class:`AxisWindows`.

    Returns
    -------
    dict
        ``value`` (N,); ``reasons``: reason -> (N,) bool; ``passed`` (N,) (no reason);
        ``seen_by`` (N,) str: ``""`` (stable), ``"linear+flight"`` (both say unstable),
        ``"linear"`` (the linearized loop only: the flight does not show it, held by saturation
        or too short), ``"flight"`` (the flight only: a nonlinear limit cycle, a growth or a bound
        with a linearly stable loop); ``resolution_1_s`` (:func:`growth_resolution`).
    """
    rb, ab = bounds
    n = np.asarray(m["peak_rate_rad_s"]).shape[0]
    nan = np.full(n, np.nan)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        r_bound = np.maximum(m["peak_rate_rad_s"] / rb, m["peak_attitude_rad"] / ab)
        r_bound = np.where(np.isnan(r_bound), np.inf, r_bound)
        rho = np.asarray(m.get("spectral_radius", nan), float)
        lin_g = np.asarray(m.get("linear_growth_rate_1_s", nan), float)
        known = ~np.isnan(rho)
        lin_bad = known & (rho > 1.0 + RHO_TOL)
        r_lin = np.where(known, np.exp(np.minimum(lin_g, 700.0)), 0.0)
        g = np.asarray(m.get("growth_rate_1_s", nan), float)
        amp = np.asarray(m.get("tail_amplitude", nan), float)
        frac = np.asarray(m.get("tail_limited_fraction", nan), float)
        res = growth_resolution(windows)
        visible = amp > windows.tail_floor
        growth = visible & (g > res)
        sustained = visible & (g >= 0.0) & ~growth
        limited = frac > LIMITED_MAX
        r_tail = np.where(visible, np.exp(np.minimum(np.where(np.isnan(g), np.inf, g), 700.0)), 0.0)
        r_lim = np.where(np.isnan(frac), 0.0, frac / LIMITED_MAX)
    reasons = {
        "bound": r_bound > 1.0,
        "linear_unstable": lin_bad,
        "growth": growth,
        "limit_cycle": sustained | limited,
    }
    flight_bad = reasons["bound"] | reasons["growth"] | reasons["limit_cycle"]
    seen = np.where(
        lin_bad & flight_bad, "linear+flight", np.where(lin_bad, "linear", np.where(flight_bad, "flight", ""))
    )
    return {
        "value": np.maximum(np.maximum(r_bound, r_lin), np.maximum(r_tail, r_lim)),
        "reasons": reasons,
        "passed": ~(flight_bad | lin_bad),
        "seen_by": seen,
        "resolution_1_s": res,
    }


def reason_text(reasons: dict[str, np.ndarray]) -> np.ndarray:
    """The reasons of each flight as one string, ``","``-joined in :data:`STABILITY_REASONS` order."""
    n = next(iter(reasons.values())).shape[0]
    out = np.full(n, "", dtype=object)
    for r in STABILITY_REASONS:
        hit = reasons[r]
        out[hit] = np.where(out[hit] == "", r, out[hit] + "," + r)
    return out.astype(str)


#: shipped defaults: name -> (bound, unit, source)
DEFAULT_BOUNDS: dict[str, tuple] = {
    "overshoot_pct": (20.0, "%", "thesis 3.10.3: transient responses with at most 20 % overshoot"),
    "settling_time_s": (2.0, "s", "thesis 3.10.3: settling time 2 s (3.6.2 asks < 10 s, beyond the step window)"),
    "recovery_s": (1.0, "s", "thesis 3.10.4: back to zero within 1 s of the 0.1 disturbance step"),
    "peak_actuator": (
        0.9,
        "normalized",
        "thesis 3.5: low control effort to avoid servo saturation (10 % margin: our choice)",
    ),
    "saturation_s": (0.1, "s", "thesis 3.5: avoid servo saturation (0.1 s allowed: our choice)"),
    "stability": (
        (2.0, 0.8),
        "ratio",
        "divergence: |rate| <= 2 rad/s (10x the 0.2 rad/s step) and |attitude| <= 0.8 rad (our choice); "
        "the linearized loop stable (spectral radius < 1), no growth, no limit cycle",
    ),
}
DEFAULT_REQUIREMENTS = tuple(DEFAULT_BOUNDS)


def _bound(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise RequirementError(f"'{where}' must be a finite number, got {v!r}")
    return float(v)


def _stability(v, where: str) -> tuple[float, float]:
    if not isinstance(v, dict):
        raise RequirementError(f"'{where}' must be a table {{rate_rad_s = .., attitude_rad = ..}}")
    for k in v:
        if k not in ("rate_rad_s", "attitude_rad"):
            raise RequirementError(f"unknown key '{where}.{k}' (allowed: attitude_rad, rate_rad_s)")
    d = DEFAULT_BOUNDS["stability"][0]
    r = _bound(v.get("rate_rad_s", d[0]), f"{where}.rate_rad_s")
    a = _bound(v.get("attitude_rad", d[1]), f"{where}.attitude_rad")
    if r <= 0 or a <= 0:
        raise RequirementError(f"'{where}' bounds must be > 0")
    return (r, a)


def parse_requirements(tbl: dict | None, where: str = "requirements", *, defaults: bool = True) -> list[Requirement]:
    """Requirements from a ``[requirements]`` table (None or empty: the shipped defaults).

    Keys: a metric name (:data:`METRICS`) or ``stability``, set to a bound (both axes), to
    ``false`` (drop a default) or, under ``[requirements.pitch]`` / ``[requirements.roll]``, to a
    per-axis bound. ``defaults = false`` in the table starts from no requirement at all.

    Raises
    ------
    RequirementError
        Naming the key (unknown metric, bad bound, unknown axis).
    """
    tbl = dict(tbl or {})
    if not isinstance(tbl, dict):
        raise RequirementError(f"'{where}' must be a table")
    use_defaults = tbl.pop("defaults", defaults)
    if not isinstance(use_defaults, bool):
        raise RequirementError(f"'{where}.defaults' must be true or false")
    names = set(METRICS) | {"stability"}
    chosen: dict[str, dict] = {}
    if use_defaults:
        for n, (b, _u, _s) in DEFAULT_BOUNDS.items():
            chosen[n] = {ax: b for ax in AXES}
    per_axis = {ax: tbl.pop(ax) for ax in AXES if ax in tbl}
    for key, v in tbl.items():
        if key not in names:
            raise RequirementError(
                f"unknown requirement '{where}.{key}': no such metric (metrics: {', '.join(sorted(names))})"
            )
        if v is False:
            chosen.pop(key, None)
            continue
        b = _stability(v, f"{where}.{key}") if key == "stability" else _bound(v, f"{where}.{key}")
        chosen[key] = {ax: b for ax in AXES}
    for ax, t in per_axis.items():
        if not isinstance(t, dict):
            raise RequirementError(f"'{where}.{ax}' must be a table")
        for key, v in t.items():
            w = f"{where}.{ax}.{key}"
            if key not in names:
                raise RequirementError(
                    f"unknown requirement '{w}': no such metric (metrics: {', '.join(sorted(names))})"
                )
            if v is False:
                if key in chosen:
                    chosen[key].pop(ax, None)
                continue
            b = _stability(v, w) if key == "stability" else _bound(v, w)
            chosen.setdefault(key, {})[ax] = b
    out = []
    for n, bounds in chosen.items():
        if not bounds:
            continue
        unit, src = (DEFAULT_BOUNDS[n][1], DEFAULT_BOUNDS[n][2]) if n in DEFAULT_BOUNDS else (METRICS[n][0], "user")
        out.append(Requirement(n, "stability" if n == "stability" else n, dict(bounds), unit, src))
    return out


def applicable(req: Requirement, windows: dict[str, AxisWindows]) -> list[str]:
    """The axes on which the scenario measures ``req`` (and it has a bound)."""
    if req.name == "stability":
        return [a for a in AXES if a in req.bounds]
    return [a for a in AXES if a in req.bounds and measurable(windows[a], req.metric)]


def evaluate(reqs: list[Requirement], metrics: dict[str, dict[str, np.ndarray]], windows) -> dict[str, dict]:
    """Value and verdict of every requirement per flight.

    Parameters
    ----------
    reqs : the requirements.
    metrics : axis -> metric -> (N,) (:meth:`MetricAccumulator.result`).
    windows : axis -> :class:`AxisWindows`.

    Returns
    -------
    dict
        name -> ``value`` (N,): the value on the flight's worst axis (largest value relative to
        its bound); ``worst_axis`` (N,); ``axis_values``: axis -> (N,); ``passed`` (N,) bool
        (every checked axis within its bound; NaN fails); ``axes``: the axes checked.
        ``stability`` adds ``checks`` (axis -> :func:`stability_check`), ``reason`` (N,) str (the
        reasons of every axis, :func:`reason_text`) and ``seen_by`` (N,) (of the flight's axes:
        ``linear+flight`` when both say unstable, else the one that does).
    """
    out = {}
    for r in reqs:
        axes = applicable(r, windows)
        if not axes:
            continue
        extra: dict = {}
        if r.name == "stability":
            checks = {a: stability_check(metrics[a], r.bounds[a], windows[a]) for a in axes}
            vals = {a: checks[a]["value"] for a in axes}
            ok = np.all(np.stack([checks[a]["passed"] for a in axes]), axis=0)
            union = {k: np.any(np.stack([checks[a]["reasons"][k] for a in axes]), axis=0) for k in STABILITY_REASONS}
            lin = union["linear_unstable"]
            fl = union["bound"] | union["growth"] | union["limit_cycle"]
            extra = {
                "checks": checks,
                "reason": reason_text(union),
                "seen_by": np.where(lin & fl, "linear+flight", np.where(lin, "linear", np.where(fl, "flight", ""))),
            }
        else:
            vals = {a: r.value(metrics[a], a) for a in axes}
            ok = np.all(np.stack([vals[a] <= r.bound(a) for a in axes]), axis=0)  # NaN fails
        ratio = np.stack([vals[a] / r.bound(a) if r.bound(a) > 0 else vals[a] - r.bound(a) for a in axes])
        worst = np.argmax(np.where(np.isnan(ratio), np.inf, ratio), axis=0)
        value = np.choose(worst, [vals[a] for a in axes])
        out[r.name] = {
            "value": value,
            "axis_values": vals,
            "passed": ok,
            "axes": axes,
            "worst_axis": np.array(axes)[worst],
            **extra,
        }
    return out


__all__ = [
    "AxisWindows",
    "DEFAULT_BOUNDS",
    "DEFAULT_REQUIREMENTS",
    "METRICS",
    "MetricAccumulator",
    "Requirement",
    "RHO_TOL",
    "RequirementError",
    "GROWTH_TO_SEE_1_S",
    "LOOP_METRICS",
    "STABILITY_REASONS",
    "applicable",
    "evaluate",
    "growth_resolution",
    "measurable",
    "parse_requirements",
    "reason_text",
    "scenario_windows",
    "stability_check",
]
