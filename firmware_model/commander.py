"""The commander: arming, the failsafe state machine, the setpoint source, the active controllers
and the parameters pushed into the control chain (PX4's ``commander`` plus the parameter side
of ``mc_rate_control``).

It owns the decisions and their state - armed or not, which controller file is active per
axis, which setpoint drives the cycle, whether the plant link or the servos are in failsafe -
and the parameter table with its side effects. It receives what it needs (the coefficient
files, the shared :class:`~firmware_model.state.SensorState`, an event ``log`` and a
``notify`` callable for STATUSTEXT) and knows nothing of sockets, MAVLink framing or loops:
the shell (:mod:`.runtime`) calls it from the loop, the GCS room (:mod:`.gcs`) from commands.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from . import coeffs as coeffs_mod
from .axes import AXES
from .coeffs import Coefficients
from .control import setpoint as spm
from .control.chain import AXIS_ORDER, MODE_ATTITUDE, SIGNALS, AxisController, ControlChain
from .health import LinkMonitor
from .inputfile import InputFileError, read_text
from .interfaces import Addr, EventLog, FirmwareError, MavMessage, Notify
from .link import contract
from .params import MAX_FILE_BYTES as PARAMS_MAX_BYTES
from .params import ParamError, ParamTable, controller_param, default_specs, gain_param, rate_limit_param
from .state import SensorState
from .sysid_mode import SysIdControl

mavlink = contract.mavlink

#: parameter name -> axis of the controller-selection parameters (CTRL_PITCH, CTRL_ROLL)
CONTROLLER_PARAM_AXIS = {controller_param(a): a for a in AXES}
#: setpoint sources counted one by one in the run report (more are summed per link)
MAX_SOURCES = 16

#: share of the loop period the controllers' steps (both axes together) may take; the rest of
#: the cycle is the link, the sensor checks and the chain (docs/firmware.md, "Controller budget")
STEP_BUDGET_FRACTION = 0.5
#: timed steps per controller (the median counts), after a few untimed warm-up steps
STEP_TIMING_REPEATS = 31
#: the clock the steps are timed with [s] (a module attribute so that a test can replace it)
STEP_CLOCK: Callable[[], float] = time.perf_counter


def step_time_s(c: Coefficients, anti_windup: bool = True) -> float:
    """Median wall time [s] of one step of ``c``'s controller (a scratch copy, zero inputs)."""
    ctrl = AxisController(c, anti_windup=anti_windup)
    x = np.zeros(len(SIGNALS))
    for _ in range(4):
        ctrl.step(x)
    samples = []
    clock = STEP_CLOCK
    for _ in range(STEP_TIMING_REPEATS):
        t0 = clock()
        ctrl.step(x)
        samples.append(clock() - t0)
    return float(statistics.median(samples))


class ServoHealth(Protocol):
    """What the commander reads of the actuator bus (:class:`.link.can_link.CanLink`)."""

    @property
    def failsafe(self) -> bool: ...


def load_coefficients(path: str, rate_hz: float | None = None) -> Coefficients:
    """Load and validate one coefficient file, optionally checking its rate.

    Raises
    ------
    FirmwareError
        Naming the file and the problem.
    """
    try:
        c = coeffs_mod.load(path)
    except coeffs_mod.CoefficientFileError as e:
        raise FirmwareError(str(e)) from None
    if c.u_min < contract.CONTROL_MIN or c.u_max > contract.CONTROL_MAX:
        raise FirmwareError(
            f"{path}: actuator limits [{c.u_min:g}, {c.u_max:g}] leave the normalized output range "
            f"[{contract.CONTROL_MIN:g}, {contract.CONTROL_MAX:g}] of HIL_ACTUATOR_CONTROLS; rescale the controller"
        )
    if rate_hz is not None:
        try:
            coeffs_mod.check_sample_rate(c, rate_hz, "re-discretize the controller at the loop rate or change --rate")
        except coeffs_mod.CoefficientFileError as e:
            raise FirmwareError(str(e)) from None
    return c


