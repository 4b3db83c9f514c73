"""Airframe files: the one place plant numbers, uncertainty ranges, design weights and limits live.

An airframe file is TOML (see ``fcsitl/data/joker3.toml``). :func:`load_airframe` reads it by
the input rules of :mod:`fcsitl.inputs` (a regular file of at most 1 MiB, strict UTF-8, nesting
and finite numbers checked), validates it and returns an :class:`Airframe`; every error is one
line naming the file and the offending key.

This module is data and validation only (numpy, no python-control): the plant simulator and the
SITL orchestrator load airframes without paying for the design stack. :meth:`Weight.tf` and
:meth:`Weight.ss` import python-control when called.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.axes import AXES
from firmware_model.coeffs import DEFAULT_ATTITUDE_GAIN_1_S, DEFAULT_RATE_LIMIT_RAD_S, MAX_RATE_HZ, MIN_RATE_HZ

from . import inputs
from .errors import AirframeError

if TYPE_CHECKING:  # python-control is imported by the methods that build LTI objects
    import control as ct

SHIPPED = {"joker3": "joker3.toml"}


@dataclass(frozen=True)
class Weight:
    """A rational weight ``gain * num(s) / den(s)`` (coefficients highest power first)."""

    gain: float
    num: tuple[float, ...]
    den: tuple[float, ...]

    def tf(self) -> ct.TransferFunction:
        """The weight as a transfer function."""
        import control as ct

        return ct.tf(self.gain * np.asarray(self.num, float), np.asarray(self.den, float))

    def ss(self) -> ct.StateSpace:
        """Minimal state-space realization (static weights give a 0-state system)."""
        import control as ct

        if len(self.den) == 1 and len(self.num) == 1:
            return ct.ss([], [], [], [[self.gain * self.num[0] / self.den[0]]])
        return ct.ss(self.tf())

    def as_dict(self) -> dict:
        return {"gain": self.gain, "num": list(self.num), "den": list(self.den)}


@dataclass(frozen=True)
class Axis:
    """One rate axis: second-order rate dynamics, uncertainty, weights and limits."""

    name: str
    rate: str
    attitude: str
    input: str
    wn: float  # natural frequency [rad/s]
    zeta: float  # damping ratio [-]
    dc_gain: float  # [rad/s per unit input]
    pm: float
    pc: float
    pk: float
    wp: Weight
    wu: Weight
    w1: Weight
    w2: Weight
    di_wn: float  # DI desired-dynamics natural frequency [rad/s]
    di_zeta: float
    di_attitude_gain: float  # [1/s]
    u_min: float
    u_max: float
    u_rate_limit: float  # [1/s]
    servo_bandwidth: float  # [rad/s]
    #: the servo bandwidth's uncertain range for µ on the flown plant [rad/s] (default: the value alone)
    servo_bandwidth_range: tuple[float, float]
    attitude_gain: float  # outer loop for the robust rate loops [1/s]
    rate_cmd_limit: float  # [rad/s]
    #: the control weight of the flown designs (``weights.wu_flown``; None: ``wu``)
    wu_flown: Weight | None = None

    @property
    def m(self) -> float:
        """Nominal 'mass' 1/wn^2 of the mass-damper-spring form [s^2]."""
        return 1.0 / self.wn**2

    @property
    def c(self) -> float:
        """Nominal 'damping' 2 zeta / wn [s]."""
        return 2.0 * self.zeta / self.wn

    @property
    def k(self) -> float:
        """Nominal 'spring' (1 in the thesis's normalization; the DC gain scales the input) [-]."""
        return 1.0


@dataclass(frozen=True)
class Airframe:
    name: str
    description: str
    loop_rate_hz: float
    axes: dict[str, Axis]
    source: str = ""
    raw: dict = field(default_factory=dict, repr=False, compare=False)
    #: the ``[plant]`` section: rotor model, servo and sensor paths (defaults: today's simulator)
    plant: PlantData = field(default_factory=lambda: PlantData())
    #: transport delay of the actuator command the flown design model assumes [s]
    transport_delay_s: float = 0.0
    #: its uncertain range for µ on the flown plant [s] (default: the value alone)
    transport_delay_range_s: tuple[float, float] = (0.0, 0.0)
    #: loop periods between a sample and the command computed from it reaching the servo [-]
    computation_delay_samples: int = 0

    def axis(self, name: str) -> Axis:
        try:
            return self.axes[name]
        except KeyError:
            raise AirframeError(f"airframe {self.name!r} has no axis {name!r}; axes: {', '.join(self.axes)}") from None


def _get(tbl: dict, key: str, where: str):
    if not isinstance(tbl, dict):
        raise AirframeError(f"'{where}' must be a table, got {inputs.short(tbl)}")
    if key not in tbl:
        raise AirframeError(f"missing key '{where}.{key}'" if where else f"missing table '[{key}]'")
    return tbl[key]


def _num(tbl: dict, key: str, where: str, *, positive=False, nonneg=False, default: float | None = None, **kw) -> float:
    """``tbl[key]`` as a finite number (:func:`fcsitl.inputs.number`, naming ``where.key``)."""
    return inputs.number(
        tbl, key, f"{where}.{key}", error=AirframeError, default=default, positive=positive, nonneg=nonneg, **kw
    )


def _name(tbl: dict, key: str, where: str, default: str) -> str:
    return inputs.string(tbl, key, f"{where}.{key}", error=AirframeError, default=default)


def _weight(tbl: dict, key: str, where: str, *, integrator_ok: bool = False) -> Weight:
    w = _get(tbl, key, where)
    name = f"{where}.{key}"
    if not isinstance(w, dict):
        raise AirframeError(f"'{name}' must be a table {{gain, num, den}}")
    gain = _num(w, "gain", name)
    polys = []
    for part in ("num", "den"):
        p = _get(w, part, name)
        if (
            not isinstance(p, list)
            or not p
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in p)
        ):
            raise AirframeError(f"'{name}.{part}' must be a non-empty list of finite numbers")
        p = list(np.trim_zeros(np.asarray(p, float), "f"))
        if not p:
            raise AirframeError(f"'{name}.{part}' is all zeros")
        polys.append(tuple(float(x) for x in p))
    num, den = polys
    if len(num) > len(den):
        raise AirframeError(
            f"'{name}' is not proper: numerator degree {len(num) - 1} > denominator degree {len(den) - 1}"
        )
    if len(den) > 1:
        # performance weights must be strictly stable; loop-shaping weights may integrate
        worst = float(np.max(np.real(np.roots(den))))
        if worst > 0 or (worst >= 0 and not integrator_ok):
            raise AirframeError(f"'{name}' must be stable: denominator {list(den)} has a root with Re s = {worst:g}")
    return Weight(gain, num, den)


