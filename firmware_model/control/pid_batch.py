"""The PID rate laws of :mod:`.pid` vectorized over N flights (the batch simulator's law). Pure.

The same operations as the scalar laws, in the same order, element by element (so equal to them
bit for bit: ``tests/test_pid_laws.py``); states have shape ``(N,)``. ``valid`` masks (shape
``(N,)``) say which flights step this cycle, as in :mod:`.batch`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..lawspec import ARDUPILOT_LEAK_RATE, PX4, PX4_I_FACTOR_RATE_RAD_S, PX4_SATURATION_EPS, LawSpec
from .pid import ArduHeliRateLaw, Px4RateLaw

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


def _keep(valid: Mask | None, new: NDArray[np.generic], old: NDArray[np.generic]) -> NDArray[np.generic]:
    return new if valid is None else np.where(valid, new, old)


class BatchPx4RateLaw:
    """:class:`.pid.Px4RateLaw` for N flights."""

    def __init__(self, spec: LawSpec, dt: float, u_min: float, u_max: float, n_flights: int) -> None:
        s = Px4RateLaw(spec, dt, u_min, u_max)  # the gains, as the scalar law derives them
        self.kp, self.ki, self.kd, self.ff = s.kp, s.ki, s.kd, s.ff
        self.int_lim, self.alpha, self.dt = s.int_lim, s.alpha, s.dt
        self.u_min, self.u_max = s.u_min, s.u_max
        n = int(n_flights)
        self.n_flights = n
        self.integ: Array = np.zeros(n)
        self.acc: Array = np.zeros(n)
        self.rate_prev: Array = np.zeros(n)
        self.fresh: Mask = np.ones(n, bool)
        self.sat_pos: Mask = np.zeros(n, bool)
        self.sat_neg: Mask = np.zeros(n, bool)

    @property
    def order(self) -> int:
        return 3

    def reset(self) -> None:
        self.reset_flights(np.ones(self.n_flights, bool))

    def reset_flights(self, which: Mask) -> None:
        self.integ[which] = 0.0
        self.acc[which] = 0.0
        self.rate_prev[which] = 0.0
        self.fresh[which] = True
        self.sat_pos[which] = False
        self.sat_neg[which] = False

    def _acc(self, y: Array) -> Array:
        raw = np.where(self.fresh, 0.0, (y - self.rate_prev) / self.dt)
        out: Array = self.acc + self.alpha * (raw - self.acc)
        return out

    def output(self, e: Array) -> Array:
        r, y = e[0], e[1]
        v: Array = self.kp * (r - y) + self.integ - self.kd * self._acc(y) + self.ff * r
        return v

    def saturate(self, v: Array) -> Array:
        u: Array = np.clip(v, self.u_min, self.u_max)
        return u

    def update(self, e: Array, v: Array, u_applied: Array, valid: Mask | None = None) -> None:
        r, y = e[0], e[1]
        acc = self._acc(y)
        err = r - y
        err = np.where(self.sat_pos, np.minimum(err, 0.0), err)
        err = np.where(self.sat_neg, np.maximum(err, 0.0), err)
        f = err / PX4_I_FACTOR_RATE_RAD_S
        f = np.maximum(0.0, 1.0 - f * f)
        i_new = self.integ + f * self.ki * err * self.dt
        integ = np.where(np.isfinite(i_new), np.minimum(np.maximum(i_new, -self.int_lim), self.int_lim), self.integ)
        unallocated = v - u_applied
        self.acc = _keep(valid, acc, self.acc)  # type: ignore[assignment]
        self.rate_prev = _keep(valid, y, self.rate_prev)  # type: ignore[assignment]
        self.integ = _keep(valid, integ, self.integ)  # type: ignore[assignment]
        self.sat_pos = _keep(valid, unallocated > PX4_SATURATION_EPS, self.sat_pos)  # type: ignore[assignment]
        self.sat_neg = _keep(valid, unallocated < -PX4_SATURATION_EPS, self.sat_neg)  # type: ignore[assignment]
        self.fresh = _keep(valid, np.zeros(self.n_flights, bool), self.fresh)  # type: ignore[assignment]


class BatchArduHeliRateLaw:
    """:class:`.pid.ArduHeliRateLaw` for N flights."""

    def __init__(self, spec: LawSpec, dt: float, u_min: float, u_max: float, n_flights: int) -> None:
        s = ArduHeliRateLaw(spec, dt, u_min, u_max)
        self.kp, self.ki, self.kd, self.ff = s.kp, s.ki, s.kd, s.ff
        self.imax, self.ilmi, self.leaky = s.imax, s.ilmi, s.leaky
        self.a_t, self.a_e, self.a_d, self.dt = s.a_t, s.a_e, s.a_d, s.dt
        self.u_min, self.u_max = s.u_min, s.u_max
        n = int(n_flights)
        self.n_flights = n
        self.target: Array = np.zeros(n)
        self.error: Array = np.zeros(n)
        self.deriv: Array = np.zeros(n)
        self.integ: Array = np.zeros(n)
        self.limit: Mask = np.zeros(n, bool)
        self.fresh: Mask = np.ones(n, bool)

    @property
    def order(self) -> int:
        return 4

    def reset(self) -> None:
        self.reset_flights(np.ones(self.n_flights, bool))

    def reset_flights(self, which: Mask) -> None:
        for a in (self.target, self.error, self.deriv, self.integ):
            a[which] = 0.0
        self.limit[which] = False
        self.fresh[which] = True

    def _next(self, r: Array, y: Array) -> tuple[Array, Array, Array, Array]:
        i = self.integ
        if self.leaky and self.ki != 0.0:
            i = np.where(
                i > self.ilmi,
                i - (i - self.ilmi) * ARDUPILOT_LEAK_RATE,
                np.where(i < -self.ilmi, i - (i + self.ilmi) * ARDUPILOT_LEAK_RATE, i),
            )
        t_run = self.target + self.a_t * (r - self.target)
        e_run = self.error + self.a_e * ((t_run - y) - self.error)
        d_run = self.deriv + self.a_d * ((e_run - self.error) / self.dt - self.deriv)
        f = self.fresh
        t = np.where(f, r, t_run)
        err = np.where(f, r - y, e_run)
        d = np.where(f, 0.0, d_run)
        if self.ki != 0.0:
            grow = ~self.limit | ((i > 0.0) & (err < 0.0)) | ((i < 0.0) & (err > 0.0))
            i_new = np.minimum(np.maximum(i + err * self.ki * self.dt, -self.imax), self.imax)
            i = np.where(grow, i_new, i)
        else:
            i = np.zeros(self.n_flights)
        return t, err, d, i

    def output(self, e: Array) -> Array:
        t, err, d, i = self._next(e[0], e[1])
        v: Array = err * self.kp + i + d * self.kd + t * self.ff
        return v

    def saturate(self, v: Array) -> Array:
        u: Array = np.clip(v, self.u_min, self.u_max)
        return u

    def update(self, e: Array, v: Array, u_applied: Array, valid: Mask | None = None) -> None:
        t, err, d, i = self._next(e[0], e[1])
        self.target = _keep(valid, t, self.target)  # type: ignore[assignment]
        self.error = _keep(valid, err, self.error)  # type: ignore[assignment]
        self.deriv = _keep(valid, d, self.deriv)  # type: ignore[assignment]
        self.integ = _keep(valid, i, self.integ)  # type: ignore[assignment]
        self.limit = _keep(valid, u_applied != v, self.limit)  # type: ignore[assignment]
        self.fresh = _keep(valid, np.zeros(self.n_flights, bool), self.fresh)  # type: ignore[assignment]


BatchRateLaw = BatchPx4RateLaw | BatchArduHeliRateLaw


def batch_rate_law(spec: LawSpec, dt: float, u_min: float, u_max: float, n_flights: int) -> BatchRateLaw:
    """The batch law of a ``law`` section."""
    if spec.type == PX4:
        return BatchPx4RateLaw(spec, dt, u_min, u_max, n_flights)
    return BatchArduHeliRateLaw(spec, dt, u_min, u_max, n_flights)