class Commander:
    """Arming, failsafes, setpoint source, active controllers and parameters.

    Parameters
    ----------
    coeff_files : sequence of str
        Coefficient files; each names its axis, the first file of an axis is active.
    state : SensorState
        The shared sensor record (the commander reads the firmware clock from it).
    rate_hz : float, optional
        Loop rate [Hz] (default: the first file's ``sample_rate_hz``); every file must match it.
    mode : int
        Initial FLT_MODE (:data:`~firmware_model.control.chain.MODE_RATE` or ``MODE_ATTITUDE``).
    scenario : str
        Built-in setpoint (:data:`~firmware_model.control.setpoint.SCENARIOS`).
    anti_windup : bool
        Use the files' observer anti-windup gains.
    auto_arm : bool
        Arm as soon as the plant link is healthy (once).
    params_file : str, optional
        Parameter file: loaded now if it exists, written by :meth:`storage`.
    log : EventLog
        Event lines.
    notify : Notify
        STATUSTEXT to the ground stations.

    Raises
    ------
    FirmwareError
        No file, an invalid file, a rate mismatch, an unknown scenario, a bad parameter file.
    """

    def __init__(
        self,
        coeff_files: Sequence[str],
        *,
        state: SensorState,
        rate_hz: float | None = None,
        mode: int = MODE_ATTITUDE,
        scenario: str = "hold",
        anti_windup: bool = True,
        auto_arm: bool = False,
        params_file: str | None = None,
        log: EventLog,
        notify: Notify,
    ) -> None:
        self.state = state
        self.log = log
        self.notify = notify
        # ---- controllers
        if not coeff_files:
            raise FirmwareError("no coefficient file given; pass --coeffs FILE[,FILE]")
        loaded = [load_coefficients(p) for p in coeff_files]
        rate = rate_hz if rate_hz is not None else loaded[0].sample_rate_hz
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
            raise FirmwareError(f"--rate must be a positive number of Hz, got {rate!r}")
        for c in loaded:
            try:
                coeffs_mod.check_sample_rate(c, rate, "all coefficient files must be discretized at the loop rate")
            except coeffs_mod.CoefficientFileError as e:
                raise FirmwareError(str(e)) from None
        self.rate_hz = float(rate)
        self.period = 1.0 / self.rate_hz  #: [s]
        self.anti_windup = anti_windup
        #: coefficient files per axis (CTRL_<AXIS> indexes them)
        self.files: dict[str, list[str]] = {a: [] for a in AXIS_ORDER}
        first: dict[str, Coefficients] = {}
        for p, c in zip(coeff_files, loaded, strict=True):
            self.files[c.axis].append(str(p))
            first.setdefault(c.axis, c)
        self.active = dict(first)  #: axis -> active Coefficients (axes with a file only)
        self.active_index = {a: 0 for a in AXIS_ORDER}
        #: axis -> measured step time [s] of its active controller (:func:`step_time_s`)
        self.step_s: dict[str, float] = {}
        for a, c in first.items():
            self.step_s[a] = self._check_step_budget(a, c, self.files[a][0])
        self.chain = ControlChain(
            {a: AxisController(c, anti_windup=anti_windup) for a, c in first.items()},
            self.period,
            contract.SAFE_OUTPUT,
        )
        # ---- parameters
        gains = {a: coeffs_mod.outer_loop_value(first.get(a), "attitude_gain_1_s") for a in AXIS_ORDER}
        lims = {a: coeffs_mod.outer_loop_value(first.get(a), "rate_limit_rad_s") for a in AXIS_ORDER}
        self.params = ParamTable(
            default_specs(
                gains=gains, rate_limits=lims, n_ctrl={a: len(v) for a, v in self.files.items()}, mode=int(mode)
            )
        )
        #: the system-identification mode (entered by MAV_CMD_DO_SET_MODE, left on disarm)
        self.sysid = SysIdControl(self.chain, self.params.get, log, notify)
        #: called with the name of every parameter that changed (the GCS streams listen)
        self.param_listeners: list[Callable[[str], None]] = []
        self.params_file = params_file
        if scenario not in spm.SCENARIOS:
            raise FirmwareError(f"unknown scenario {scenario!r}; choose one of {', '.join(spm.SCENARIOS)}")
        self.scenario = scenario
        # ---- failsafes
        self.link = LinkMonitor(contract.HIL_LINK_TIMEOUT_S)  #: plant-link failsafe state machine
        self.servos: ServoHealth | None = None  #: the actuator bus, when there is one
        self.servo_failsafes = 0
        # ---- arming
        self.armed = False
        self.auto_arm = auto_arm
        self._auto_armed = False
        self.arm_time = 0.0  #: firmware clock at arming [s] (the scenario's time origin)
        # ---- setpoint
        self.sp = spm.Setpoint(mode=int(mode))  #: the setpoint of the current cycle
        self.ext_sp = spm.Setpoint()  #: the last valid external setpoint
        self.ext_rx_time = -math.inf  #: firmware clock [s] of the last valid external setpoint
        self.have_ext = False
        self.sp_source = "scenario"
        self.rejected_setpoints = 0
        # ---- what changed the flight from outside (the run report; the SITL verdict reads it)
        #: accepted SET_ATTITUDE_TARGET per source ``"<link> <host>:<port>"`` (at most
        #: :data:`MAX_SOURCES` sources, later ones counted under ``"<link> other"``)
        self.setpoint_sources: dict[str, int] = {}
        #: parameter name -> changes accepted while armed
        self.params_set_armed: dict[str, int] = {}
        # ---- stored parameters last (they may switch controllers)
        if params_file and Path(params_file).exists():
            self.load_params_file()
        self.apply_params()

    # ------------------------------------------------------------------ parameters
    def apply_params(self) -> None:
        """Push the parameters into the control chain and the link monitor."""
        p = self.params
        for i, axis in enumerate(AXIS_ORDER):
            self.chain.gain[i] = p.get(gain_param(axis))
            self.chain.rate_limit[i] = p.get(rate_limit_param(axis))
        self.link.timeout_s = p.get("HIL_TIMEOUT_S")

    def select_controller(self, axis: str, idx: int) -> None:
        """(Re)load the idx-th file of ``axis`` from disk; raises FirmwareError, keeping the old one."""
        files = self.files[axis]
        if not files:
            raise FirmwareError(f"no {axis} coefficient file was given")
        path = files[idx]
        c = load_coefficients(path, self.rate_hz)
        if c.axis != axis:
            raise FirmwareError(f"{path}: now declares axis {c.axis!r}, expected {axis!r}")
        self.step_s[axis] = self._check_step_budget(axis, c, path)
        self.chain.set_controller(axis, AxisController(c, anti_windup=self.anti_windup))
        self.active[axis] = c
        self.active_index[axis] = idx
        self.log("reload", axis=axis, file=path, method=c.method, order=c.order, sha256=c.sha256[:12])

    def _check_step_budget(self, axis: str, c: Coefficients, path: str) -> float:
        """Time ``c``'s step; FirmwareError when both axes' steps would overrun the budget.

        The budget is :data:`STEP_BUDGET_FRACTION` of the loop period; the other axis counts
        with its active controller's measured step time. Returns ``c``'s step time [s].
        """
        t = step_time_s(c, self.anti_windup)
        other = sum(v for a, v in self.step_s.items() if a != axis)
        budget = STEP_BUDGET_FRACTION * self.period
        if t + other > budget:
            raise FirmwareError(
                f"{path}: one step of this {c.order}-state controller takes {t * 1e6:.0f} us"
                + (f" (+{other * 1e6:.0f} us for the other axis)" if other else "")
                + f", more than {STEP_BUDGET_FRACTION:.0%} of the {self.period * 1e6:.0f} us loop period at "
                f"{self.rate_hz:g} Hz; reduce its order or the loop rate"
            )
        return t

    def set_param(self, name: str, value: float) -> tuple[bool, str]:
        """Range-check, apply side effects, store. Returns (accepted, message)."""
        try:
            v = self.params.check(name, value)
        except ParamError as e:
            return False, str(e)
        axis = CONTROLLER_PARAM_AXIS.get(name)
        if axis is not None:
            if self.armed:
                return False, f"{name}: disarm before switching controllers"
            if not self.files[axis]:  # no file for this axis: index 0 means "none", nothing to load
                self.params.set(name, v)
                self._changed(name)
                return True, ""
            try:
                self.select_controller(axis, int(v))
            except FirmwareError as e:
                self.log("reload_refused", axis=axis, error=json.dumps(str(e)))
                return False, f"{name}: file refused, old kept"
        self.params.set(name, v)
        self.apply_params()
        if self.armed:
            self.params_set_armed[name] = self.params_set_armed.get(name, 0) + 1
        self._changed(name)
        return True, ""

    def _changed(self, name: str) -> None:
        for listener in self.param_listeners:
            listener(name)

    def load_params_file(self) -> None:
        """Load and apply the parameter file; raises FirmwareError naming it."""
        path = str(self.params_file)
        try:
            text = read_text(path, max_bytes=PARAMS_MAX_BYTES, what="parameter file")
        except InputFileError as e:
            raise FirmwareError(str(e)) from None
        try:
            vals = self.params.parse_file(text, path)
        except ParamError as e:
            raise FirmwareError(str(e)) from None
        for name, v in vals.items():
            ok, msg = self.set_param(name, v)
            if not ok:
                raise FirmwareError(f"{path}: {msg}")
        self.log("params_loaded", file=path, count=len(vals))

    def save_params_file(self) -> None:
        """Write the parameter file atomically (temporary name, then rename)."""
        path = Path(str(self.params_file))
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(self.params.dumps())
        tmp.replace(path)
        self.log("params_saved", file=str(path), count=len(self.params))

    def storage(self, action: int) -> int:
        """MAV_CMD_PREFLIGHT_STORAGE param1: 0 load, 1 save, 2 reset to defaults. Returns MAV_RESULT."""
        if action not in (0, 1, 2):
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        if self.armed:
            self.notify(mavlink.MAV_SEVERITY_WARNING, "Param storage: disarm first")
            return int(mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        if action == 2:  # reset to defaults
            for s in self.params.specs:
                self.set_param(s.name, s.default)
            self.log("params_reset")
            return int(mavlink.MAV_RESULT_ACCEPTED)
        if not self.params_file:
            self.notify(mavlink.MAV_SEVERITY_WARNING, "Param storage: no --params file")
            return int(mavlink.MAV_RESULT_FAILED)
        try:
            if action == 1:
                self.save_params_file()
            else:
                self.load_params_file()
        except (FirmwareError, OSError) as e:
            self.log("params_storage_failed", error=json.dumps(str(e)))
            self.notify(mavlink.MAV_SEVERITY_ERROR, "Param storage failed")
            return int(mavlink.MAV_RESULT_FAILED)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    # ------------------------------------------------------------------ arming
    def arm(self, source: str) -> int:
        """Arm (needs a controller and a healthy plant link). Returns MAV_RESULT."""
        if self.armed:
            return int(mavlink.MAV_RESULT_ACCEPTED)
        if not any(c is not None for c in self.chain.ctrls):
            self.notify(mavlink.MAV_SEVERITY_WARNING, "Arming refused: no controller loaded")
            return int(mavlink.MAV_RESULT_DENIED)
        if not self.link.healthy:
            self.notify(mavlink.MAV_SEVERITY_WARNING, "Arming refused: no healthy HIL link")
            self.log("arm_refused", reason="no_hil_link", source=source)
            return int(mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        self.armed = True
        self.arm_time = self.state.fw_time
        self.chain.reset()
        self.log("armed", source=source)
        self.notify(mavlink.MAV_SEVERITY_INFO, "Armed")
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def disarm(self, source: str) -> int:
        """Disarm (outputs to their safe value). Returns MAV_RESULT."""
        if self.armed:
            self.sysid.leave("disarmed")
            self.armed = False
            self.chain.hold()
            self.log("disarmed", source=source)
            self.notify(mavlink.MAV_SEVERITY_INFO, "Disarmed")
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def housekeeping(self, now: float, peer: Addr | None) -> None:
        """Link-loss check at ``now`` [s, monotonic] and the one-time auto-arm."""
        self.on_link_event(self.link.poll(now), peer)
        if self.auto_arm and not self._auto_armed and self.link.healthy:
            self._auto_armed = True
            self.arm("auto")

    # ------------------------------------------------------------------ failsafes
    @property
    def servo_failsafe(self) -> bool:
        """The servo-Status failsafe (CAN actuator bus) is active."""
        return self.servos is not None and self.servos.failsafe

    def flying(self, have_rate: bool) -> bool:
        """Whether this cycle steps the controllers (armed, no failsafe, a gyro sample seen);
        otherwise the chain holds its safe outputs."""
        return self.armed and self.link.healthy and have_rate and not self.servo_failsafe

    def on_link_event(self, ev: str | None, peer: Addr | None) -> None:
        """A plant-link transition from the :class:`~firmware_model.health.LinkMonitor`."""
        if ev is None:
            return
        if ev == "lost":
            self.log("failsafe", reason="hil_link_lost", timeout_s=self.link.timeout_s, armed=self.armed)
            self.notify(mavlink.MAV_SEVERITY_CRITICAL, "HIL link lost: failsafe, outputs safe")
        elif ev == "restored":
            self.log("recovered", reason="hil_link_restored")
            self.notify(mavlink.MAV_SEVERITY_NOTICE, "HIL link restored")
        elif ev == "connected":
            self.log("hil_connected", peer=f"{peer[0]}:{peer[1]}" if peer else "?")
            self.notify(mavlink.MAV_SEVERITY_INFO, "HIL link up")

    def on_servo_event(self, ev: str | None, lost_ids: Sequence[int], timeout_s: float) -> None:
        """A servo-Status transition of the actuator bus (``"lost"``, ``"restored"``, ``"connected"``)."""
        if ev is None:
            return
        if ev == "lost":
            self.servo_failsafes += 1
            ids = ",".join(str(a) for a in lost_ids)
            self.log("failsafe", reason="servo_status_lost", actuators=ids, timeout_s=timeout_s, armed=self.armed)
            self.notify(mavlink.MAV_SEVERITY_CRITICAL, "Servo status lost: failsafe, outputs safe")
        elif ev == "restored":
            self.log("recovered", reason="servo_status_restored")
            self.notify(mavlink.MAV_SEVERITY_NOTICE, "Servo status restored")
        elif ev == "connected":
            self.log("servos_connected")

    # ------------------------------------------------------------------ setpoint
    @property
    def needs_attitude(self) -> bool:
        """Whether a lockstep cycle must wait for this sample's attitude."""
        return self.params.get("FLT_MODE") == MODE_ATTITUDE or self.chain.needs_attitude or self.have_ext

    def on_attitude_target(self, m: MavMessage, link: str = "gcs", addr: Addr | None = None) -> None:
        """SET_ATTITUDE_TARGET from ``addr`` on ``link`` (``"gcs"`` or ``"hil"``): the external
        setpoint (counted per source), or a rejection."""
        ok = spm.decode_attitude_target(
            m.type_mask, m.q, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust, self.ext_sp
        )
        if ok:
            self.have_ext = True
            self.ext_rx_time = self.state.fw_time  # firmware clock: deterministic in lockstep
            src = self.setpoint_sources
            key = f"{link} {addr[0]}:{addr[1]}" if addr is not None else link
            if key not in src and len(src) >= MAX_SOURCES:
                key = f"{link} other"
            src[key] = src.get(key, 0) + 1
        else:
            self.rejected_setpoints += 1

    def update_setpoint(self) -> spm.Setpoint:
        """This cycle's setpoint (external, scenario or hold), limited; returns :attr:`sp`."""
        p = self.params
        now = self.state.fw_time
        src = spm.select_source(int(p.get("SP_SOURCE")), self.have_ext, now - self.ext_rx_time, p.get("SP_TIMEOUT_S"))
        sp = self.sp
        if src == "external":
            e = self.ext_sp
            sp.mode, sp.type_mask, sp.thrust, sp.yaw_rate = e.mode, e.type_mask, e.thrust, e.yaw_rate
            sp.att[0], sp.att[1], sp.rate[0], sp.rate[1] = e.att[0], e.att[1], e.rate[0], e.rate[1]
        else:
            name = self.scenario if src == "scenario" else "hold"
            spm.scenario(name, now - self.arm_time, p.get("SCN_AMP"), int(p.get("FLT_MODE")), sp)
        if src != self.sp_source:
            self.log("setpoint_source", source=src)
            self.sp_source = src
        spm.limit(sp, p.get("SP_ATT_MAX"), p.get("SP_RATE_MAX"))
        return sp


__all__ = ["CONTROLLER_PARAM_AXIS", "MAX_SOURCES", "Commander", "ServoHealth", "load_coefficients"]