def _range(tbl: dict, key: str, where: str, value: float, *, positive: bool) -> tuple[float, float]:
    """The optional ``[lo, hi]`` of ``where.key`` around ``value`` (absent: ``(value, value)``)."""
    name = f"{where}.{key}"
    if key not in tbl:
        return (value, value)
    lo, hi = inputs.number_list(tbl, key, name, error=AirframeError, length=2)
    if not lo <= value <= hi or (positive and lo <= 0) or lo < 0:
        raise AirframeError(
            f"'{name}' = [{lo:g}, {hi:g}] must satisfy {'0 <' if positive else '0 <='} min <= {value:g} (the nominal value) <= max"
        )
    return (lo, hi)


def parse_airframe(data: dict, source: str = "<dict>") -> Airframe:
    """Validate a parsed airframe table and build an :class:`Airframe`.

    Raises
    ------
    AirframeError
        Naming the key that is missing, malformed or physically impossible.
    """
    af = _get(data, "airframe", "")
    where = "airframe"
    name = _get(af, "name", where)
    if not isinstance(name, str) or not name:
        raise AirframeError("'airframe.name' must be a non-empty string")
    rate = _num(af, "loop_rate_hz", where, positive=True, lo=MIN_RATE_HZ, hi=MAX_RATE_HZ)
    axes_tbl = _get(data, "axes", "")
    if not isinstance(axes_tbl, dict):
        raise AirframeError("'axes' must be a table with [axes.pitch] and [axes.roll]")
    axes = {}
    for ax in AXES:
        if ax not in axes_tbl:
            raise AirframeError(f"missing axis 'axes.{ax}'")
        t = axes_tbl[ax]
        w = f"axes.{ax}"
        unc = _get(t, "uncertainty", w)
        wts = _get(t, "weights", w)
        ls = _get(t, "lsdp", w)
        di = _get(t, "di", w)
        act = _get(t, "actuator", w)
        ol = t.get("outer_loop", {})  # optional: the firmware's fallback (firmware_model.coeffs)
        if not isinstance(ol, dict):
            raise AirframeError(f"'{w}.outer_loop' must be a table")
        zeta = _num(t, "damping", w)
        if zeta <= 0:
            raise AirframeError(f"'{w}.damping' must be > 0 (a physical, stable rate mode), got {zeta}")
        pcts = {}
        for p in ("pm", "pc", "pk"):
            v = _num(unc, p, f"{w}.uncertainty", nonneg=True)
            if v >= 1:
                raise AirframeError(
                    f"'{w}.uncertainty.{p}' = {v} must be < 1: the parameter would reach zero or change sign"
                )
            pcts[p] = v
        u_min = _num(act, "min", f"{w}.actuator")
        u_max = _num(act, "max", f"{w}.actuator")
        if not u_min < u_max:
            raise AirframeError(f"'{w}.actuator.min' ({u_min}) must be below '{w}.actuator.max' ({u_max})")
        bw = _num(act, "servo_bandwidth_rad_s", f"{w}.actuator", positive=True)
        axes[ax] = Axis(
            name=ax,
            rate=_name(t, "rate", w, "q" if ax == "pitch" else "p"),
            attitude=_name(t, "attitude", w, "theta" if ax == "pitch" else "phi"),
            input=_name(t, "input", w, "delta"),
            wn=_num(t, "natural_frequency_rad_s", w, positive=True),
            zeta=zeta,
            dc_gain=_num(t, "dc_gain", w, positive=True),
            **pcts,
            wp=_weight(wts, "wp", f"{w}.weights"),
            wu=_weight(wts, "wu", f"{w}.weights"),
            wu_flown=_weight(wts, "wu_flown", f"{w}.weights") if "wu_flown" in wts else None,
            w1=_weight(ls, "w1", f"{w}.lsdp", integrator_ok=True),
            w2=_weight(ls, "w2", f"{w}.lsdp", integrator_ok=True),
            di_wn=_num(di, "natural_frequency_rad_s", f"{w}.di", positive=True),
            di_zeta=_num(di, "damping", f"{w}.di", positive=True),
            di_attitude_gain=_num(di, "attitude_gain_1_s", f"{w}.di", positive=True),
            u_min=u_min,
            u_max=u_max,
            u_rate_limit=_num(act, "rate_limit_per_s", f"{w}.actuator", positive=True),
            servo_bandwidth=bw,
            servo_bandwidth_range=_range(act, "servo_bandwidth_range_rad_s", f"{w}.actuator", bw, positive=True),
            attitude_gain=_num(
                ol, "attitude_gain_1_s", f"{w}.outer_loop", positive=True, default=DEFAULT_ATTITUDE_GAIN_1_S
            ),
            rate_cmd_limit=_num(
                ol, "rate_limit_rad_s", f"{w}.outer_loop", positive=True, default=DEFAULT_RATE_LIMIT_RAD_S
            ),
        )
    delay = _num(af, "transport_delay_s", where, nonneg=True, default=0.0, hi=1.0)
    return Airframe(
        transport_delay_s=delay,
        transport_delay_range_s=_range(af, "transport_delay_range_s", where, delay, positive=False),
        computation_delay_samples=int(
            inputs.integer(
                af,
                "computation_delay_samples",
                f"{where}.computation_delay_samples",
                error=AirframeError,
                default=0,
                lo=0,
                hi=100,
            )
        ),
        name=name,
        description=_name(af, "description", where, ""),
        loop_rate_hz=rate,
        axes=axes,
        source=source,
        raw=data,
        plant=parse_plant(data.get("plant", {}), rate, axes),
    )


