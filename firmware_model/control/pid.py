"""The PID rate laws of real autopilots, one axis each, as the firmware runs them (pure).

Inputs ``e = [rate_cmd, rate]`` [rad/s] (the two-input form), output the unsaturated command
``v`` [normalized]; the same interface as :class:`.statespace.StateSpaceController`:
:meth:`output` (state unchanged), :meth:`update` (given ``v`` and the value actually applied,
which is where a law learns that the actuator saturated), :meth:`step`, :meth:`reset`.

:class:`Px4RateLaw` (``pid-px4``, docs/design.md "PID baselines" cites file and line)::

    e_k   = r_k − y_k
    a_k   = a_{k−1} + α ((y_k − y_{k−1}) / dt − a_{k−1})      D input: the measured rate's
                                                              derivative, AlphaFilter (first order)
    v_k   = K P e_k + I_k − K D a_k + FF r_k                  RateControl::update
    I_{k+1} = clamp(I_k + f(ẽ) K I ẽ dt, ±INT_LIM)            RateControl::updateIntegral, with
    ẽ = min(e_k, 0) if the last output was saturated high, max(e_k, 0) if low, else e_k;
    f(ẽ) = max(0, 1 − (ẽ / 400°/s)²)

(the saturation flags are those the allocator reported for the previous output; at a (re)start
``y_{k−1} = y_k`` and ``a = 0``, ``I = 0``).

:class:`ArduHeliRateLaw` (``pid-ardupilot-heli``)::

    I ← I − (I − ILMI) · 0.02  if I > ILMI;  I − (I + ILMI) · 0.02  if I < −ILMI   (leaky I, H_OPTIONS bit 0)
    T_f ← T_f + α_T (r − T_f);  E_f ← E_f + α_E ((T_f − y) − E_f)   (the first call after a reset:
    D_f ← D_f + α_D ((E_f − E_f,prev) / dt − D_f)                      T_f = r, E_f = r − y, D_f = 0)
    I ← clamp(I + E_f I_gain dt, ±IMAX) unless limited and I, E_f of the same sign
    v = P E_f + I + D D_f + FF T_f

(``limited``: the previous output was saturated, AP_Motors' limit flag).
:func:`linearization` gives each law's small-signal discrete state space (inputs ``[r, y]``),
which a coefficient file stores in ``discrete``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..lawspec import (
    ARDUPILOT,
    ARDUPILOT_LEAK_RATE,
    PX4,
    PX4_I_FACTOR_RATE_RAD_S,
    PX4_SATURATION_EPS,
    LawSpec,
    alpha_ardupilot,
    alpha_px4,
)

Array = NDArray[np.float64]


class Px4RateLaw:
    """PX4's rate controller for one axis (see the module docstring). ``step`` allocates nothing."""

    __slots__ = (
        "kp",
        "ki",
        "kd",
        "ff",
        "int_lim",
        "alpha",
        "dt",
        "u_min",
        "u_max",
        "integ",
        "acc",
        "rate_prev",
        "fresh",
        "sat_pos",
        "sat_neg",
    )

    def __init__(self, spec: LawSpec, dt: float, u_min: float = -np.inf, u_max: float = np.inf) -> None:
        if spec.type != PX4:
            raise ValueError(f"Px4RateLaw runs {PX4!r} laws, not {spec.type!r}")
        k = spec["K"]
        self.kp = k * spec["P"]
        self.ki = k * spec["I"]
        self.kd = k * spec["D"]
        self.ff = spec["FF"]
        self.int_lim = spec["INT_LIM"]
        self.dt = float(dt)
        self.alpha = alpha_px4(self.dt, spec["DGYRO_CUTOFF"])
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self.integ = 0.0
        self.acc = 0.0
        self.rate_prev = 0.0
        self.fresh = True
        self.sat_pos = False
        self.sat_neg = False

    @property
    def order(self) -> int:
        return 3  # integrator, filtered derivative, previous rate

    @property
    def n_inputs(self) -> int:
        return 2

    def reset(self) -> None:
        self.integ = self.acc = self.rate_prev = 0.0
        self.fresh = True
        self.sat_pos = self.sat_neg = False

    def _acc(self, y: float) -> float:
        raw = 0.0 if self.fresh else (y - self.rate_prev) / self.dt
        return self.acc + self.alpha * (raw - self.acc)

    def output(self, e: Array) -> float:
        """Unsaturated command ``K P e + I − K D a + FF r`` (state unchanged)."""
        r = float(e[0])
        y = float(e[1])
        return self.kp * (r - y) + self.integ - self.kd * self._acc(y) + self.ff * r

    def update(self, e: Array, v: float, u_applied: float) -> None:
        """Commit the derivative filter and integrate with the previous output's saturation flags."""
        r = float(e[0])
        y = float(e[1])
        self.acc = self._acc(y)
        self.rate_prev = y
        self.fresh = False
        err = r - y
        if self.sat_pos:
            err = min(err, 0.0)
        if self.sat_neg:
            err = max(err, 0.0)
        f = err / PX4_I_FACTOR_RATE_RAD_S
        f = max(0.0, 1.0 - f * f)
        i_new = self.integ + f * self.ki * err * self.dt
        if math.isfinite(i_new):
            self.integ = min(max(i_new, -self.int_lim), self.int_lim)
        unallocated = v - u_applied
        self.sat_pos = unallocated > PX4_SATURATION_EPS
        self.sat_neg = unallocated < -PX4_SATURATION_EPS

    def step(self, e: Array) -> float:
        v = self.output(e)
        u = self.u_max if v > self.u_max else (self.u_min if v < self.u_min else v)
        self.update(e, v, u)
        return u


