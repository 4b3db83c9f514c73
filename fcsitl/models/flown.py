"""The flown plant as a design model: rate dynamics × servo × delays (pure, python-control).

What the firmware drives (docs/sitl.md, the plant simulator) is not the thesis's bare rate model
``G(s) = g wn² / (s² + 2 ζ wn s + wn²)`` but

    u --hold (ZOH at the loop rate)--> --transport delay--> servo --> deflection --> G(s) --> rate

* **servo**: first order ``ws / (s + ws)`` (``axes.<axis>.actuator.servo_bandwidth_rad_s``) or
  second order ``wn² / (s² + 2 ζ wn s + wn²)`` (``plant.servo.<axis>``), as the scenario flies it;
  its slew and deflection limits are nonlinear and are not in the linear model;
* **transport delay** ``airframe.transport_delay_s`` [s] (default 0: the shipped SITL scenarios
  fly none);
* **computation delay** ``airframe.computation_delay_samples`` loop periods (default 0: the
  lockstep firmware answers each sample with the command it computed from it, held over the
  period that follows; ``fcsitl.sitl.crosscheck`` reproduces the SITL to 1e-9 with no delay);
* **zero-order hold** of the loop: the average delay of a sample-and-hold, half a period.

The three delays are one delay ``τ = transport + computation · T + T/2`` approximated by a Padé
approximant of a stated order (default 2) so the continuous synthesis machinery (H∞, LSDP, µ) and
the Tustin discretization stay as they are (docs/design.md, "The flown plant", says why and what
it costs). :func:`flown_spec` refuses a delay the approximant does not cover: its phase error at
the coverage frequency (a quarter of the loop's Nyquist frequency, where the discretization starts
to warn) must stay below :data:`MAX_PHASE_ERROR_DEG`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import control as ct
import numpy as np

from ..airframe import Airframe, Axis, Weight
from ..errors import DesignError
from .generalized import weight_ss
from .uncertain import mds_lft, nominal_plant, perturbed_plant

#: the plants a design can be made on (``fcsitl design --plant``)
PLANTS = ("design", "flown")
#: the servo models of the flown plant (the scenario's ``plant.servo`` of a flight)
FLOWN_SERVOS = ("first_order", "second_order")
DEFAULT_PADE_ORDER = 2
MAX_PADE_ORDER = 6
#: largest phase error of the Padé approximant at the coverage frequency [deg]
MAX_PHASE_ERROR_DEG = 5.0


@dataclass(frozen=True)
class FlownSpec:
    """The flown plant's additions to one axis's rate model (SI units)."""

    axis: str
    servo: str  #: "first_order" or "second_order"
    servo_wn_rad_s: float  #: servo bandwidth (first order) or natural frequency (second order)
    servo_zeta: float | None  #: second order only
    transport_delay_s: float
    computation_delay_s: float
    hold_delay_s: float  #: half the loop period
    pade_order: int
    loop_rate_hz: float

    @property
    def delay_s(self) -> float:
        """The total delay the Padé approximant stands for [s]."""
        return self.transport_delay_s + self.computation_delay_s + self.hold_delay_s

    @property
    def coverage_rad_s(self) -> float:
        """The frequency up to which the approximant must be faithful: Nyquist/4 [rad/s]."""
        return np.pi * self.loop_rate_hz / 4.0

    def as_dict(self) -> dict:
        return {**asdict(self), "delay_s": self.delay_s, "coverage_rad_s": self.coverage_rad_s}


def pade_phase_error_deg(delay_s: float, order: int, w_rad_s: float) -> float:
    """|phase of the Padé approximant − (−w τ)| at ``w`` [deg] (the approximant is all-pass)."""
    if delay_s <= 0:
        return 0.0
    num, den = ct.pade(delay_s, order)
    h = np.polyval(num, 1j * w_rad_s) / np.polyval(den, 1j * w_rad_s)
    err = np.angle(h * np.exp(1j * w_rad_s * delay_s))
    return float(abs(np.degrees(err)))


def flown_spec(
    af: Airframe,
    axis: str,
    *,
    servo: str = "first_order",
    pade_order: int = DEFAULT_PADE_ORDER,
    rate_hz: float | None = None,
) -> FlownSpec:
    """The flown plant of ``axis``, checked: every refusal is one line naming the key.

    Raises
    ------
    DesignError
        An unknown servo, a second-order servo the airframe has no data for, a Padé order outside
        1..:data:`MAX_PADE_ORDER`, or a delay the approximant does not cover.
    """
    if servo not in FLOWN_SERVOS:
        raise DesignError(f"--servo {servo!r}: the flown plant's servo is one of {', '.join(FLOWN_SERVOS)}")
    if not isinstance(pade_order, int) or not 1 <= pade_order <= MAX_PADE_ORDER:
        raise DesignError(f"--pade-order {pade_order!r} must be an integer in 1..{MAX_PADE_ORDER}")
    ax = af.axis(axis)
    rate = float(rate_hz or af.loop_rate_hz)
    if servo == "first_order":
        wn, zeta = ax.servo_bandwidth, None
    else:
        sd = af.plant.servo[axis]
        if sd.wn is None or sd.zeta is None:
            raise DesignError(
                f"'plant.servo.{axis}.natural_frequency_rad_s' and 'damping' are needed for --servo second_order "
                f"(the airframe {af.name!r} gives none)"
            )
        wn, zeta = sd.wn, sd.zeta
    spec = FlownSpec(
        axis=axis,
        servo=servo,
        servo_wn_rad_s=float(wn),
        servo_zeta=None if zeta is None else float(zeta),
        transport_delay_s=float(af.transport_delay_s),
        computation_delay_s=float(af.computation_delay_samples) / rate,
        hold_delay_s=0.5 / rate,
        pade_order=pade_order,
        loop_rate_hz=rate,
    )
    err = pade_phase_error_deg(spec.delay_s, pade_order, spec.coverage_rad_s)
    if err > MAX_PHASE_ERROR_DEG:
        raise DesignError(
            f"'airframe.transport_delay_s' = {spec.transport_delay_s:g} s (total delay {spec.delay_s * 1e3:.3g} ms with "
            f"the computation delay and the hold) is beyond the order-{pade_order} Padé approximant: phase error "
            f"{err:.1f}° > {MAX_PHASE_ERROR_DEG:g}° at {spec.coverage_rad_s:.4g} rad/s (Nyquist/4); raise --pade-order"
        )
    return spec


def servo_ss(spec: FlownSpec) -> ct.StateSpace:
    """The servo, command → deflection, unit DC gain."""
    w = spec.servo_wn_rad_s
    if spec.servo == "first_order":
        return ct.ss([[-w]], [[w]], [[1.0]], [[0.0]])
    z = float(spec.servo_zeta)  # type: ignore[arg-type]
    return ct.ss([[0.0, 1.0], [-(w**2), -2 * z * w]], [[0.0], [w**2]], [[1.0, 0.0]], [[0.0]])


def delay_ss(spec: FlownSpec, delay_s: float | None = None) -> ct.StateSpace:
    """The Padé approximant of the total delay (or of ``delay_s``); static 1 for no delay."""
    tau = spec.delay_s if delay_s is None else float(delay_s)
    if tau <= 0:
        return ct.ss([], [], [], [[1.0]])
    num, den = ct.pade(tau, spec.pade_order)
    return ct.ss(ct.tf(num, den))


def actuator_ss(spec: FlownSpec, *, servo_wn_rad_s: float | None = None, delay_s: float | None = None) -> ct.StateSpace:
    """Command → deflection of the flown plant: servo after the delay (strictly proper)."""
    s = servo_ss(spec if servo_wn_rad_s is None else _with_servo(spec, servo_wn_rad_s))
    return ct.ss(s * delay_ss(spec, delay_s))


def _with_servo(spec: FlownSpec, w: float) -> FlownSpec:
    from dataclasses import replace

    return replace(spec, servo_wn_rad_s=float(w))


def flown_plant(axis: Axis, spec: FlownSpec, delta=None) -> ct.StateSpace:
    """The flown plant command → rate: (perturbed) rate model × actuator."""
    G = nominal_plant(axis) if delta is None else perturbed_plant(axis, delta)
    return ct.ss(G * actuator_ss(spec))


def with_actuator(G: ct.StateSpace, act: ct.StateSpace | None) -> ct.StateSpace:
    """``G`` driven through ``act`` (``act`` None: ``G`` itself)."""
    return ct.ss(G) if act is None else ct.ss(ct.ss(G) * act)


def flown_generalized_plant(
    axis: Axis, spec: FlownSpec, wp: Weight | None = None, wu: Weight | None = None
) -> ct.StateSpace:
    """The thesis's generalized plant (:func:`fcsitl.models.generalized.generalized_plant`) on the
    flown plant: the same channels ``[pertin(3), d, u] -> [pertout(3), e_p, e_u, y]``, with the
    rate model driven by the actuator's deflection while ``Wu`` weighs the command ``u``.

    States: rate model, actuator, Wp, Wu.
    """
    G = mds_lft(axis)
    act = actuator_ss(spec)
    Wp = weight_ss(wp or axis.wp)
    Wu = weight_ss(wu or axis.wu)
    mats = [tuple(np.asarray(M, float) for M in (S.A, S.B, S.C, S.D)) for S in (G, act, Wp, Wu)]
    (Ag, Bg, Cg, Dg), (Aa, Ba, Ca, Da), (Aw, Bw, Cw, Dw), (Au, Bu, Cu, Du) = mats
    if np.any(Da):
        raise DesignError("the actuator model must be strictly proper")
    ng, na, nw, nu_ = (M[0].shape[0] for M in mats)
    n = ng + na + nw + nu_
    g, a = slice(0, ng), slice(ng, ng + na)
    w, u = slice(ng + na, ng + na + nw), slice(ng + na + nw, n)
    A = np.zeros((n, n))
    B = np.zeros((n, 5))
    C = np.zeros((6, n))
    D = np.zeros((6, 5))
    cx = Cg[3:4]
    A[g, g] = Ag
    A[g, a] = Bg[:, 3:4] @ Ca  # the rate model's control input is the deflection
    B[g, 0:3] = Bg[:, 0:3]
    A[a, a] = Aa
    B[a, 4:5] = Ba
    A[w, g] = Bw @ cx
    A[w, w] = Aw
    B[w, 3:4] = Bw
    A[u, u] = Au
    B[u, 4:5] = Bu
    C[0:3, g] = Cg[0:3]
    C[0:3, a] = Dg[0:3, 3:4] @ Ca
    D[0:3, 0:3] = Dg[0:3, 0:3]
    C[3:4, g] = Dw @ cx
    C[3:4, w] = Cw
    D[3:4, 3:4] = Dw
    C[4:5, u] = Cu
    D[4:5, 4:5] = Du
    C[5:6, g] = -cx
    D[5, 3] = -1.0
    return ct.ss(
        A,
        B,
        C,
        D,
        inputs=["pertin_m", "pertin_c", "pertin_k", "d", "u"],
        outputs=["pertout_m", "pertout_c", "pertout_k", "e_p", "e_u", "y"],
        name=f"Pflown_{axis.name}",
    )


# ---------------------------------------------------------------------------------------------
# The flown plant's own uncertainty: servo bandwidth and delay beside (δm, δc, δk)


@dataclass(frozen=True)
class FlownUncertainty:
    """The extra uncertain blocks of the flown plant (from the airframe's ranges)."""

    servo_p: float  #: servo bandwidth ws = ws0 (1 + servo_p δs), |δs| <= 1 (0: no block)
    delay_max_s: float  #: |delay − nominal| <= delay_max_s: complex multiplicative block (0: no block)
    delay_weight_gain: float  #: k of W_d(s) = k θ s / (θ s / 2 + 1), covering |1 − e^{−jωθ}| for |θ| <= θmax

    @property
    def names(self) -> tuple[str, ...]:
        return (("delta_servo",) if self.servo_p else ()) + (("delta_delay",) if self.delay_max_s else ())

    def as_dict(self) -> dict:
        return {**asdict(self), "blocks": list(self.names)}


def delay_weight_gain(theta_s: float, n: int = 4000) -> float:
    """The smallest ``k`` with ``|k θ jω / (θ jω / 2 + 1)| >= max_{|t| <= θ} |1 − e^{−jωt}|`` on a grid
    of ``ωθ`` in [1e-3, 1e3] (scale-free: the same for every ``θ``), rounded up by 0.1 %."""
    x = np.logspace(-3, 3, n)  # ω θ
    need = np.where(x < np.pi, np.abs(1 - np.exp(-1j * x)), 2.0)
    have = np.abs(x / (1j * x / 2 + 1))
    return float(np.max(need / have) * 1.001) if theta_s > 0 else 0.0


def flown_uncertainty(af: Airframe, axis: str, spec: FlownSpec) -> FlownUncertainty:
    """The servo-bandwidth and delay blocks of ``axis`` from the airframe's ranges.

    Raises
    ------
    DesignError
        A servo-bandwidth range with a second-order servo (the block is the first-order lag's).
    """
    lo, hi = af.axis(axis).servo_bandwidth_range
    ws0 = af.axis(axis).servo_bandwidth
    if spec.servo != "first_order" and (lo, hi) != (ws0, ws0):
        raise DesignError(
            f"'axes.{axis}.actuator.servo_bandwidth_range_rad_s' is a first-order servo's range: "
            "µ with --servo second_order has no servo block (drop the range or use --servo first_order)"
        )
    p = max(hi - ws0, ws0 - lo) / ws0 if spec.servo == "first_order" else 0.0
    dlo, dhi = af.transport_delay_range_s
    th = max(dhi - af.transport_delay_s, af.transport_delay_s - dlo)
    return FlownUncertainty(servo_p=float(p), delay_max_s=float(th), delay_weight_gain=delay_weight_gain(th))


def flown_uncertain_plant(
    axis: Axis, spec: FlownSpec, unc: FlownUncertainty, wp: Weight | None = None, wu: Weight | None = None
) -> ct.StateSpace:
    """The flown generalized plant with the extra blocks: inputs ``[pertin(3), pertin_servo?,
    pertin_delay?, d, u]``, outputs ``[pertout(3), pertout_servo?, pertout_delay?, e_p, e_u, y]``.

    ``u`` → Padé of the nominal delay → ``v``; the applied command ``v + w_d`` with
    ``w_d = Δd z_d``, ``z_d = W_d v`` (a delay change within ``±delay_max_s``: complex block);
    first-order servo ``d' = ws0 (v + w_d − d) + ws0 p w_s``, ``z_s = v + w_d − d``, ``w_s = δs z_s``
    (real block; a second-order servo is nominal); the rate model's LFT as in
    :func:`flown_generalized_plant`.
    """
    G = ct.ss(mds_lft(axis))
    Pd = delay_ss(spec)
    Wp = weight_ss(wp or axis.wp)
    Wu = weight_ss(wu or axis.wu)
    names_in = ["pertin_m", "pertin_c", "pertin_k"]
    names_out = ["pertout_m", "pertout_c", "pertout_k"]
    syss = []
    G = ct.ss(G.A, G.B, G.C, G.D, inputs=["wm", "wc", "wk", "defl"], outputs=["zm", "zc", "zk", "x"], name="G")
    syss.append(ct.ss(Pd.A, Pd.B, Pd.C, Pd.D, inputs=["u"], outputs=["v"], name="pade"))
    if unc.delay_max_s:
        th, k = unc.delay_max_s, unc.delay_weight_gain
        Wd = ct.ss(ct.tf([k * th, 0.0], [th / 2, 1.0]))
        syss.append(ct.ss(Wd.A, Wd.B, Wd.C, Wd.D, inputs=["v"], outputs=["zd"], name="Wd"))
        syss.append(ct.ss([], [], [], [[1.0, 1.0]], inputs=["v", "wd"], outputs=["ua"], name="sum_d"))
    else:
        syss.append(ct.ss([], [], [], [[1.0]], inputs=["v"], outputs=["ua"], name="sum_d"))
    if spec.servo == "first_order":
        w0, p = spec.servo_wn_rad_s, unc.servo_p
        srv = ct.ss(
            [[-w0]],
            [[w0, w0 * p]],
            [[1.0], [-1.0]],
            [[0.0, 0.0], [1.0, 0.0]],
            inputs=["ua", "ws"],
            outputs=["defl", "zs"],
            name="servo",
        )
    else:
        S = servo_ss(spec)
        srv = ct.ss(
            S.A,
            np.hstack([np.asarray(S.B), np.zeros((S.nstates, 1))]),
            np.vstack([np.asarray(S.C), np.zeros((1, S.nstates))]),
            np.zeros((2, 2)),
            inputs=["ua", "ws"],
            outputs=["defl", "zs"],
            name="servo",
        )
    syss.append(srv)
    syss.append(ct.ss(Wp.A, Wp.B, Wp.C, Wp.D, inputs=["xd"], outputs=["e_p"], name="Wp"))
    syss.append(ct.ss(Wu.A, Wu.B, Wu.C, Wu.D, inputs=["u"], outputs=["e_u"], name="Wu"))
    syss.append(ct.ss([], [], [], [[1.0, 1.0], [-1.0, -1.0]], inputs=["x", "d"], outputs=["xd", "y"], name="meas"))
    ext_in = ["wm", "wc", "wk"]
    ext_out = ["zm", "zc", "zk"]
    if unc.servo_p and spec.servo == "first_order":
        ext_in.append("ws")
        ext_out.append("zs")
        names_in.append("pertin_servo")
        names_out.append("pertout_servo")
    else:
        syss.append(ct.ss([], [], [], [[0.0]], inputs=["zero"], outputs=["ws"], name="no_ws"))
    if unc.delay_max_s:
        ext_in.append("wd")
        ext_out.append("zd")
        names_in.append("pertin_delay")
        names_out.append("pertout_delay")
    P = ct.interconnect(
        [G, *syss],
        inplist=[*ext_in, "d", "u"],
        outlist=[*ext_out, "e_p", "e_u", "y"],
        check_unused=False,
    )
    return ct.ss(
        P.A,
        P.B,
        P.C,
        P.D,
        inputs=[*names_in, "d", "u"],
        outputs=[*names_out, "e_p", "e_u", "y"],
        name=f"Punc_{axis.name}",
    )