def load_airframe(path_or_name: str | Path | None = None) -> Airframe:
    """Load an airframe by shipped name (``"joker3"``, the default) or by TOML file path.

    Raises
    ------
    AirframeError
        One line naming the file and the key: an unreadable or non-regular file, one over
        :data:`fcsitl.inputs.MAX_TOML_BYTES`, not UTF-8, not TOML, nested too deep, or a value
        that is missing, of the wrong type or out of range.
    """
    if path_or_name is None:
        path_or_name = "joker3"
    key = str(path_or_name)
    if key in SHIPPED:
        source = f"shipped:{key}"
        data = inputs.parse_toml(inputs.shipped_text(SHIPPED[key]), source, what="airframe file", error=AirframeError)
    else:
        p = Path(key)
        if not p.exists():
            raise AirframeError(
                f"airframe {key!r} is neither a shipped airframe ({', '.join(SHIPPED)}) nor an existing file"
            )
        source = str(p)
        data = inputs.read_toml(p, what="airframe file", error=AirframeError)
    try:
        return parse_airframe(data, source)
    except AirframeError as e:
        raise AirframeError(f"{source}: {e}") from None


def resolve_axis(axis: Axis | str) -> Axis:
    """An :class:`Axis` as given, or the axis of that name of the shipped default airframe.

    Parameters
    ----------
    axis : Axis or str
        An axis, or an axis name (``"pitch"``, ``"roll"``) of the ``joker3`` airframe.

    Returns
    -------
    Axis
    """
    if isinstance(axis, str):
        return load_airframe().axis(axis)
    return axis