class ArduHeliRateLaw:
    """ArduPilot's AC_HELI_PID rate loop for one axis (see the module docstring)."""

    __slots__ = (
        "kp",
        "ki",
        "kd",
        "ff",
        "imax",
        "ilmi",
        "leaky",
        "a_t",
        "a_e",
        "a_d",
        "dt",
        "u_min",
        "u_max",
        "target",
        "error",
        "deriv",
        "integ",
        "limit",
        "fresh",
    )

    def __init__(self, spec: LawSpec, dt: float, u_min: float = -np.inf, u_max: float = np.inf) -> None:
        if spec.type != ARDUPILOT:
            raise ValueError(f"ArduHeliRateLaw runs {ARDUPILOT!r} laws, not {spec.type!r}")
        self.kp = spec["P"]
        self.ki = spec["I"]
        self.kd = spec["D"]
        self.ff = spec["FF"]
        self.imax = spec["IMAX"]
        self.ilmi = spec["ILMI"]
        self.leaky = bool(int(spec["H_OPTIONS"]) & 1)
        self.dt = float(dt)
        self.a_t = alpha_ardupilot(self.dt, spec["FLTT"])
        self.a_e = alpha_ardupilot(self.dt, spec["FLTE"])
        self.a_d = alpha_ardupilot(self.dt, spec["FLTD"])
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self.target = self.error = self.deriv = self.integ = 0.0
        self.limit = False
        self.fresh = True

    @property
    def order(self) -> int:
        return 4  # target, error, derivative, integrator

    @property
    def n_inputs(self) -> int:
        return 2

    def reset(self) -> None:
        self.target = self.error = self.deriv = self.integ = 0.0
        self.limit = False
        self.fresh = True

    def _next(self, r: float, y: float) -> tuple[float, float, float, float]:
        """(target, error, derivative, integrator) after this cycle's update_leaky_i and update_all."""
        i = self.integ
        if self.leaky and self.ki != 0.0:
            if i > self.ilmi:
                i -= (i - self.ilmi) * ARDUPILOT_LEAK_RATE
            elif i < -self.ilmi:
                i -= (i + self.ilmi) * ARDUPILOT_LEAK_RATE
        if self.fresh:
            t = r
            err = t - y
            d = 0.0
        else:
            t = self.target + self.a_t * (r - self.target)
            err = self.error + self.a_e * ((t - y) - self.error)
            d = self.deriv + self.a_d * ((err - self.error) / self.dt - self.deriv)
        if self.ki != 0.0:
            if not self.limit or (i > 0.0 and err < 0.0) or (i < 0.0 and err > 0.0):
                i += err * self.ki * self.dt
                i = min(max(i, -self.imax), self.imax)
        else:
            i = 0.0
        return t, err, d, i

    def output(self, e: Array) -> float:
        """Unsaturated command ``P E_f + I + D D_f + FF T_f`` (state unchanged)."""
        t, err, d, i = self._next(float(e[0]), float(e[1]))
        return err * self.kp + i + d * self.kd + t * self.ff

    def update(self, e: Array, v: float, u_applied: float) -> None:
        """Commit this cycle's filters and integrator; the limit flag is whether ``v`` was cut."""
        self.target, self.error, self.deriv, self.integ = self._next(float(e[0]), float(e[1]))
        self.fresh = False
        self.limit = u_applied != v

    def step(self, e: Array) -> float:
        v = self.output(e)
        u = self.u_max if v > self.u_max else (self.u_min if v < self.u_min else v)
        self.update(e, v, u)
        return u


