"""The control chain of :mod:`.chain`, vectorized over N flights (the batch simulator's law). Pure.

The same law as :class:`.statespace.StateSpaceController`, :class:`.chain.AxisController` and
:class:`.chain.ControlChain`, for N flights flown by the same controller pair at once::

    v      = C x + D e                 (unsaturated command)
    u      = sat(v)                    (the file's actuator limits)
    x_next = A x + B e + L (u - v)     (observer-form anti-windup)

with the outer attitude loop (attitude mode), the rate-setpoint integration into an attitude
command (rate mode) and the (re)start rule of :meth:`.chain.ControlChain.step` (controller states
from zero, the integrated command from the measured attitude). Equal to the scalar chain to
float64 rounding (the scalar code sums with BLAS dot products, this with BLAS matrix products:
the order of the additions may differ in the last bit); ``tests/test_batch_law.py`` proves it for
N = 1 and N > 1, saturated, in both modes and with every input kind.

Layout: per-axis signals are arrays of shape ``(2, N)``, row ``i`` the axis
:data:`firmware_model.axes.ARRAY_ORDER` ``[i]`` (roll, pitch), so each row is contiguous;
controller states are ``(n, N)``. ``valid`` masks (shape ``(N,)``) say which flights step this
cycle: a flight whose sensor sample the firmware rejects holds its state and output, as the
firmware does (:meth:`firmware_model.runtime.Firmware.cycle`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..axes import ARRAY_ORDER
from .chain import AXIS_ORDER, MODE_ATTITUDE, SIGNALS, AxisController
from .pid_batch import BatchRateLaw, batch_rate_law

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

assert AXIS_ORDER == ARRAY_ORDER


def outer_loop_batch(att_cmd: Array, att: Array, gain: float, rate_limit: float, rate_ff: Array) -> Array:
    """:func:`.chain.outer_loop` for arrays: ``clip(gain (att_cmd - att) + rate_ff, ±rate_limit)``.

    Parameters
    ----------
    att_cmd, att : numpy.ndarray
        Commanded and measured attitude [rad], shape (N,).
    gain : float
        Attitude gain [1/s].
    rate_limit : float
        Symmetric limit of the rate command [rad/s].
    rate_ff : numpy.ndarray
        Rate feed-forward [rad/s] added before the limit, shape (N,) or broadcastable.

    Returns
    -------
    numpy.ndarray
        Rate command [rad/s], shape (N,).
    """
    r: Array = gain * (att_cmd - att) + rate_ff
    out: Array = np.clip(r, -rate_limit, rate_limit)
    return out


class BatchStateSpace:
    """N copies of one discrete controller (same matrices), states ``x`` of shape ``(n, N)``."""

    def __init__(
        self,
        A: Any,
        B: Any,
        C: Any,
        D: Any,
        L: Any = None,
        u_min: float = -np.inf,
        u_max: float = np.inf,
        n_flights: int = 1,
    ) -> None:
        self.A: Array = np.ascontiguousarray(A, dtype=float)
        n = self.A.shape[0]
        self.D: Array = np.ascontiguousarray(D, dtype=float).ravel()
        m = self.D.size
        self.B: Array = np.ascontiguousarray(B, dtype=float).reshape(n, m)
        self.C: Array = np.ascontiguousarray(C, dtype=float).reshape(n)
        self.L: Array = np.zeros(n) if L is None else np.ascontiguousarray(L, dtype=float).reshape(n)
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self.n_flights = int(n_flights)
        self.x: Array = np.zeros((n, self.n_flights))

    @classmethod
    def from_coefficients(cls, coeffs: Any, n_flights: int, *, anti_windup: bool = True) -> BatchStateSpace:
        """Build from a validated :class:`firmware_model.coeffs.Coefficients`."""
        return cls(
            coeffs.A,
            coeffs.B,
            coeffs.C,
            coeffs.D,
            coeffs.L if anti_windup else None,
            coeffs.u_min,
            coeffs.u_max,
            n_flights,
        )

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    def reset(self) -> None:
        self.x.fill(0.0)

    def reset_flights(self, which: Mask) -> None:
        """:meth:`reset` for the flights ``which`` only."""
        self.x[:, which] = 0.0

    def output(self, e: Array) -> Array:
        """Unsaturated commands ``C x + D e`` for inputs ``e`` of shape ``(m, N)``."""
        v: Array = self.C @ self.x + self.D @ e
        return v

    def saturate(self, v: Array) -> Array:
        u: Array = np.clip(v, self.u_min, self.u_max)
        return u

    def update(self, e: Array, v: Array, u_applied: Array, valid: Mask | None = None) -> None:
        """Advance the states given the unsaturated ``v`` and the values applied (shape (N,))."""
        if self.order == 0:
            return
        x = self.A @ self.x + self.B @ e + self.L[:, None] * (u_applied - v)[None, :]
        if valid is None:
            self.x = x
        else:
            self.x = np.where(valid[None, :], x, self.x)

    def step(self, e: Array, valid: Mask | None = None) -> Array:
        """One cycle: output, saturate, update. Returns the saturated commands, shape (N,)."""
        v = self.output(e)
        u = self.saturate(v)
        self.update(e, v, u, valid)
        return u


class BatchAxisController:
    """One axis of N flights: :class:`.chain.AxisController` vectorized (same coefficient file)."""

    def __init__(self, coeffs: Any, n_flights: int, *, anti_windup: bool = True) -> None:
        self.coeffs = coeffs
        self.ctrl: BatchStateSpace | BatchRateLaw = (
            BatchStateSpace.from_coefficients(coeffs, n_flights, anti_windup=anti_windup)
            if coeffs.law is None
            else batch_rate_law(coeffs.law, coeffs.dt, coeffs.u_min, coeffs.u_max, n_flights)
        )
        scalar = AxisController(coeffs, anti_windup=anti_windup)  # the input map, as the firmware builds it
        self.idx: NDArray[np.intp] = scalar.idx
        #: which signal rows the controller reads (the chain fills only those)
        self.used: tuple[bool, ...] = tuple(bool(np.any(self.idx == j)) for j in range(len(SIGNALS)))
        self.needs_attitude: bool = scalar.needs_attitude
        self.own_outer_loop: bool = scalar.own_outer_loop
        self.v: Array = np.zeros(n_flights)  # last unsaturated commands
        self.u: Array = np.zeros(n_flights)  # last saturated commands

    def reset(self) -> None:
        self.ctrl.reset()
        self.v.fill(0.0)
        self.u.fill(0.0)

    def reset_flights(self, which: Mask) -> None:
        """:meth:`reset` for the flights ``which`` only."""
        self.ctrl.reset_flights(which)
        self.v[which] = 0.0
        self.u[which] = 0.0

    def step(self, sig: Array, valid: Mask | None = None) -> Array:
        """Step from the signal array ``sig`` of shape ``(len(SIGNALS), N)``; saturated commands."""
        e = sig[self.idx[0] : self.idx[0] + 1] if self.idx.size == 1 else sig[self.idx]
        c = self.ctrl
        v = c.output(e)
        u = c.saturate(v)
        c.update(e, v, u, valid)
        if valid is None:
            self.v, self.u = v, u
        else:
            self.v = np.where(valid, v, self.v)
            self.u = np.where(valid, u, self.u)
        return self.u


class BatchControlChain:
    """:class:`.chain.ControlChain` for N flights: setpoint -> outer loop -> rate controllers.

    Parameters
    ----------
    controllers : dict
        ``{"roll": BatchAxisController | None, "pitch": ...}``; an axis without a controller
        outputs ``safe_output``.
    dt : float
        Cycle period [s].
    n_flights : int
        N.
    safe_output : float
        Output when inactive or without a controller.

    Attributes
    ----------
    gain, rate_limit : numpy.ndarray
        Outer-loop gain [1/s] and rate-command limit [rad/s] per axis (roll, pitch), as the
        firmware's parameters ``ATT_GAIN_*`` / ``RATE_LIM_*`` set them.
    u, rate_cmd, att_cmd : numpy.ndarray
        Outputs [normalized], rate commands [rad/s] and attitude commands [rad] of the last
        cycle, shape (2, N).
    """

    def __init__(
        self, controllers: dict[str, BatchAxisController | None], dt: float, n_flights: int, safe_output: float = 0.0
    ) -> None:
        self.ctrls = [controllers.get(a) for a in AXIS_ORDER]
        self.dt = float(dt)
        self.n_flights = int(n_flights)
        self.safe_output = float(safe_output)
        self.gain: Array = np.zeros(2)
        self.rate_limit: Array = np.full(2, np.inf)
        self.u: Array = np.full((2, n_flights), self.safe_output)
        self.rate_cmd: Array = np.zeros((2, n_flights))
        self.att_cmd: Array = np.zeros((2, n_flights))
        self._int_att: Array = np.zeros((2, n_flights))
        self._sig: Array = np.zeros((2, len(SIGNALS), n_flights))
        # per flight: active since its last (re)start, in this mode (ControlChain._active/_mode)
        self._active: Mask = np.zeros(n_flights, bool)
        self._mode: NDArray[np.int64] = np.full(n_flights, -1, dtype=np.int64)
        self._all_active = False
        self._last_mode = -1
        #: the SysID mode's injection per axis (roll, pitch), shared by the flights: added to the
        #: rate command [rad/s] and to the controller output before the saturation (ControlChain's)
        self.inject_rate = [0.0, 0.0]
        self.inject_u = [0.0, 0.0]

    @property
    def needs_attitude(self) -> bool:
        return any(c is not None and c.needs_attitude for c in self.ctrls)

    def reset(self) -> None:
        for c in self.ctrls:
            if c is not None:
                c.reset()
        self.u.fill(self.safe_output)
        self.rate_cmd.fill(0.0)
        self._active[:] = False
        self._mode[:] = -1
        self._all_active = False

    def hold(self) -> None:
        """Inactive cycle of every flight (disarmed, failsafe): outputs safe, states reset."""
        if self._active.any():
            self.reset()
        else:
            self.u.fill(self.safe_output)

    def step(
        self, mode: int, sp_att: Array, sp_rate: Array, rate: Array, att: Array, valid: Mask | None = None
    ) -> Array:
        """One active cycle of every flight (see :meth:`.chain.ControlChain.step`).

        Parameters
        ----------
        mode : int
            :data:`.chain.MODE_RATE` or :data:`.chain.MODE_ATTITUDE` (the same for all flights).
        sp_att, sp_rate : numpy.ndarray
            Attitude [rad] and rate [rad/s] setpoints, shape (2,) (shared) or (2, N).
        rate, att : numpy.ndarray
            Measured body rates [rad/s] and attitudes [rad], shape (2, N).
        valid : numpy.ndarray of bool, optional
            Flights that step this cycle (default all); the others keep state and output.

        Returns
        -------
        numpy.ndarray
            Outputs ``u`` (2, N) [normalized].
        """
        if not (self._all_active and self._last_mode == mode):
            # (re)start the flights stepping now that are inactive or change mode: controllers
            # from zero state (inactive ones), the integrated command from the measured attitude
            stepping = np.ones(self.n_flights, bool) if valid is None else valid
            fresh = stepping & ~self._active
            restart = stepping & (fresh | (self._mode != mode))
            if fresh.any():
                for c in self.ctrls:
                    if c is not None:
                        c.reset_flights(fresh)
            self._int_att[:] = np.where(restart[None, :], att, self._int_att)
            self._active |= stepping
            self._mode[stepping] = mode
            self._all_active = bool(self._active.all() and np.all(self._mode == mode))
            self._last_mode = mode
        sp_att = np.asarray(sp_att, float)
        sp_rate = np.asarray(sp_rate, float)
        N = self.n_flights
        for i in range(2):
            c = self.ctrls[i]
            if mode == MODE_ATTITUDE:
                ac: Any = sp_att[i] if sp_att.ndim == 1 else sp_att[i]
                rc: Any = outer_loop_batch(
                    np.broadcast_to(ac, (N,)), att[i], float(self.gain[i]), float(self.rate_limit[i]), sp_rate[i]
                )
            else:
                rc = sp_rate[i]  # a number (shared setpoint) or (N,)
                ac = self._int_att[i].copy()
                nxt = ac + rc * self.dt
                self._int_att[i] = nxt if valid is None else np.where(valid, nxt, ac)
            if self.inject_rate[i]:
                rc = rc + self.inject_rate[i]
            if valid is None:
                self.att_cmd[i] = ac
                self.rate_cmd[i] = rc
            else:
                self.att_cmd[i] = np.where(valid, ac, self.att_cmd[i])
                self.rate_cmd[i] = np.where(valid, rc, self.rate_cmd[i])
            if c is None:
                self.u[i] = self.safe_output
                continue
            s = self._sig[i]
            used = c.used
            if used[0]:
                s[0] = rc - rate[i]  # rate_error
            if used[1]:
                s[1] = rc  # rate_cmd
            if used[2]:
                s[2] = rate[i]  # rate
            if used[3]:
                s[3] = ac - att[i]  # attitude_error
            if used[4]:
                s[4] = ac  # attitude_cmd
            if used[5]:
                s[5] = att[i]  # attitude
            u = c.step(s, valid)
            du = self.inject_u[i]
            if du:
                u = c.ctrl.saturate(u + du) if valid is None else np.where(valid, c.ctrl.saturate(u + du), u)
            self.u[i] = u
        return self.u


assert SIGNALS == ("rate_error", "rate_cmd", "rate", "attitude_error", "attitude_cmd", "attitude"), (
    "BatchControlChain.step fills the signal array in this order"
)

__all__ = ["BatchAxisController", "BatchControlChain", "BatchStateSpace", "outer_loop_batch"]
