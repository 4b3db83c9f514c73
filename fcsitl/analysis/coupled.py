"""The two-axis rate loop as one MIMO system: the rotor plant, servos and gyro path, exactly
discretized at the loop rate, closed with both axes' discrete controllers.

Plant path (continuous, :func:`continuous_path`)::

    u --transport delay--> servo (per axis) --deflection--> rotor --(p, q)--> anti-alias --> sampler
                                                                  \\--> attitude = integral of rate

Discretization (:func:`discrete_plant`) is exact: zero-order hold of the command over each loop
period ``T`` (matrix exponential), a transport delay ``m T + f`` as ``m`` (or ``m + 1``) stored
commands with the period split at ``f``, and a gyro latency ``m_y T + f_y`` as the sample of the
filtered rate taken at ``t_k - f_y`` (a state computed from the previous period) followed by
``m_y`` delay stages. The gyro's scale-factor and cross-axis errors are the static matrix ``S``.

The closed loop (:func:`close_pair`) uses the coefficient files' *discrete* matrices and the
firmware's signal conventions (``rate_error = rate_cmd - gyro``, attitude from the plant's state,
rate mode: ``attitude_cmd`` is the integral of the rate command). The analysis is linear:
saturation, slew limits, dead band and PWM quantization are left out (the SITL flies them).

Reported (:func:`analyze_pair`):

* MIMO closed-loop stability (spectral radius of the closed-loop matrix);
* disk margins at the plant input (balanced, skew 0), loop-at-a-time (one channel perturbed,
  the other closed) and simultaneous (both channels by independent complex gains in the disk:
  ``alpha = 1 / sup_w mu(S - I/2)`` with two complex scalar blocks, for which the D-scaled
  upper bound is exact), each with its frequency and the destabilizing complex gains; a
  brute-force check closes the loop with those gains and finds a pole on the unit circle;
* the largest coupling scaling ``s`` (``A_b, B_a = s x [plant.rotor.typical_coupling]``), the
  smallest servo bandwidth scaling and the largest gyro latency for which the loop stays
  stable: a scan for the first unstable point along the ray, then bisection on the closed-loop
  poles of the exactly discretized loop;
* µ of the coupled loop against the six real parameters ``(dm, dc, dk)`` of both axes plus the
  cross coupling ``A_b, B_a`` (range ``± typical``): AB13MD upper bound
  (:func:`fcsitl.analysis.mu.mu_upper`) on the loop in which the perturbation channels are
  sampled with the loop (zero-order hold of the LFT's ports: exact in the nominal loop, an
  ``O(w T)`` approximation in how a perturbation closes); lower bound by bisection on the
  *exact* perturbed loop along the sign vertices of the box and the power-iteration direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

import firmware_model.coeffs as schema
from firmware_model.axes import ARRAY_ORDER, AXES

from ..airframe import Airframe
from ..errors import FcsitlError
from ..figures import lay_out
from ..models.rotor import RotorParams, lft_arrays, perturbed_rotor, rotor_matrices, rotor_params
from ..plant.model import zoh_discretize  # the plant simulator's ZOH (numpy expm): one discretization
from .mu import Block, mu_lower, mu_real_rank_one, mu_upper, refine_peak

__all__ = [
    "PathConfig",
    "path_config",
    "continuous_path",
    "discrete_plant",
    "load_pair",
    "close_pair",
    "loop_at_input",
    "spectral_radius",
    "disk_margins",
    "disk_gain_phase",
    "perturbed_input_loop",
    "stability_limit",
    "coupling_limit",
    "servo_limit",
    "latency_limit",
    "mu_coupled",
    "step_responses",
    "analyze_pair",
    "format_report",
    "write_figures",
]

SERVOS = ("first_order", "second_order", "ideal")
MODES = ("rate", "attitude")


# ----------------------------------------------------------------------------------------------
# configuration of the plant path


@dataclass(frozen=True)
class PathConfig:
    """Everything between the controller's command and the gyro sample (SI units, array order).

    Attributes
    ----------
    servo : ``"first_order"``, ``"second_order"`` or ``"ideal"``.
    bandwidth_rad_s : first-order servo bandwidth per axis [rad/s].
    wn_rad_s, zeta : second-order servo natural frequency [rad/s] and damping per axis.
    servo_scale : multiplies every servo frequency (1 = the airframe's).
    antialias_hz : first-order anti-alias corner [Hz] (0: none).
    latency_s : gyro latency [s] (the loop reads the sample taken this long before its instant).
    delay_s : transport delay of the command [s].
    S : static gyro matrix (scale factor, cross-axis), measured = S @ [p, q].
    """

    servo: str
    bandwidth_rad_s: tuple[float, float]
    wn_rad_s: tuple[float | None, float | None]
    zeta: tuple[float | None, float | None]
    servo_scale: float = 1.0
    antialias_hz: float = 0.0
    latency_s: float = 0.0
    delay_s: float = 0.0
    S: np.ndarray = field(default_factory=lambda: np.eye(2))

    def __post_init__(self):
        if self.servo not in SERVOS:
            raise FcsitlError(f"servo must be one of {', '.join(SERVOS)}, got {self.servo!r}")
        if self.servo == "second_order" and None in (*self.wn_rad_s, *self.zeta):
            raise FcsitlError("the second-order servo needs 'plant.servo.<axis>.natural_frequency_rad_s' and 'damping'")
        for name in ("servo_scale",):
            if not getattr(self, name) > 0:
                raise FcsitlError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("antialias_hz", "latency_s", "delay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise FcsitlError(f"{name} must be >= 0, got {v!r}")


def _in_array_order(f):
    """``(f(axis0), f(axis1))`` in :data:`~firmware_model.axes.ARRAY_ORDER`."""
    first, second = (f(a) for a in ARRAY_ORDER)
    return first, second


def path_config(
    airframe: Airframe,
    *,
    servo: str | None = None,
    latency_samples: float | None = None,
    latency_s: float | None = None,
    delay_s: float = 0.0,
    antialias_hz: float | None = None,
) -> PathConfig:
    """The airframe's plant path (``[axes.*.actuator]``, ``[plant.servo]``, ``[plant.sensor]``).

    ``servo`` is the servo model (default ``first_order``, as a scenario's); ``latency_samples`` (gyro samples) or
    ``latency_s`` override ``plant.sensor.latency_samples``; ``delay_s`` is the scenario's
    transport delay of the command.
    """
    pl = airframe.plant
    sens = pl.sensor
    if latency_s is None:
        n = sens.latency_samples if latency_samples is None else latency_samples
        latency_s = float(n) / sens.sample_rate_hz
    from ..models.rotor import sensor_matrix

    return PathConfig(
        servo=servo or "first_order",
        bandwidth_rad_s=_in_array_order(lambda a: airframe.axis(a).servo_bandwidth),
        wn_rad_s=_in_array_order(lambda a: pl.servo[a].wn),
        zeta=_in_array_order(lambda a: pl.servo[a].zeta),
        antialias_hz=sens.antialias_cutoff_hz if antialias_hz is None else float(antialias_hz),
        latency_s=float(latency_s),
        delay_s=float(delay_s),
        S=sensor_matrix(airframe),
    )


@dataclass(frozen=True)
class ContPath:
    """Continuous plant path ``x' = A x + Bu u + Bw w`` with output maps (array order).

    ``C[name]`` / ``Du[name]`` / ``Dw[name]`` for ``meas`` (filtered rates ahead of the
    sampler), ``att`` (attitude integrals), ``rate`` (true rates), ``defl`` (deflections) and
    ``z`` (perturbation outputs, when built with an LFT).
    """

    A: np.ndarray
    Bu: np.ndarray
    Bw: np.ndarray
    C: dict
    Du: dict
    Dw: dict


def continuous_path(
    rotor: tuple[np.ndarray, np.ndarray, np.ndarray],
    cfg: PathConfig,
    *,
    attitude: bool = False,
    lft: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> ContPath:
    """Rotor (``(A, B, C)``, inputs deflections, outputs rates), servos, attitude integrators,
    anti-alias filters, as one continuous system driven by the command ``u`` (2).

    ``lft = (Bw, Cz, Dzw, Dzu)`` adds perturbation ports to the rotor block (``Dzu`` maps the
    deflections into ``z``). State order: rotor, servo (roll, pitch), attitude (2), filter (2).
    """
    Ar, Br, Cr = (np.asarray(X, float) for X in rotor)
    nr = Ar.shape[0]
    # servo blocks per axis
    sv = []
    for i in range(2):
        if cfg.servo == "ideal":
            sv.append((np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), 1.0))
        elif cfg.servo == "first_order":
            w = cfg.bandwidth_rad_s[i] * cfg.servo_scale
            sv.append((np.array([[-w]]), np.array([[w]]), np.array([[1.0]]), 0.0))
        else:
            wn = float(cfg.wn_rad_s[i] or 0.0) * cfg.servo_scale
            z = float(cfg.zeta[i] or 0.0)
            sv.append(
                (
                    np.array([[0.0, 1.0], [-wn * wn, -2 * z * wn]]),
                    np.array([[0.0], [wn * wn]]),
                    np.array([[1.0, 0.0]]),
                    0.0,
                )
            )
    ns = sum(s[0].shape[0] for s in sv)
    na = 2 if attitude else 0
    wc = 2 * math.pi * cfg.antialias_hz
    nf = 2 if wc > 0 else 0
    n = nr + ns + na + nf
    A = np.zeros((n, n))
    Bu = np.zeros((n, 2))
    # deflection d = Cd x + Dd u
    Cd = np.zeros((2, n))
    Dd = np.zeros((2, 2))
    o = nr
    for i, (As, Bs, Cs, Ds) in enumerate(sv):
        k = As.shape[0]
        A[o : o + k, o : o + k] = As
        Bu[o : o + k, i] = Bs[:, 0]
        Cd[i, o : o + k] = Cs[0]
        Dd[i, i] = Ds
        o += k
    r = slice(0, nr)
    A[r, r] = Ar
    A[r] += Br @ Cd
    Bu[r] += Br @ Dd
    Crate = np.zeros((2, n))
    Crate[:, r] = Cr
    if na:
        A[nr + ns : nr + ns + 2] = Crate
    Catt = np.zeros((2, n))
    if na:
        Catt[:, nr + ns : nr + ns + 2] = np.eye(2)
    if nf:
        f0 = nr + ns + na
        A[f0 : f0 + 2] += wc * Crate
        A[f0 : f0 + 2, f0 : f0 + 2] -= wc * np.eye(2)
        Cmeas = np.zeros((2, n))
        Cmeas[:, f0 : f0 + 2] = np.eye(2)
    else:
        Cmeas = Crate.copy()
    nw = 0
    Bw = np.zeros((n, 0))
    C = {"meas": Cmeas, "att": Catt, "rate": Crate, "defl": Cd}
    Du = {"meas": np.zeros((2, 2)), "att": np.zeros((2, 2)), "rate": np.zeros((2, 2)), "defl": Dd}
    Dw = {}
    if lft is not None:
        Bwr, Cz, Dzw, Dzu = (np.asarray(X, float) for X in lft)
        nw = Bwr.shape[1]
        Bw = np.zeros((n, nw))
        Bw[r] = Bwr
        Czf = np.zeros((Cz.shape[0], n))
        Czf[:, r] = Cz
        Czf += Dzu @ Cd
        C["z"] = Czf
        Du["z"] = Dzu @ Dd
        Dw["z"] = Dzw
    for name in ("meas", "att", "rate", "defl"):
        Dw[name] = np.zeros((2, nw))
    return ContPath(A, Bu, Bw, C, Du, Dw)


def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of ``x' = A x + B v`` over ``h`` seconds: ``(Phi, Gamma)``."""
    n, m = A.shape[0], B.shape[1]
    if h == 0:
        return np.eye(n), np.zeros((n, m))
    return zoh_discretize(A, B, h)


def _split(delay: float, T: float) -> tuple[int, float]:
    """``delay = m T + f`` with ``0 <= f < T`` (rounded to 1 ns, as the plant simulator does)."""
    m = int(math.floor(delay / T + 1e-9))
    f = round(delay - m * T, 9)
    if f < 1e-9 or abs(f - T) < 1e-9:
        return int(round(delay / T)), 0.0
    return m, f


@dataclass(frozen=True)
class DPlant:
    """The exactly discretized plant path: ``xi+ = A xi + B u + Bw w``; output ``name`` is
    ``C[name] xi + D[name] u + Dw[name] w`` (``meas`` is the gyro reading the loop gets)."""

    A: np.ndarray
    B: np.ndarray
    Bw: np.ndarray
    C: dict
    D: dict
    Dw: dict
    dt: float
    nx: int  #: continuous states (first block of xi)


def discrete_plant(cont: ContPath, dt: float, cfg: PathConfig) -> DPlant:
    """Exact discretization at the loop period ``dt`` with transport delay and gyro latency."""
    A, Bu, Bw = cont.A, cont.Bu, cont.Bw
    n, nw = A.shape[0], Bw.shape[1]
    Bfull = np.hstack([Bu, Bw])
    Phi, G = _zoh(A, Bfull, dt)
    Gw = G[:, 2:]
    m, f = _split(cfg.delay_s, dt)
    nd = m + (1 if f > 0 else 0)  # stored commands u_{k-1} .. u_{k-nd}

    def inputs_at(theta):
        """(Phi(theta), G_old, G_new, G_w): state at t_k + theta from x_k, u_old, u_new, w_k."""
        Pt, Gt = _zoh(A, Bfull, theta)
        if f > 0 and theta > f:
            Pf, Gf = _zoh(A, Bu, f)
            Pr, Gr = _zoh(A, Bu, theta - f)
            return Pt, Pr @ Gf, Gr, Gt[:, 2:]
        if f > 0:
            return Pt, Gt[:, :2], np.zeros((n, 2)), Gt[:, 2:]
        return Pt, np.zeros((n, 2)), Gt[:, :2], Gt[:, 2:]

    _, G_old, G_new, _ = inputs_at(dt)
    my, fy = _split(cfg.latency_s, dt)
    ns = 2 if fy > 0 else 0
    nxi = n + 2 * nd + ns + 2 * my
    Ad = np.zeros((nxi, nxi))
    Bd = np.zeros((nxi, 2))
    Bwd = np.zeros((nxi, nw))
    Ad[:n, :n] = Phi
    Bwd[:n] = Gw

    def place_u(row: slice, Mold, Mnew):
        """Add Mold u_old + Mnew u_new to the rows ``row``."""
        if m == 0:
            Bd[row] += Mnew
        else:
            c = n + 2 * (m - 1)
            Ad[row, c : c + 2] += Mnew
        if f > 0:
            c = n + 2 * m
            Ad[row, c : c + 2] += Mold

    place_u(slice(0, n), G_old, G_new)
    # command history shift register
    if nd:
        Bd[n : n + 2] = np.eye(2)
        for j in range(1, nd):
            Ad[n + 2 * j : n + 2 * j + 2, n + 2 * (j - 1) : n + 2 * j] = np.eye(2)
    Cm = cont.C["meas"]
    s0 = n + 2 * nd
    if ns:
        Pt, Go, Gn, Gwt = inputs_at(dt - fy)
        Ad[s0 : s0 + 2, :n] = Cm @ Pt
        Bwd[s0 : s0 + 2] = Cm @ Gwt
        place_u(slice(s0, s0 + 2), Cm @ Go, Cm @ Gn)
    p0 = s0 + ns
    src = np.zeros((2, nxi))  # the value entering the pipeline / read directly
    if ns:
        src[:, s0 : s0 + 2] = np.eye(2)
    else:
        src[:, :n] = Cm
    for j in range(my):
        row = slice(p0 + 2 * j, p0 + 2 * j + 2)
        if j == 0:
            Ad[row] = src
        else:
            Ad[row, p0 + 2 * (j - 1) : p0 + 2 * j] = np.eye(2)
    if my:
        Cmeas = np.zeros((2, nxi))
        Cmeas[:, p0 + 2 * (my - 1) : p0 + 2 * my] = np.eye(2)
    else:
        Cmeas = src
    Cmeas = cfg.S @ Cmeas
    C, D, Dw = {"meas": Cmeas}, {"meas": np.zeros((2, 2))}, {"meas": np.zeros((2, nw))}
    # outputs read at t_k from the continuous state (deflection and z see the command applied now)
    for k in ("att", "rate", "defl", "z"):
        if k not in cont.C:
            continue
        Ck = np.zeros((cont.C[k].shape[0], nxi))
        Ck[:, :n] = cont.C[k]
        Dk = np.zeros((cont.C[k].shape[0], 2))
        Du = cont.Du[k]
        if np.any(Du):
            if m == 0 and f == 0:
                Dk += Du
            else:
                # the command applied at t_k+ is u_{k-m} (f = 0) or u_{k-m-1} (f > 0)
                j = (m - 1) if f == 0 else m
                if j < 0:
                    Dk += Du
                else:
                    Ck[:, n + 2 * j : n + 2 * j + 2] += Du
        C[k], D[k], Dw[k] = Ck, Dk, cont.Dw[k]
    return DPlant(Ad, Bd, Bwd, C, D, Dw, float(dt), n)


# ----------------------------------------------------------------------------------------------
# controllers and the closed loop


@dataclass(frozen=True)
class AxisLaw:
    """One axis's discrete controller with its input map (see :func:`load_pair`)."""

    axis: str
    method: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...]
    dt: float
    outer_gain: float  #: attitude-mode outer loop [1/s]
    source: str = ""

    @property
    def needs_attitude(self) -> bool:
        return any(n in ("attitude", "attitude_error") for n in self.inputs)


def _law(c: schema.Coefficients) -> AxisLaw:
    return AxisLaw(
        axis=c.axis,
        method=c.method,
        A=np.asarray(c.A, float),
        B=np.asarray(c.B, float),
        C=np.asarray(c.C, float).reshape(1, -1),
        D=np.asarray(c.D, float).reshape(1, -1),
        inputs=tuple(c.input_names),
        dt=float(c.dt),
        outer_gain=float(schema.outer_loop_value(c, "attitude_gain_1_s")),
        source=c.source,
    )


def load_pair(files) -> list[AxisLaw]:
    """The two axis controllers (coefficient files or loaded ``Coefficients``) in array order.

    Raises
    ------
    FcsitlError
        Not one file per axis, or different sample rates.
    """
    laws: dict[str, AxisLaw] = {}
    for f in files:
        c = f if isinstance(f, schema.Coefficients) else schema.load(f)
        if c.axis in laws:
            raise FcsitlError(f"two controllers for the {c.axis} axis ({laws[c.axis].source} and {c.source})")
        laws[c.axis] = _law(c)
    missing = [a for a in AXES if a not in laws]
    if missing:
        raise FcsitlError(f"--pair needs one coefficient file per axis; missing: {', '.join(missing)}")
    if abs(laws["pitch"].dt - laws["roll"].dt) > 1e-12:
        raise FcsitlError(
            f"the pair runs at different rates ({1 / laws['pitch'].dt:g} and {1 / laws['roll'].dt:g} Hz); "
            "one loop rate is needed"
        )
    return [laws[a] for a in ARRAY_ORDER]


_SIGNALS = ("y", "att", "r", "ac")  # gyro reading, attitude, rate command, attitude command


def _input_map(law: AxisLaw, mode: str) -> np.ndarray:
    """``E`` with controller input ``e = E @ [y, att, r, ac]`` of this axis (rate or attitude mode)."""
    E = np.zeros((len(law.inputs), 4))
    for j, name in enumerate(law.inputs):
        row = {
            "rate_error": (-1, 0, 1, 0),
            "rate_cmd": (0, 0, 1, 0),
            "rate": (1, 0, 0, 0),
            "attitude_error": (0, -1, 0, 1),
            "attitude_cmd": (0, 0, 0, 1),
            "attitude": (0, 1, 0, 0),
        }.get(name)
        if row is None:
            raise FcsitlError(f"{law.source}: controller input {name!r} is not known to the loop analysis")
        E[j] = row
    if mode == "attitude":
        # the firmware's outer loop: r = g (ac - att); the setpoint is the attitude command
        g = law.outer_gain
        E[:, 3] += g * E[:, 2]
        E[:, 1] -= g * E[:, 2]
        E[:, 2] = 0.0
    return E


@dataclass(frozen=True)
class Loop:
    """A discrete closed loop ``X+ = A X + B v``, ``out = C X + D v``.

    Inputs ``v = [w (nw), r (2), ac (2)]``; outputs ``[z (nz), y (2), rate (2), u (2), att (2)]``
    (array order within each); ``names`` gives the slices.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    inputs: dict
    outputs: dict


def _blocks(laws):
    Ak = [lw.A for lw in laws]
    nk = [a.shape[0] for a in Ak]
    return nk, sum(nk)


def close_pair(plant: DPlant, laws: list[AxisLaw], mode: str = "rate") -> Loop:
    """Both controllers around the discrete plant (linear: no saturation)."""
    if mode not in MODES:
        raise FcsitlError(f"mode must be rate or attitude, got {mode!r}")
    for lw in laws:
        if abs(lw.dt - plant.dt) > 1e-12:
            raise FcsitlError(f"{lw.source}: controller period {lw.dt} s differs from the plant's {plant.dt} s")
    npl = plant.A.shape[0]
    nw = plant.Bw.shape[1]
    nk, nks = _blocks(laws)
    N = npl + nks
    A = np.zeros((N, N))
    B = np.zeros((N, nw + 4))
    Cy, Ca = plant.C["meas"], plant.C.get("att")
    if Ca is None or not np.any(Ca):
        if any(lw.needs_attitude for lw in laws) or mode == "attitude":
            raise FcsitlError("the loop needs the attitude: build the plant path with attitude=True")
        Ca = np.zeros((2, npl))
    # u = Ku X + Kv [r, ac]
    Ku = np.zeros((2, N))
    Kv = np.zeros((2, 4))
    off = npl
    for i, lw in enumerate(laws):
        E = _input_map(lw, mode)
        sig_x = np.vstack([Cy[i], Ca[i]])  # (2, npl): y_i, att_i
        ex = E[:, :2] @ sig_x  # controller input from the plant state
        er = np.zeros((E.shape[0], 4))
        er[:, i] = E[:, 2]  # r_i
        er[:, 2 + i] = E[:, 3]  # ac_i
        ks = slice(off, off + nk[i])
        Ku[i, :npl] = (lw.D @ ex)[0]
        Ku[i, ks] = lw.C[0]
        Kv[i] = (lw.D @ er)[0]
        A[ks, :npl] = lw.B @ ex
        A[ks, ks] = lw.A
        B[ks, nw:] = lw.B @ er
        off += nk[i]
    A[:npl, :npl] = plant.A
    A[:npl] += plant.B @ Ku
    B[:npl, :nw] = plant.Bw
    B[:npl, nw:] += plant.B @ Kv
    rows, Cs, Ds = {}, [], []
    r0 = 0
    for name in ("z", "meas", "rate", "u", "att"):
        if name == "u":
            Cn, Dn = Ku, np.hstack([np.zeros((2, nw)), Kv])
        elif name in plant.C:
            Cn = np.hstack([plant.C[name], np.zeros((plant.C[name].shape[0], nks))])
            Dn = np.hstack([plant.Dw[name], np.zeros((plant.C[name].shape[0], 4))])
            Dp = plant.D[name]
            if np.any(Dp):
                Cn = Cn + Dp @ Ku
                Dn = Dn + np.hstack([np.zeros((Dp.shape[0], nw)), Dp @ Kv])
        else:
            continue
        rows[name] = slice(r0, r0 + Cn.shape[0])
        r0 += Cn.shape[0]
        Cs.append(Cn)
        Ds.append(Dn)
    return Loop(
        A,
        B,
        np.vstack(Cs),
        np.vstack(Ds),
        plant.dt,
        {"w": slice(0, nw), "r": slice(nw, nw + 2), "ac": slice(nw + 2, nw + 4)},
        rows,
    )


def loop_at_input(plant: DPlant, laws: list[AxisLaw], mode: str = "rate") -> tuple[np.ndarray, ...]:
    """The loop broken at the plant input: ``(A, B, C, D)`` from the plant's command ``u_in`` to
    the controllers' command ``u_c`` (references zero). The loop closes with ``u_in = u_c``, so
    the negative-feedback loop gain is ``L = -G`` and the input sensitivity ``S = (I - G)^-1``."""
    npl = plant.A.shape[0]
    nk, nks = _blocks(laws)
    N = npl + nks
    A = np.zeros((N, N))
    B = np.zeros((N, 2))
    C = np.zeros((2, N))
    D = np.zeros((2, 2))
    A[:npl, :npl] = plant.A
    B[:npl] = plant.B
    Cy = plant.C["meas"]
    Ca = plant.C.get("att", np.zeros((2, npl)))
    off = npl
    for i, lw in enumerate(laws):
        E = _input_map(lw, mode)
        ex = E[:, :2] @ np.vstack([Cy[i], Ca[i]])
        ks = slice(off, off + nk[i])
        A[ks, :npl] = lw.B @ ex
        A[ks, ks] = lw.A
        C[i, :npl] = (lw.D @ ex)[0]
        C[i, ks] = lw.C[0]
        off += nk[i]
    return A, B, C, D


#: a pole this close to z = 1 counts as one of the loop's structural integrators (see ``marginal``)
MARGINAL_TOL = 1e-7


def spectral_radius(A: np.ndarray, marginal: int = 0) -> float:
    """Largest pole modulus of a discrete system matrix (< 1: stable).

    ``marginal`` poles at ``z = 1`` (within :data:`MARGINAL_TOL`) are left out: a loop's
    structural integrators that no parameter moves (dynamic inversion's pole at ``s = 0``).
    """
    if not A.size:
        return 0.0
    ev = np.linalg.eigvals(A)
    if marginal:
        d = np.abs(ev - 1.0)
        order = np.argsort(d)
        drop = [j for j in order[:marginal] if d[j] < MARGINAL_TOL]
        ev = np.delete(ev, drop)
    return float(np.max(np.abs(ev))) if ev.size else 0.0


def marginal_poles(A: np.ndarray) -> int:
    """Number of poles within :data:`MARGINAL_TOL` of ``z = 1``."""
    return int(np.sum(np.abs(np.linalg.eigvals(A) - 1.0) < MARGINAL_TOL)) if A.size else 0


def dfreq(A, B, C, D, dt: float, omega) -> np.ndarray:
    """Discrete frequency response ``C (zI - A)^-1 B + D`` at ``z = exp(j w dt)``, shape ``(nf, ny, nu)``."""
    import scipy.linalg as la

    omega = np.atleast_1d(np.asarray(omega, float))
    H, Q = la.hessenberg(np.asarray(A, float), calc_q=True)
    Bh = Q.T @ B
    Ch = C @ Q
    n = A.shape[0]
    out = np.empty((omega.size, C.shape[0], B.shape[1]), dtype=complex)
    eye = np.eye(n)
    for k, w in enumerate(omega):
        z = np.exp(1j * w * dt)
        out[k] = Ch @ np.linalg.solve(z * eye - H, Bh) + D
    return out


def default_omega(dt: float, n: int = 600) -> np.ndarray:
    """Log grid from 0.01 rad/s to just below the Nyquist frequency ``pi/dt``."""
    return np.logspace(-2, math.log10(0.999 * math.pi / dt), n)


# ----------------------------------------------------------------------------------------------
# disk margins


def disk_gain_phase(alpha: float) -> tuple[float, float, float]:
    """Balanced (skew 0) disk of size ``alpha``: (gain low, gain high [-], phase [deg])."""
    if not math.isfinite(alpha) or alpha >= 2.0:
        return 0.0, math.inf, 90.0 if not math.isfinite(alpha) else math.degrees(2 * math.atan(alpha / 2))
    lo = (1 - alpha / 2) / (1 + alpha / 2)
    hi = (1 + alpha / 2) / (1 - alpha / 2)
    return lo, hi, math.degrees(2 * math.atan(alpha / 2))


def _gain(delta: complex) -> complex:
    """The multiplicative loop gain of a balanced-disk perturbation ``delta``."""
    return (1 + delta / 2) / (1 - delta / 2)


def disk_margins(plant: DPlant, laws: list[AxisLaw], *, mode: str = "rate", omega=None) -> dict:
    """Loop-at-a-time and simultaneous balanced disk margins at the plant input.

    Returns
    -------
    dict
        ``loop_at_a_time[axis] = {alpha, gain_margin [lo, hi], phase_margin_deg, frequency_rad_s}``,
        ``simultaneous = {alpha, alpha_lower, gain_margin, phase_margin_deg, frequency_rad_s,
        delta [complex per axis, array order], check}`` and the curves ``omega``, ``alpha_curves``.
    """
    A, B, C, D = loop_at_input(plant, laws, mode)
    dt = plant.dt
    omega = default_omega(dt) if omega is None else np.asarray(omega, float)
    I2 = np.eye(2)

    def M_at(w):
        G = dfreq(A, B, C, D, dt, [w])[0]
        S = np.linalg.inv(I2 - G)
        return S - 0.5 * I2

    def lat_M(w, i):
        """Loop-at-a-time: channel i broken, channel j closed."""
        G = dfreq(A, B, C, D, dt, [w])[0]
        j = 1 - i
        # with u_j closed: u_c_i = G_ii u_i + G_ij u_j, u_j = G_ji u_i + G_jj u_j
        gi = G[i, i] + G[i, j] * G[j, i] / (1 - G[j, j])
        return 1.0 / (1 - gi) - 0.5

    Gf = dfreq(A, B, C, D, dt, omega)
    Sf = np.linalg.inv(I2[None] - Gf) - 0.5 * I2[None]
    out: dict = {"loop_at_a_time": {}, "omega": omega, "alpha_curves": {}}
    for i, name in enumerate(ARRAY_ORDER):
        j = 1 - i
        gi = Gf[:, i, i] + Gf[:, i, j] * Gf[:, j, i] / (1 - Gf[:, j, j])
        mag = np.abs(1.0 / (1 - gi) - 0.5)

        def lat_abs(w: float, i: int = i) -> float:
            return float(abs(lat_M(w, i)))

        pk, wpk = refine_peak(lat_abs, omega, mag)
        a = 1.0 / pk
        lo, hi, pm = disk_gain_phase(a)
        d = 1.0 / lat_M(wpk, i)  # det(1 - M d) = 0, |d| = alpha
        gains: list[complex] = [1.0 + 0j, 1.0 + 0j]
        gains[i] = _gain(d)
        out["loop_at_a_time"][name] = {
            "alpha": a,
            "gain_margin": [lo, hi],
            "gain_margin_db": [20 * math.log10(lo) if lo > 0 else -math.inf, 20 * math.log10(hi)],
            "phase_margin_deg": pm,
            "frequency_rad_s": wpk,
            "delta": [float(d.real), float(d.imag)],
            "check": perturbed_input_loop(plant, laws, gains, mode=mode, frequency_rad_s=wpk),
        }
        out["alpha_curves"][name] = 1.0 / mag
    blocks = (Block("complex"), Block("complex"))
    up = np.array([mu_upper(Sf[k], blocks).value for k in range(omega.size)])
    pk, wpk = refine_peak(lambda w: mu_upper(M_at(w), blocks).value, omega, up)
    Mpk = M_at(wpk)
    lo_mu, Dl = mu_lower(Mpk, blocks, n_starts=8)
    a = 1.0 / pk
    lo, hi, pm = disk_gain_phase(a)
    sim = {
        "alpha": a,
        "alpha_lower_bound_mu": 1.0 / lo_mu if lo_mu > 0 else math.inf,
        "gain_margin": [lo, hi],
        "gain_margin_db": [20 * math.log10(lo) if lo > 0 else -math.inf, 20 * math.log10(hi)],
        "phase_margin_deg": pm,
        "frequency_rad_s": wpk,
        "method": "1/sup mu(S - I/2), two complex scalar blocks (AB13MD; exact for this structure)",
    }
    if Dl is not None:
        delta = np.diag(Dl)
        sim["delta"] = [[float(d.real), float(d.imag)] for d in delta]
        sim["check"] = perturbed_input_loop(plant, laws, [_gain(d) for d in delta], mode=mode, frequency_rad_s=wpk)
    out["simultaneous"] = sim
    out["alpha_curves"]["simultaneous"] = 1.0 / up
    return out


def perturbed_input_loop(
    plant: DPlant, laws, gains, *, mode: str = "rate", frequency_rad_s: float | None = None
) -> dict:
    """Brute-force check: close the loop with complex gains ``u_in = diag(gains) u_c``.

    Returns the pole nearest the unit circle (and, with ``frequency_rad_s``, its distance to
    ``exp(j w dt)``), the spectral radius, and the spectral radius with the perturbation
    shrunk to 99 % of its disk size (should be stable).
    """
    A, B, C, D = loop_at_input(plant, laws, mode)
    F = np.diag(np.asarray(gains, complex))

    def closed(Fm):
        # u_in = F u_c, u_c = C X + D u_in  =>  u_in = (I - F D)^-1 F C X
        K = np.linalg.solve(np.eye(2) - Fm @ D, Fm @ C)
        return A + B @ K

    ev = np.linalg.eigvals(closed(F))
    k = int(np.argmin(np.abs(np.abs(ev) - 1)))
    res = {
        "pole": [float(ev[k].real), float(ev[k].imag)],
        "pole_modulus": float(abs(ev[k])),
        "spectral_radius": float(np.max(np.abs(ev))),
    }
    if frequency_rad_s is not None:
        res["distance_to_exp_jwT"] = float(np.min(np.abs(ev - np.exp(1j * frequency_rad_s * plant.dt))))
    # shrink the disk perturbation delta (not the gain) to 99 %
    d = np.array([2 * (g - 1) / (g + 1) for g in np.asarray(gains, complex)])
    F99 = np.diag([_gain(0.99 * x) for x in d])
    res["spectral_radius_99"] = float(np.max(np.abs(np.linalg.eigvals(closed(F99)))))
    return res


# ----------------------------------------------------------------------------------------------
# stability limits (exact discretization, bisection on the closed-loop poles)


@dataclass(frozen=True)
class Setup:
    """What :func:`build_loop` needs: airframe, rotor, plant path, controllers, mode."""

    airframe: Airframe
    rotor: RotorParams
    cfg: PathConfig
    laws: list
    mode: str = "rate"
    #: structural poles at z = 1 of the nominal loop, left out of the stability test
    marginal: int = 0

    @property
    def attitude(self) -> bool:
        return self.mode == "attitude" or any(lw.needs_attitude for lw in self.laws)


def build_plant(s: Setup, *, rotor_abc=None, lft=None) -> DPlant:
    cont = continuous_path(
        rotor_matrices(s.rotor) if rotor_abc is None else rotor_abc, s.cfg, attitude=s.attitude, lft=lft
    )
    return discrete_plant(cont, s.laws[0].dt, s.cfg)


def loop_radius(s: Setup, **kw) -> float:
    """Spectral radius of the closed loop of a setup (< 1: stable)."""
    return spectral_radius(close_pair(build_plant(s, **kw), s.laws, s.mode).A, s.marginal)


def stability_limit(
    stable, lo: float, hi: float, *, n_scan: int = 200, rtol: float = 1e-6, grow: float = 2.0, hi_max: float = 1e4
) -> dict:
    """The first parameter value along ``[lo, ...)`` at which ``stable(x)`` turns False.

    ``stable(lo)`` must hold. The upper end grows by ``grow`` from ``hi`` until an unstable
    value is found (or ``hi_max`` is passed: no limit); the interval is then scanned at
    ``n_scan`` points for the first unstable one and bisected to relative width ``rtol``.

    Returns
    -------
    dict
        ``limit`` (the last stable value, within ``rtol``; ``inf`` if none found),
        ``first_unstable``, ``evaluations``.
    """
    count = 0

    def st(x):
        nonlocal count
        count += 1
        return stable(x)

    if not st(lo):
        raise FcsitlError(f"the loop is unstable already at the start of the search ({lo:g})")
    h = hi
    while st(h):
        if h >= hi_max:
            return {"limit": math.inf, "first_unstable": None, "evaluations": count, "searched_to": float(hi_max)}
        h = min(h * grow if h > 0 else 1.0, hi_max)
    grid = np.linspace(lo, h, n_scan + 1)
    a, b = lo, h
    for x in grid[1:]:
        if not st(x):
            b = x
            break
        a = x
    while b - a > rtol * max(abs(b), 1e-12):
        mid = 0.5 * (a + b)
        if st(mid):
            a = mid
        else:
            b = mid
    return {"limit": float(a), "first_unstable": float(b), "evaluations": count, "searched_to": float(h)}


def coupling_limit(s: Setup, *, sign: float = 1.0, **kw) -> dict:
    """Largest scaling ``k`` of the typical coupling (``A_b, B_a = sign k typical``) keeping the
    pair stable (other coupling terms as in ``s.rotor``)."""
    typ = s.airframe.plant.rotor.typical_coupling
    if not (typ["A_b"] or typ["B_a"]):
        raise FcsitlError("the airframe has no [plant.rotor.typical_coupling] to scale (A_b = B_a = 0)")

    def stable(k):
        r = s.rotor.with_coupling(A_b=sign * k * typ["A_b"], B_a=sign * k * typ["B_a"])
        return loop_radius(replace(s, rotor=r)) < 1.0

    res = stability_limit(stable, 0.0, kw.pop("hi", 1.0), **kw)
    res["A_b"] = sign * res["limit"] * typ["A_b"] if math.isfinite(res["limit"]) else None
    res["B_a"] = sign * res["limit"] * typ["B_a"] if math.isfinite(res["limit"]) else None
    return res


def servo_limit(s: Setup, **kw) -> dict:
    """Smallest servo-frequency scaling keeping the pair stable (searched on ``1/scale``)."""
    if s.cfg.servo == "ideal":
        raise FcsitlError("an ideal servo has no bandwidth to scale")

    def stable(inv):
        return loop_radius(replace(s, cfg=replace(s.cfg, servo_scale=1.0 / inv))) < 1.0

    res = stability_limit(stable, 1.0, kw.pop("hi", 2.0), **kw)
    lim = res["limit"]
    scale = 1.0 / lim if math.isfinite(lim) else 0.0
    out = {"scale": scale, "evaluations": res["evaluations"], "searched_to_scale": 1.0 / res["searched_to"]}
    if s.cfg.servo == "first_order":
        out["bandwidth_rad_s"] = {a: s.cfg.bandwidth_rad_s[i] * scale for i, a in enumerate(ARRAY_ORDER)}
    else:
        out["natural_frequency_rad_s"] = {a: float(s.cfg.wn_rad_s[i] or 0.0) * scale for i, a in enumerate(ARRAY_ORDER)}
    return out


#: the latency search's end [s] (200 loop periods at 400 Hz: 400 delay states); beyond it "inf"
LATENCY_MAX_S = 0.5


def latency_limit(s: Setup, **kw) -> dict:
    """Largest gyro latency [s] keeping the pair stable (on top of the configured path);
    ``inf`` when the loop is still stable at :data:`LATENCY_MAX_S`."""

    def stable(tau):
        return loop_radius(replace(s, cfg=replace(s.cfg, latency_s=tau))) < 1.0

    # each loop period of latency adds two delay states: the search stops at LATENCY_MAX_S
    kw.setdefault("hi_max", LATENCY_MAX_S)
    res = stability_limit(stable, s.cfg.latency_s, kw.pop("hi", max(s.laws[0].dt, 2 * s.cfg.latency_s)), **kw)
    fs = s.airframe.plant.sensor.sample_rate_hz
    lim = res["limit"]
    return {
        "latency_s": lim,
        "gyro_samples": lim * fs if math.isfinite(lim) else math.inf,
        "loop_periods": lim / s.laws[0].dt if math.isfinite(lim) else math.inf,
        "evaluations": res["evaluations"],
        "searched_to_s": res["searched_to"],
    }


# ----------------------------------------------------------------------------------------------
# µ of the coupled loop


def _mu_setup(s: Setup, coupling_ranges):
    A, B, C, D = lft_arrays(s.airframe, s.rotor, coupling_ranges)
    k = B.shape[1] - 2
    lft = (B[:, :k], C[:k], D[:k, :k], D[:k, k:])
    # the LFT is in design coordinates: the rotor block of the path is (A, B2, C2) there
    plant = build_plant(s, rotor_abc=(A, B[:, k:], C[k:]), lft=lft)
    return plant, k


def exact_radius(s: Setup, delta: np.ndarray, coupling_ranges) -> float:
    """Spectral radius of the exactly discretized loop with the real perturbation ``delta``
    (``[dm, dc, dk] roll, [dm, dc, dk] pitch, (dA_b, dB_a)``)."""
    d = np.asarray(delta, float)
    per: dict[str, tuple[float, float, float] | None] = {
        a: (float(d[3 * i]), float(d[3 * i + 1]), float(d[3 * i + 2])) for i, a in enumerate(ARRAY_ORDER)
    }
    r = s.rotor
    if coupling_ranges is not None:
        r = r.with_coupling(A_b=r.A_b + coupling_ranges[0] * d[6], B_a=r.B_a + coupling_ranges[1] * d[7])
    try:
        abc = perturbed_rotor(s.airframe, r, per)
    except FcsitlError:
        return math.inf  # m, c or k non-positive: outside the physical box
    return loop_radius(replace(s, rotor=r), rotor_abc=abc)


def _bisect_ray(s, q, coupling_ranges, a_stable: float, a_unstable: float, rtol: float = 1e-6) -> float:
    lo, hi = a_stable, a_unstable
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if exact_radius(s, mid * q, coupling_ranges) >= 1.0:
            hi = mid
        else:
            lo = mid
    return float(hi)


def _first_unstable_scale(s, q, coupling_ranges, a_start: float, a_end: float, n: int) -> float:
    """Smallest ``a`` found unstable among ``n`` points of ``[a_start, a_end]`` (then bisected),
    inf when every point is stable. ``a_start`` is taken stable (below the µ bound)."""
    grid = np.geomspace(a_start, a_end, n + 1)[1:]
    prev = a_start
    for a in grid:
        if exact_radius(s, a * q, coupling_ranges) >= 1.0:
            return _bisect_ray(s, q, coupling_ranges, prev, a)
        prev = a
    return math.inf


def _components(M: np.ndarray, tol: float) -> list[list[int]]:
    """Groups of scalar blocks that ``M`` couples (|M_ij| or |M_ji| above ``tol``)."""
    n = M.shape[0]
    link = (np.abs(M) > tol) | (np.abs(M.T) > tol)
    seen, groups = set(), []
    for i in range(n):
        if i in seen:
            continue
        stack, g = [i], []
        seen.add(i)
        while stack:
            j = stack.pop()
            g.append(j)
            for k in np.flatnonzero(link[j]):
                if int(k) not in seen:
                    seen.add(int(k))
                    stack.append(int(k))
        groups.append(sorted(g))
    return groups


def mu_upper_reg(M: np.ndarray, blocks) -> float:
    """Upper bound of real µ for scalar blocks, robust to degenerate ``M``.

    * ``M`` that decouples into independent groups of blocks (the axes' parameters when the
      coupling is zero): µ is the largest µ of the groups.
    * A rank-one group of real scalars: µ is exact in closed form
      (:func:`fcsitl.analysis.mu.mu_real_rank_one`).
    * Otherwise SLICOT AB13MD (:func:`fcsitl.analysis.mu.mu_upper`).

    The first two cases are not only exact: AB13MD does not return in reasonable time (observed:
    minutes, then killed) on the block-diagonal rank-two ``M`` of a decoupled pair. Regularizing
    ``M`` instead (adding a small full complex matrix) made it return but moved the real-µ bound
    by a factor two on the coupled loop (the G scalings need the rank deficiency), so it is not
    done.
    """
    nrm = float(np.linalg.norm(M, 2))
    if nrm == 0:
        return 0.0
    best = 0.0
    for g in _components(M, 1e-9 * nrm):  # rounding leaves ~1e-11 between decoupled axes
        Mg = M[np.ix_(g, g)]
        bg = tuple(blocks[i] for i in g)
        if all(b.kind == "real" for b in bg):
            ex = mu_real_rank_one(Mg, bg, check_rank=True)
            if ex is not None:
                best = max(best, ex[0])
                continue
        if len(g) == 1:
            z = Mg[0, 0]
            val = abs(z) if bg[0].kind != "real" else (abs(z.real) if abs(z.imag) <= 1e-12 * abs(z) else 0.0)
            best = max(best, float(val))
            continue
        best = max(best, mu_upper(Mg, bg).value)
    return float(best)


def mu_coupled(s: Setup, *, coupling_ranges=None, omega=None, vertex_search: bool = True) -> dict:
    """Robust-stability µ of the coupled loop (six real parameters, plus the coupling).

    Parameters
    ----------
    s : Setup
    coupling_ranges : (w_Ab, w_Ba), optional
        Coupling uncertainty ``A_b0 ± w_Ab``, ``B_a0 ± w_Ba`` (default: ± the typical coupling;
        ``(0, 0)`` or a zero typical coupling leaves the coupling out).
    omega : array_like, optional
        Frequency grid [rad/s] below Nyquist.
    vertex_search : bool
        Bisect the exact loop along every sign vertex of the box for the lower bound.

    Returns
    -------
    dict
        ``upper`` (peak of the AB13MD bound), ``peak_frequency_rad_s``, ``margin = 1/upper``,
        ``lower`` (= 1/smallest destabilizing box scaling found on the exact loop),
        ``worst_delta`` (that perturbation), ``blocks``, curves ``omega``, ``upper_curve``.
    """
    typ = s.airframe.plant.rotor.typical_coupling
    if coupling_ranges is None:
        coupling_ranges = (abs(typ["A_b"]), abs(typ["B_a"]))
    if not any(coupling_ranges):
        coupling_ranges = None
    plant, k = _mu_setup(s, coupling_ranges)
    loop = close_pair(plant, s.laws, s.mode)
    rho = spectral_radius(loop.A, s.marginal)
    if rho >= 1:
        raise FcsitlError(f"the nominal coupled loop is unstable (spectral radius {rho:.6f}): no µ analysis")
    wsl, zsl = loop.inputs["w"], loop.outputs["z"]
    Bw, Cz, Dzw = loop.B[:, wsl], loop.C[zsl], loop.D[zsl, wsl]
    dt = plant.dt
    omega = default_omega(dt, 300) if omega is None else np.asarray(omega, float)
    blocks = tuple(Block("real") for _ in range(k))
    Mf = dfreq(loop.A, Bw, Cz, Dzw, dt, omega)
    up = np.array([mu_upper_reg(Mf[j], blocks) for j in range(omega.size)])

    def up_at(w):
        return mu_upper_reg(dfreq(loop.A, Bw, Cz, Dzw, dt, [w])[0], blocks)

    pk, wpk = refine_peak(up_at, omega, up)
    names = [f"{s_}_{a}" for a in ARRAY_ORDER for s_ in ("dm", "dc", "dk")] + (
        ["dA_b", "dB_a"] if coupling_ranges else []
    )
    res = {
        "upper": float(pk),
        "peak_frequency_rad_s": float(wpk),
        "margin": float(1.0 / pk) if pk > 0 else math.inf,
        "blocks": names,
        "coupling_ranges": None if coupling_ranges is None else {"A_b": coupling_ranges[0], "B_a": coupling_ranges[1]},
        "method": "AB13MD upper bound on the loop with the LFT's ports sampled (zero-order hold); lower bound by "
        "bisection on the exactly discretized perturbed loop along the box's sign vertices and the "
        "power-iteration direction",
        "omega": omega,
        "upper_curve": up,
    }
    # lower bound: destabilizing perturbations of the exact loop
    cands = []
    Zpk = dfreq(loop.A, Bw, Cz, Dzw, dt, [wpk])[0]
    _, Dl = mu_lower(Zpk, blocks, n_starts=4)
    if Dl is not None:
        q = np.real(np.diag(Dl))
        if np.max(np.abs(q)) > 0:
            cands.append(q / np.max(np.abs(q)))
    if vertex_search:
        for v in range(2**k):
            cands.append(np.array([1.0 if (v >> j) & 1 else -1.0 for j in range(k)]))
    # no perturbation smaller than 1/upper destabilizes the sampled-port loop; start a bit below
    a0 = 0.8 / max(pk, 1e-6)
    best, best_q = math.inf, None
    for q in cands:
        if math.isfinite(best):
            a = _first_unstable_scale(s, q, coupling_ranges, a0, best, 6)
        else:
            a = _first_unstable_scale(s, q, coupling_ranges, a0, 8 * a0, 24)
        if a < best:
            best, best_q = a, q
    res["lower"] = float(1.0 / best) if math.isfinite(best) else 0.0
    res["worst_delta"] = None if best_q is None else [float(x) for x in best * best_q]
    res["margin_bounds"] = [res["margin"], float(best)]
    return res


# ----------------------------------------------------------------------------------------------
# step responses, the whole analysis, report and figures


def step_responses(s: Setup, *, duration_s: float = 4.0, amplitude: float = 0.2) -> dict:
    """Linear closed-loop responses to a rate-command step on each axis (rate mode).

    Returns ``{t, <axis>: {rate: (n, 2), u: (n, 2)}}`` (array order columns) for a step of
    ``amplitude`` [rad/s] on that axis at ``t = 0``.
    """
    loop = close_pair(build_plant(s), s.laws, "rate")
    dt = loop.dt
    n = int(round(duration_s / dt)) + 1
    out: dict = {"t": np.arange(n) * dt}
    for i, name in enumerate(ARRAY_ORDER):
        X = np.zeros(loop.A.shape[0])
        v = np.zeros(loop.B.shape[1])
        rate = np.zeros((n, 2))
        u = np.zeros((n, 2))
        ac = np.zeros(2)
        rs, us = loop.outputs["rate"], loop.outputs["u"]
        for k in range(n):
            v[loop.inputs["r"]] = 0.0
            v[loop.inputs["r"].start + i] = amplitude
            v[loop.inputs["ac"]] = ac
            y = loop.C @ X + loop.D @ v
            rate[k], u[k] = y[rs], y[us]
            X = loop.A @ X + loop.B @ v
            ac = ac + dt * v[loop.inputs["r"]]
        out[name] = {"rate": rate, "u": u}
    return out


def analyze_pair(
    airframe: Airframe,
    files,
    *,
    coupling_scale: float | None = None,
    servo: str | None = None,
    latency_samples: float | None = None,
    delay_s: float = 0.0,
    mode: str = "rate",
    mu: bool = True,
    vertex_search: bool = True,
    steps: bool = False,
    progress=None,
) -> dict:
    """The coupled-loop analysis of a controller pair (see the module docstring).

    Parameters
    ----------
    airframe : Airframe
    files : two coefficient files (one per axis) or loaded ``Coefficients``.
    coupling_scale : float, optional
        Fly ``A_b, B_a = coupling_scale x typical`` instead of the file's coupling.
    servo, latency_samples, delay_s : plant-path overrides (see :func:`path_config`).
    mode : ``"rate"`` or ``"attitude"`` (the firmware's outer loop closed).
    mu, vertex_search : run the µ analysis (and its exact vertex lower bound).
    steps : also compute rate-step responses with the coupling as flown, at the typical
        coupling and at 0.95 x the coupling limit (``curves["steps"]``).
    progress : callable(str), optional

    Returns
    -------
    dict
        JSON-ready (curves under ``curves``).
    """
    with _single_thread():
        return _analyze_pair(
            airframe, files, coupling_scale, servo, latency_samples, delay_s, mode, mu, vertex_search, steps, progress
        )


def _single_thread():
    """Limit BLAS to one thread: the matrices here are small, and threaded BLAS on a busy
    machine makes each ``expm`` 100x slower (measured)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(1)


def _analyze_pair(
    airframe, files, coupling_scale, servo, latency_samples, delay_s, mode, mu, vertex_search, steps, progress
):
    say = progress or (lambda _m: None)
    laws = load_pair(files)
    rot = rotor_params(airframe, coupling_scale=coupling_scale)
    cfg = path_config(airframe, servo=servo, latency_samples=latency_samples, delay_s=delay_s)
    s = Setup(airframe, rot, cfg, laws, mode)
    rate_hz = 1.0 / laws[0].dt
    say("closing the coupled loop")
    plant = build_plant(s)
    A_cl = close_pair(plant, laws, mode).A
    s = replace(s, marginal=marginal_poles(A_cl))
    rho = spectral_radius(A_cl, s.marginal)
    res: dict = {
        "controllers": {lw.axis: {"method": lw.method, "file": lw.source, "order": int(lw.A.shape[0])} for lw in laws},
        "loop_rate_hz": rate_hz,
        "mode": mode,
        "plant": {
            "rotor": {k: float(v) if not isinstance(v, bool) else v for k, v in rot.__dict__.items()},
            "servo": cfg.servo,
            "servo_bandwidth_rad_s": dict(zip(ARRAY_ORDER, cfg.bandwidth_rad_s, strict=True)),
            "servo_natural_frequency_rad_s": dict(zip(ARRAY_ORDER, cfg.wn_rad_s, strict=True)),
            "antialias_hz": cfg.antialias_hz,
            "gyro_latency_s": cfg.latency_s,
            "transport_delay_s": cfg.delay_s,
            "typical_coupling": dict(airframe.plant.rotor.typical_coupling),
            "typical_coupling_source": airframe.plant.rotor.typical_source,
        },
        "stable": bool(rho < 1.0),
        "spectral_radius": rho,
        "marginal_poles_at_1": s.marginal,
        "curves": {},
    }
    if rho >= 1.0:
        return res
    say("disk margins")
    dm = disk_margins(plant, laws, mode=mode)
    res["curves"]["disk"] = {"omega": dm.pop("omega"), **dm.pop("alpha_curves")}
    res["disk_margins"] = dm
    say("coupling, servo and latency limits (bisection on closed-loop poles)")
    limits: dict = {}
    if any(airframe.plant.rotor.typical_coupling.values()):
        # (the opposite sign gives the same limit when the laws are decoupled: p -> -p mirrors it)
        limits["coupling_scale"] = coupling_limit(s, sign=1.0)
    if cfg.servo != "ideal":
        limits["servo"] = servo_limit(s)
    limits["gyro_latency"] = latency_limit(s)
    res["limits"] = limits
    if mu:
        say("µ of the coupled loop")
        m = mu_coupled(s, vertex_search=vertex_search)
        res["curves"]["mu"] = {"omega": m.pop("omega"), "upper": m.pop("upper_curve")}
        res["mu"] = m
    if steps:
        say("step responses")
        fam = {"as flown": s}
        if any(airframe.plant.rotor.typical_coupling.values()):
            typ = airframe.plant.rotor.typical_coupling
            fam["typical coupling"] = replace(s, rotor=s.rotor.with_coupling(**typ))
            lim = limits["coupling_scale"]["limit"]
            if math.isfinite(lim):
                k = 0.95 * lim
                fam[f"0.95 x limit ({k:.3g} x typical)"] = replace(
                    s, rotor=s.rotor.with_coupling(A_b=k * typ["A_b"], B_a=k * typ["B_a"])
                )
        res["curves"]["steps"] = {label: step_responses(su) for label, su in fam.items()}
    return res


def _f(x, spec=".4g") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "inf"
    return format(x, spec)


def format_report(res: dict) -> str:
    """Human-readable summary of :func:`analyze_pair`."""
    lines = []
    c = res["controllers"]
    lines.append(
        f"coupled pair at {res['loop_rate_hz']:g} Hz ({res['mode']} mode): "
        + ", ".join(f"{a} {c[a]['method']} (order {c[a]['order']})" for a in AXES)
    )
    pl = res["plant"]
    r = pl["rotor"]
    lines.append(
        f"  plant          rotor A_b {r['A_b']:.4g}, B_a {r['B_a']:.4g}; servo {pl['servo']}; gyro latency "
        f"{pl['gyro_latency_s'] * 1e3:.3g} ms; transport delay {pl['transport_delay_s'] * 1e3:.3g} ms"
    )
    lines.append(
        f"  MIMO stability {'stable' if res['stable'] else 'UNSTABLE'} (spectral radius {res['spectral_radius']:.6f})"
    )
    if not res["stable"]:
        return "\n".join(lines)
    dm = res["disk_margins"]
    for a in AXES:
        d = dm["loop_at_a_time"][a]
        lines.append(
            f"  disk {a:9s} alpha {_f(d['alpha'])}: gain [{_f(d['gain_margin'][0])}, {_f(d['gain_margin'][1])}], "
            f"phase ±{_f(d['phase_margin_deg'], '.3g')}° at {_f(d['frequency_rad_s'])} rad/s"
        )
    d = dm["simultaneous"]
    lines.append(
        f"  disk both      alpha {_f(d['alpha'])}: gain [{_f(d['gain_margin'][0])}, {_f(d['gain_margin'][1])}], "
        f"phase ±{_f(d['phase_margin_deg'], '.3g')}° at {_f(d['frequency_rad_s'])} rad/s"
    )
    lim = res.get("limits", {})
    if "coupling_scale" in lim:
        cl = lim["coupling_scale"]
        if math.isfinite(cl["limit"]):
            lines.append(f"  coupling limit {_f(cl['limit'])} x typical (A_b {_f(cl['A_b'])}, B_a {_f(cl['B_a'])})")
        else:
            lines.append(f"  coupling limit none found up to {_f(cl['searched_to'])} x typical")
    if "servo" in lim:
        sv = lim["servo"]
        bw = sv.get("bandwidth_rad_s") or sv.get("natural_frequency_rad_s")
        if sv["scale"] == 0:
            lines.append(f"  servo limit    none found down to {_f(sv['searched_to_scale'])} x nominal")
        else:
            lines.append(
                f"  servo limit    {_f(sv['scale'])} x nominal ("
                + ", ".join(f"{a} {_f(bw[a])} rad/s" for a in AXES)
                + ")"
            )
    gl = lim.get("gyro_latency")
    if gl and not math.isfinite(gl["latency_s"]):
        lines.append(f"  latency limit  none found up to {_f(gl['searched_to_s'] * 1e3)} ms")
    elif gl:
        lines.append(
            f"  latency limit  {_f(gl['latency_s'] * 1e3)} ms ({_f(gl['gyro_samples'], '.3g')} gyro samples, "
            f"{_f(gl['loop_periods'], '.3g')} loop periods)"
        )
    if "mu" in res:
        m = res["mu"]
        lines.append(
            f"  RS µ           upper {_f(m['upper'])} at {_f(m['peak_frequency_rad_s'])} rad/s, lower {_f(m['lower'])} "
            f"({len(m['blocks'])} real parameters; margin {_f(m['margin'])})"
        )
    return "\n".join(lines)


def _save(fig, path) -> str:
    """Lay out, write (PNG, 110 dpi) and close one figure; its path."""
    import matplotlib.pyplot as plt

    lay_out(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def write_figures(res: dict, outdir, *, tag: str = "pair") -> list[str]:
    """Disk-margin and µ curves (and the step responses, when computed) as PNG files in ``outdir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    made = []
    cv = res.get("curves", {})
    if "disk" in cv:
        d = cv["disk"]
        fig, ax = plt.subplots(figsize=(7, 4))
        for name in (*AXES, "simultaneous"):
            ax.semilogx(d["omega"], d[name], label=name if name != "simultaneous" else "both (simultaneous)")
        ax.set_xlabel("frequency [rad/s]")
        ax.set_ylabel("disk size α (balanced)")
        ax.set_ylim(0, max(2.0, 1.2 * float(np.nanmin([np.min(d[n]) for n in (*AXES, "simultaneous")]))))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{tag}: disk margin vs frequency (plant input)")
        made.append(_save(fig, out / f"{tag}_disk_margins.png"))
    if "mu" in cv:
        m = cv["mu"]
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.semilogx(m["omega"], m["upper"], "b-", label="µ upper (AB13MD)")
        if "mu" in res:
            ax.axhline(
                res["mu"]["lower"], color="r", ls="--", lw=0.8, label=f"µ lower (exact loop) {res['mu']['lower']:.3g}"
            )
        ax.axhline(1.0, color="k", lw=0.6)
        ax.set_xlabel("frequency [rad/s]")
        ax.set_ylabel("µ")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{tag}: robust stability µ, 2x2 loop")
        made.append(_save(fig, out / f"{tag}_mu.png"))
    steps = cv.get("steps")
    if steps:
        fig, axs = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
        for col, name in enumerate(AXES):
            i = ARRAY_ORDER.index(name)
            for label, st in steps.items():
                t = st["t"]
                axs[0, col].plot(t, st[name]["rate"][:, i], label=f"{label}")
                axs[1, col].plot(t, st[name]["rate"][:, 1 - i], label=f"{label}")
            axs[0, col].set_title(f"{name} step: {name} rate [rad/s]")
            axs[1, col].set_title(f"{name} step: off-axis ({ARRAY_ORDER[1 - i]}) rate [rad/s]")
            for a in axs[:, col]:
                a.grid(True, alpha=0.3)
        axs[1, 0].set_xlabel("time [s]")
        axs[1, 1].set_xlabel("time [s]")
        axs[0, 0].legend(fontsize=8)
        fig.suptitle(f"{tag}: 0.2 rad/s rate steps with rotor coupling")
        made.append(_save(fig, out / f"{tag}_steps_coupling.png"))
    return made


# ----------------------------------------------------------------------------------------------
# the thesis comparison's section: every method's tolerance of the rotor plant


def method_comparison(airframe: Airframe, pairs: dict, *, progress=None) -> dict:
    """Tolerated coupling, servo bandwidth and gyro latency of each method's pair, side by side.

    Parameters
    ----------
    airframe : Airframe
    pairs : dict
        method -> the two coefficient files or loaded ``Coefficients`` (one per axis).
    progress : callable(str), optional

    Returns
    -------
    dict
        method -> :func:`analyze_pair` result (no µ; with the step responses for the figures).
    """
    say = progress or (lambda _m: None)
    out = {}
    for method, files in pairs.items():
        say(f"[{method} pair] coupled rotor plant: margins and limits")
        out[method] = analyze_pair(airframe, files, mu=False, steps=True)
    return out


def comparison_markdown(comp: dict, figures: dict | None = None) -> str:
    """The thesis comparison's section on the coupled rotor plant (a markdown table per quantity)."""
    lines = [
        "## Beyond the design model: the coupled rotor plant",
        "",
        "Each method's pair flown in the exactly discretized 2x2 loop on the airframe's rotor-fuselage model",
        "(first-order servo, ideal gyro; docs/plant.md). The thesis analysed each axis alone on its design model;",
        "these numbers are ours. Coupling limit: the largest multiple of the typical cross coupling (A_b, B_a of",
        "[plant.rotor.typical_coupling]) the pair stays stable with; servo: the smallest bandwidth (scaling both",
        "servos); latency: the largest gyro latency; each by bisection on the closed-loop poles (rel. 1e-6).",
        "",
        "| pair | MIMO stable | disk margin α (both loops) | gain margin | phase margin [deg] | coupling limit [x typical] | min. servo bandwidth [rad/s] | max. gyro latency [ms] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for method, r in comp.items():
        if not r["stable"]:
            lines.append(f"| {method} pair | no (spectral radius {r['spectral_radius']:.6f}) | | | | | | |")
            continue
        d = r["disk_margins"]["simultaneous"]
        lim = r["limits"]
        cs = lim.get("coupling_scale", {})
        cl = cs.get("limit")
        cl_txt = _f(cl) if cl is None or math.isfinite(cl) else f"> {_f(cs['searched_to'])} (none found)"
        sv = lim.get("servo", {})
        bw = sv.get("bandwidth_rad_s") or sv.get("natural_frequency_rad_s") or {}
        if sv.get("scale") == 0:
            bw_txt = f"< {_f(sv['searched_to_scale'])} x nominal (none found)"
        else:
            bw_txt = ", ".join(f"{a} {_f(bw.get(a), '.3g')}" for a in AXES)
        gl = lim["gyro_latency"]
        lat = gl["latency_s"]
        lat_txt = _f(lat * 1e3) if math.isfinite(lat) else f"> {_f(gl['searched_to_s'] * 1e3)} (none found)"
        mark = f" ({r['marginal_poles_at_1']} pole(s) at z = 1 set aside)" if r.get("marginal_poles_at_1") else ""
        lines.append(
            f"| {method} pair | yes{mark} | {_f(d['alpha'])} | [{_f(d['gain_margin'][0], '.3g')}, {_f(d['gain_margin'][1], '.3g')}] "
            f"| ±{_f(d['phase_margin_deg'], '.3g')} | {cl_txt} | {bw_txt} | {lat_txt} |"
        )
    lines.append("")
    for method, figs in (figures or {}).items():
        for f in figs:
            lines.append(f"![{method}: {Path(f).stem}](figures/{Path(f).name})")
        lines.append("")
    return "\n".join(lines) + "\n"