RateLaw = Px4RateLaw | ArduHeliRateLaw


def rate_law(spec: LawSpec, dt: float, u_min: float = -np.inf, u_max: float = np.inf) -> RateLaw:
    """The law object of a ``law`` section."""
    if spec.type == PX4:
        return Px4RateLaw(spec, dt, u_min, u_max)
    return ArduHeliRateLaw(spec, dt, u_min, u_max)


def linearization(spec: LawSpec, dt: float) -> tuple[Array, Array, Array, Array]:
    """The law's small-signal discrete state space ``(A, B, C, D)``, inputs ``[r, y]``.

    Valid while nothing saturates or clamps, the integrator stays inside its limit (ArduPilot:
    inside ±ILMI, where it does not leak) and, for PX4, ``(e / 400°/s)² ≪ 1``; from the second
    cycle after a reset (the first cycle's derivative is zero). States: PX4 ``[I, a, y_prev]``,
    ArduPilot ``[T_f, E_f, D_f, I]``.
    """
    if spec.type == PX4:
        k = spec["K"]
        kp, ki, kd, ff = k * spec["P"], k * spec["I"], k * spec["D"], spec["FF"]
        al = alpha_px4(dt, spec["DGYRO_CUTOFF"])
        A = np.array([[1.0, 0.0, 0.0], [0.0, 1.0 - al, -al / dt], [0.0, 0.0, 0.0]])
        B = np.array([[ki * dt, -ki * dt], [0.0, al / dt], [0.0, 1.0]])
        C = np.array([[1.0, -kd * (1.0 - al), kd * al / dt]])
        D = np.array([[kp + ff, -kp - kd * al / dt]])
        return A, B, C, D
    kp, ki, kd, ff = spec["P"], spec["I"], spec["D"], spec["FF"]
    at, ae, ad = (alpha_ardupilot(dt, spec[k]) for k in ("FLTT", "FLTE", "FLTD"))
    # new = M x + N [r, y] with x = [T_f, E_f, D_f, I] (previous values); x+ = new, v = c new
    M = np.zeros((4, 4))
    N = np.zeros((4, 2))
    M[0, 0], N[0, 0] = 1.0 - at, at
    M[1] = ae * M[0] + np.array([0.0, 1.0 - ae, 0.0, 0.0])
    N[1] = ae * N[0] + np.array([0.0, -ae])
    M[2] = (ad / dt) * (M[1] - np.array([0.0, 1.0, 0.0, 0.0])) + np.array([0.0, 0.0, 1.0 - ad, 0.0])
    N[2] = (ad / dt) * N[1]
    M[3] = ki * dt * M[1] + np.array([0.0, 0.0, 0.0, 1.0])
    N[3] = ki * dt * N[1]
    c = np.array([[ff, kp, kd, 1.0]])
    return M, N, c @ M, c @ N