def airframe_text(path_or_name: str | Path | None = None) -> str:
    """The raw TOML text of an airframe (for provenance hashing)."""
    key = str(path_or_name or "joker3")
    if key in SHIPPED:
        return inputs.shipped_text(SHIPPED[key])
    return inputs.input_text(key, what="airframe file", error=AirframeError)


# ==============================================================================================
# [plant]: the plant the simulator and the coupled-loop analysis fly beyond the design model
# (rotor-fuselage coupling, second-order servos, the gyro path). Raw data as typed in the file;
# the derived rotor parameters are computed by :mod:`fcsitl.models.rotor`. docs/plant.md.

#: the plant models a scenario can choose (``plant.model``) and their servos (``plant.servo``)
PLANT_MODELS = ("design", "rotor")
SERVO_MODELS = ("first_order", "second_order", "ideal")
#: rotor coupling keys, their units, and what they couple (``[plant.rotor.coupling]``)
COUPLING_KEYS = {
    "A_b": "-",  # lateral flap b -> longitudinal flap a
    "B_a": "-",  # longitudinal flap a -> lateral flap b
    "M_b": "1/s^2",  # lateral flap b -> pitch acceleration
    "L_a": "1/s^2",  # longitudinal flap a -> roll acceleration
    "A_lat": "rad",  # lateral cyclic -> longitudinal flap (per unit cyclic)
    "B_lon": "rad",  # longitudinal cyclic -> lateral flap (per unit cyclic)
}
#: keys of ``[plant.rotor.stabilizer_bar]`` besides ``enabled``
BAR_KEYS = ("tau_s", "C_lon", "D_lat", "A_c", "B_d")


@dataclass(frozen=True)
class StabilizerBarData:
    """Optional stabilizer-bar state pair (Mettler, Tischler, Kanade).

    ``tau_s c' = -c - tau_s q + C_lon d_lon``, ``tau_s d' = -d - tau_s p + D_lat d_lat``; the bar
    adds ``A_c c`` to the longitudinal and ``B_d d`` to the lateral flap equation.
    """

    enabled: bool = False
    tau_s: float | None = None  # bar time constant [s] (required when enabled)
    C_lon: float = 0.0  # longitudinal cyclic -> bar [rad per unit cyclic]
    D_lat: float = 0.0  # lateral cyclic -> bar [rad per unit cyclic]
    A_c: float = 0.0  # bar -> longitudinal flap [-]
    B_d: float = 0.0  # bar -> lateral flap [-]


@dataclass(frozen=True)
class RotorData:
    """``[plant.rotor]``: fuselage rate damping, coupling terms, typical coupling, stabilizer bar.

    The on-axis flap parameters (time constants, flap-moment and control derivatives) are not
    stored: they are derived from the axes' identified ``wn``, ``zeta`` and ``dc_gain``.
    """

    M_q: float = 0.0  # pitch rate damping [1/s]
    L_p: float = 0.0  # roll rate damping [1/s]
    coupling: dict[str, float] = field(default_factory=lambda: dict.fromkeys(COUPLING_KEYS, 0.0))
    #: the reference coupling the analysis scales (``A_b``, ``B_a``); zero when the file gives none
    typical_coupling: dict[str, float] = field(default_factory=lambda: {"A_b": 0.0, "B_a": 0.0})
    typical_source: str = ""
    stabilizer_bar: StabilizerBarData = field(default_factory=StabilizerBarData)


