"""The per-cycle control chain: outer attitude loop -> rate controller per axis -> saturation.

Pure: arrays in, arrays out, no sockets, no files, no clocks. The runtime
(:mod:`firmware_model.runtime`) feeds it the latest accepted sensor values and setpoints.

Axis order in every array here is :data:`AXIS_ORDER` (:data:`firmware_model.axes.ARRAY_ORDER`,
roll then pitch), which is also the ``HIL_ACTUATOR_CONTROLS.controls`` index
(:data:`firmware_model.axes.CONTROL_INDEX`).

Signals a controller can take (by name, :data:`firmware_model.coeffs.KNOWN_INPUTS`)::

    rate_cmd        rate command [rad/s] (outer-loop output in attitude mode, setpoint in rate mode)
    rate            measured body rate [rad/s]
    rate_error      rate_cmd - rate [rad/s]
    attitude_cmd    attitude command [rad] (setpoint in attitude mode; in rate mode the integral
                    of the rate setpoint, started at the measured attitude)
    attitude        measured attitude [rad]
    attitude_error  attitude_cmd - attitude [rad]

A controller whose inputs include ``attitude_cmd`` or ``attitude`` (dynamic inversion) carries
its own outer loop: the firmware's outer loop output then only appears in ATTITUDE_TARGET.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..axes import ARRAY_ORDER
from ..coeffs import KNOWN_INPUTS
from .pid import RateLaw, rate_law
from .statespace import StateSpaceController

if TYPE_CHECKING:
    from ..coeffs import Coefficients

#: the axes in array order, :data:`firmware_model.axes.ARRAY_ORDER` (this name kept for importers)
AXIS_ORDER = ARRAY_ORDER
MODE_RATE = 0
MODE_ATTITUDE = 1

#: signal vector layout (index of each known input in the per-axis signal array)
SIGNALS = tuple(KNOWN_INPUTS)
_SIG = {name: i for i, name in enumerate(SIGNALS)}
_ATTITUDE_INPUTS = ("attitude_cmd", "attitude", "attitude_error")


def outer_loop(att_cmd: float, att: float, gain: float, rate_limit: float, rate_ff: float = 0.0) -> float:
    """Proportional attitude loop with a rate-command limit.

    Parameters
    ----------
    att_cmd, att : float
        Commanded and measured attitude [rad].
    gain : float
        Attitude gain [1/s].
    rate_limit : float
        Symmetric limit of the returned rate command [rad/s].
    rate_ff : float
        Rate feed-forward added before the limit [rad/s].

    Returns
    -------
    float
        Rate command [rad/s].
    """
    r = gain * (att_cmd - att) + rate_ff
    if r > rate_limit:
        return rate_limit
    if r < -rate_limit:
        return -rate_limit
    return r


def law_of(coeffs: Coefficients, *, anti_windup: bool = True) -> StateSpaceController | RateLaw:
    """The law a coefficient file asks the firmware to run: its ``law`` section's PID law
    (:mod:`.pid`), else its discrete state space (``anti_windup`` only applies to the latter)."""
    if coeffs.law is not None:
        return rate_law(coeffs.law, coeffs.dt, coeffs.u_min, coeffs.u_max)
    return StateSpaceController.from_coefficients(coeffs, anti_windup=anti_windup)


class AxisController:
    """One axis: a discrete controller plus the map from named signals to its input vector.

    Parameters
    ----------
    coeffs : firmware_model.coeffs.Coefficients
        A validated coefficient file.
    anti_windup : bool
        Use the file's ``anti_windup.L`` (observer form); ``False`` runs the plain controller.
    """

    __slots__ = ("coeffs", "ctrl", "idx", "e", "needs_attitude", "own_outer_loop", "v", "u")

    def __init__(self, coeffs: Coefficients, *, anti_windup: bool = True) -> None:
        self.coeffs = coeffs
        self.ctrl: StateSpaceController | RateLaw = law_of(coeffs, anti_windup=anti_windup)
        names = coeffs.input_names
        self.idx = np.array([_SIG[n] for n in names], dtype=np.intp)
        self.e = np.zeros(len(names))
        self.needs_attitude = any(n in _ATTITUDE_INPUTS for n in names)
        self.own_outer_loop = "attitude_cmd" in names or "attitude" in names
        self.v = 0.0  # last unsaturated command
        self.u = 0.0  # last saturated command

    def reset(self) -> None:
        self.ctrl.reset()
        self.e.fill(0.0)
        self.v = self.u = 0.0

    def step(self, sig: NDArray[np.float64]) -> float:
        """Build the input vector from the signal array ``sig`` (layout :data:`SIGNALS`) and step.

        Returns the saturated command [normalized]; the state update uses observer-form
        anti-windup with the saturated value.
        """
        np.take(sig, self.idx, out=self.e)
        c = self.ctrl
        v = c.output(self.e)
        u = c.u_max if v > c.u_max else (c.u_min if v < c.u_min else v)
        c.update(self.e, v, u)
        self.v = v
        self.u = u
        return u


class ControlChain:
    """Both axes: setpoint -> outer loop -> rate controllers -> saturated outputs.

    Parameters
    ----------
    controllers : dict
        ``{"roll": AxisController | None, "pitch": AxisController | None}``; an axis without a
        controller outputs ``safe_output``.
    dt : float
        Cycle period [s] (used to integrate the rate setpoint into an attitude command).
    safe_output : float
        Output of every axis when inactive (disarmed / failsafe) or without a controller.

    Attributes
    ----------
    gain, rate_limit : numpy.ndarray
        Outer-loop gain [1/s] and rate-command limit [rad/s] per axis (roll, pitch); the runtime
        writes them from the parameters.
    u : numpy.ndarray
        Outputs of the last cycle (roll, pitch) [normalized].
    rate_cmd, att_cmd : numpy.ndarray
        Rate command [rad/s] and attitude command [rad] of the last cycle.
    """

    def __init__(self, controllers: Mapping[str, AxisController | None], dt: float, safe_output: float = 0.0) -> None:
        self.ctrls = [controllers.get(a) for a in AXIS_ORDER]
        self.dt = float(dt)
        self.safe_output = float(safe_output)
        self.gain = np.zeros(2)
        self.rate_limit = np.full(2, np.inf)
        self.u = np.full(2, self.safe_output)
        self.rate_cmd = np.zeros(2)
        self.att_cmd = np.zeros(2)
        self._int_att = np.zeros(2)
        #: system-identification injection per axis (roll, pitch): added to the rate command
        #: [rad/s] and to the controller's output ahead of the saturation [normalized]
        #: (:mod:`firmware_model.control.sysid`; zero otherwise)
        self.inject_rate = [0.0, 0.0]
        self.inject_u = [0.0, 0.0]
        self._sig = np.zeros((2, len(SIGNALS)))
        self._active = False
        self._mode = -1

    @property
    def needs_attitude(self) -> bool:
        """Whether any loaded controller takes an attitude input."""
        return any(c is not None and c.needs_attitude for c in self.ctrls)

    def set_controller(self, axis: str, ctrl: AxisController | None) -> None:
        """Replace an axis's controller (the runtime only does this while disarmed)."""
        self.ctrls[AXIS_ORDER.index(axis)] = ctrl
        if ctrl is not None:
            ctrl.reset()

    def reset(self) -> None:
        for c in self.ctrls:
            if c is not None:
                c.reset()
        self.u.fill(self.safe_output)
        self.rate_cmd.fill(0.0)
        self._active = False
        self._mode = -1

    def hold(self) -> None:
        """Inactive cycle (disarmed, failsafe): outputs to their safe value, states reset."""
        if self._active:
            self.reset()
        else:
            self.u.fill(self.safe_output)

    def step(
        self, mode: int, sp_att: Sequence[float], sp_rate: Sequence[float], rate: Sequence[float], att: Sequence[float]
    ) -> NDArray[np.float64]:
        """One active cycle.

        Parameters
        ----------
        mode : int
            :data:`MODE_RATE` or :data:`MODE_ATTITUDE`.
        sp_att : sequence of float
            Attitude setpoint (roll, pitch) [rad]; used in attitude mode.
        sp_rate : sequence of float
            Rate setpoint (roll, pitch) [rad/s]: the command in rate mode, a feed-forward in
            attitude mode.
        rate, att : sequence of float
            Measured body rates [rad/s] and attitude [rad] (roll, pitch).

        Returns
        -------
        numpy.ndarray
            The outputs ``u`` (roll, pitch) [normalized], saturated to each file's limits.
        """
        if not self._active or mode != self._mode:
            # (re)start: controllers from zero state, the integrated command from the attitude
            if not self._active:
                for c in self.ctrls:
                    if c is not None:
                        c.reset()
            self._int_att[0] = att[0]
            self._int_att[1] = att[1]
            self._active = True
            self._mode = mode
        sig = self._sig
        for i in range(2):
            if mode == MODE_ATTITUDE:
                ac = sp_att[i]
                rc = outer_loop(ac, att[i], self.gain[i], self.rate_limit[i], sp_rate[i])
            else:
                rc = sp_rate[i]
                ac = self._int_att[i]
                self._int_att[i] = ac + rc * self.dt
            rc += self.inject_rate[i]
            self.att_cmd[i] = ac
            self.rate_cmd[i] = rc
            s = sig[i]
            s[0] = rc - rate[i]  # rate_error
            s[1] = rc  # rate_cmd
            s[2] = rate[i]  # rate
            s[3] = ac - att[i]  # attitude_error
            s[4] = ac  # attitude_cmd
            s[5] = att[i]  # attitude
            c = self.ctrls[i]
            if c is None:
                self.u[i] = self.safe_output
            else:
                u = c.step(s)
                du = self.inject_u[i]
                if du:
                    u += du
                    u = c.ctrl.u_max if u > c.ctrl.u_max else (c.ctrl.u_min if u < c.ctrl.u_min else u)
                self.u[i] = u
        return self.u


assert SIGNALS == ("rate_error", "rate_cmd", "rate", "attitude_error", "attitude_cmd", "attitude"), (
    "ControlChain.step fills the signal array in this order"
)