@dataclass(frozen=True)
class ServoData:
    """One axis's servo beyond the first-order lag of ``[axes.*.actuator]`` (SI units).

    Slew and deflection limits and the first-order bandwidth stay in ``[axes.*.actuator]``.
    """

    wn: float | None = None  # second-order servo natural frequency [rad/s] (None: not given)
    zeta: float | None = None  # second-order servo damping ratio [-]
    dead_band: float = 0.0  # backlash width [normalized]; 0 = none
    quantization_step: float = 0.0  # PWM command resolution [normalized]; 0 = none


@dataclass(frozen=True)
class SensorData:
    """The gyro path (noise and bias stay in the scenario's ``[noise]``).

    ``sample_rate_hz`` is a whole multiple of the loop rate; the loop reads the sample taken
    ``latency_samples`` gyro periods before its own instant; ``antialias_cutoff_hz`` is a
    first-order low-pass ahead of the sampler (0 = none); the measured rate of axis ``i`` is
    ``(1 + scale_factor_error[i]) rate_i + cross_axis[i] rate_j``.
    """

    sample_rate_hz: float = 400.0
    antialias_cutoff_hz: float = 0.0
    latency_samples: int = 0
    scale_factor_error: dict[str, float] = field(default_factory=lambda: {"pitch": 0.0, "roll": 0.0})
    cross_axis: dict[str, float] = field(default_factory=lambda: {"pitch": 0.0, "roll": 0.0})


@dataclass(frozen=True)
class PlantData:
    """The airframe's ``[plant]`` section (every field has the value of today's simulator).

    Which model and servo fly is the scenario's choice (``plant.model``, ``plant.servo``); the
    airframe holds their data.
    """

    rotor: RotorData = field(default_factory=RotorData)
    servo: dict[str, ServoData] = field(default_factory=lambda: {a: ServoData() for a in AXES})
    sensor: SensorData = field(default_factory=SensorData)


def _keys(tbl, allowed, where: str) -> dict:
    """``tbl`` as a dict with no key outside ``allowed`` (the error names the first unknown)."""
    if not isinstance(tbl, dict):
        raise AirframeError(f"'{where}' must be a table, got {inputs.short(tbl)}")
    for k in tbl:
        if k not in allowed:
            raise AirframeError(f"unknown key '{where}.{k}' (allowed: {', '.join(sorted(allowed))})")
    return tbl


def _sub(tbl: dict, key: str, where: str, allowed) -> dict:
    """The optional sub-table ``where.key`` (:func:`fcsitl.inputs.table`), with no unknown key."""
    name = f"{where}.{key}"
    return _keys(inputs.table(tbl, key, name, error=AirframeError), allowed, name)


def parse_plant(tbl, loop_rate_hz: float, axes: dict[str, Axis]) -> PlantData:
    """Validate ``[plant]`` (absent: today's simulator). Every key is checked; errors name it.

    Raises
    ------
    AirframeError
        Unknown keys, wrong types, or physically meaningless values (negative time constants,
        damping <= 0, a gyro rate that is not a whole multiple of the loop rate, ...).
    """
    w = "plant"
    tbl = _keys(tbl, {"rotor", "servo", "sensor"}, w)

    # -- rotor
    wr = f"{w}.rotor"
    rt = _sub(tbl, "rotor", w, {"M_q", "L_p", "coupling", "typical_coupling", "stabilizer_bar"})
    m_q = _num(rt, "M_q", wr, default=0.0)
    l_p = _num(rt, "L_p", wr, default=0.0)
    for key, val, ax in (("M_q", m_q, "pitch"), ("L_p", l_p, "roll")):
        a = axes[ax]
        lim = -2.0 * a.zeta * a.wn
        if val <= lim:
            raise AirframeError(
                f"'{wr}.{key}' = {val:g} makes the derived {ax} flap time constant 1/(2 zeta wn + {key}) "
                f"negative or infinite: it must be > {lim:g} 1/s"
            )
        if a.wn**2 + val * (2.0 * a.zeta * a.wn + val) <= 0:
            raise AirframeError(f"'{wr}.{key}' = {val:g} makes the derived {ax} flap-moment derivative <= 0")
    ct_ = _sub(rt, "coupling", wr, set(COUPLING_KEYS))
    coupling = {k: _num(ct_, k, f"{wr}.coupling", default=0.0) for k in COUPLING_KEYS}
    tt = _sub(rt, "typical_coupling", wr, {"A_b", "B_a", "source"})
    typical = {k: _num(tt, k, f"{wr}.typical_coupling", default=0.0) for k in ("A_b", "B_a")}
    src = _name(tt, "source", f"{wr}.typical_coupling", "")
    wb = f"{wr}.stabilizer_bar"
    bt = _sub(rt, "stabilizer_bar", wr, {"enabled", *BAR_KEYS})
    enabled = inputs.boolean(bt, "enabled", f"{wb}.enabled", error=AirframeError, default=False)
    if enabled and "tau_s" not in bt:
        raise AirframeError(f"missing key '{wb}.tau_s' (the bar time constant is needed when the bar is enabled)")
    bar = StabilizerBarData(
        enabled=enabled,
        tau_s=_num(bt, "tau_s", wb, positive=True) if "tau_s" in bt else None,
        **{k: _num(bt, k, wb, default=0.0) for k in BAR_KEYS if k != "tau_s"},
    )
    rotor = RotorData(m_q, l_p, coupling, typical, src, bar)

    # -- servo
    ws = f"{w}.servo"
    st = _sub(tbl, "servo", w, set(AXES))
    servo = {}
    for ax in AXES:
        wa = f"{ws}.{ax}"
        t = _sub(st, ax, ws, {"natural_frequency_rad_s", "damping", "dead_band", "quantization_step"})
        span = axes[ax].u_max - axes[ax].u_min
        if ("natural_frequency_rad_s" in t) != ("damping" in t):
            raise AirframeError(f"'{wa}' needs both natural_frequency_rad_s and damping (a second-order servo)")
        sd = ServoData(
            wn=_num(t, "natural_frequency_rad_s", wa, positive=True) if "natural_frequency_rad_s" in t else None,
            zeta=_num(t, "damping", wa, positive=True) if "damping" in t else None,
            dead_band=_num(t, "dead_band", wa, nonneg=True, default=0.0),
            quantization_step=_num(t, "quantization_step", wa, nonneg=True, default=0.0),
        )
        for key, val in (("dead_band", sd.dead_band), ("quantization_step", sd.quantization_step)):
            if val >= span:
                raise AirframeError(
                    f"'{wa}.{key}' = {val:g} is not smaller than the deflection range {span:g} of 'axes.{ax}.actuator'"
                )
        servo[ax] = sd

    # -- sensor
    wg = f"{w}.sensor"
    gt = _sub(tbl, "sensor", w, {"sample_rate_hz", "antialias_cutoff_hz", "latency_samples", *AXES})
    fs = _num(gt, "sample_rate_hz", wg, positive=True, default=loop_rate_hz)
    ratio = fs / loop_rate_hz
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise AirframeError(
            f"'{wg}.sample_rate_hz' = {fs:g} Hz does not divide the {loop_rate_hz:g} Hz loop period into whole "
            f"gyro periods ({fs:g}/{loop_rate_hz:g} = {ratio:.6g}); use a whole multiple of the loop rate"
        )
    cut = _num(gt, "antialias_cutoff_hz", wg, nonneg=True, default=0.0)
    lat = inputs.integer(gt, "latency_samples", f"{wg}.latency_samples", error=AirframeError, default=0, lo=0, hi=10000)
    scale, cross = {}, {}
    for ax in AXES:
        wa = f"{wg}.{ax}"
        t = _sub(gt, ax, wg, {"scale_factor_error", "cross_axis"})
        scale[ax] = _num(t, "scale_factor_error", wa, default=0.0)
        cross[ax] = _num(t, "cross_axis", wa, default=0.0)
        if scale[ax] <= -1.0:
            raise AirframeError(f"'{wa}.scale_factor_error' = {scale[ax]:g} must be > -1 (the gyro would read zero)")
        if abs(cross[ax]) >= 1.0:
            raise AirframeError(f"'{wa}.cross_axis' = {cross[ax]:g} must lie in (-1, 1)")
    sensor = SensorData(fs, cut, int(lat), scale, cross)
    return PlantData(rotor, servo, sensor)
