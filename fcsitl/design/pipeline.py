"""From an airframe to a coefficient document: synthesis, discretization, checks.

:func:`design` is the one entry the CLI, the SITL defaults and the export tests call. It is
pure (returns documents); writing files is the caller's business (the files of the shipped
defaults: :mod:`fcsitl.design.cache`, which imports this module on a miss; this module imports
nothing of the cache, so the two are no circle).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import control as ct
import numpy as np

import firmware_model.coeffs as schema

from ..airframe import Airframe, airframe_text, load_airframe
from ..analysis.flown import ERROR_INPUTS as RATE_ERROR
from ..analysis.flown import TWO_DOF_INPUTS, sampled_loop_radius
from ..errors import AirframeError, DesignError
from ..models.flown import (
    DEFAULT_PADE_ORDER,
    PLANTS,
    FlownSpec,
    actuator_ss,
    flown_generalized_plant,
    flown_plant,
    flown_spec,
)
from ..models.generalized import generalized_plant, performance_plant
from ..models.uncertain import nominal_plant
from .coefffile import RATE_INPUTS, build_document
from .di import DEFAULT_ESTIMATOR_TIME_CONSTANT_S, DI_INPUTS, di_controller
from .discretize import discretize
from .hinf import mixsyn
from .lsdp import ncfsyn
from .methods import METHODS, SHIPPED_METHODS  # noqa: F401  (the one list, re-exported for callers)


@dataclass
class DesignOutcome:
    method: str
    axis: str
    K: ct.StateSpace  #: continuous controller (error feedback; DI: 3 inputs)
    doc: dict  #: finalized coefficient document
    figures: dict = field(default_factory=dict)
    details: dict = field(default_factory=dict)


def _unit_inputs(names):
    return tuple({"name": n, "unit": schema.KNOWN_INPUTS[n]} for n in names)


def design(
    method: str,
    axis: str,
    *,
    airframe: Airframe | str | None = None,
    rate_hz: float | None = None,
    gamma: float | None = None,
    factor: float = 1.1,
    prewarp_rad_s: float | None = None,
    fast: str | None = None,
    order: int | None = None,
    mu_options: dict | None = None,
    mu_thorough: bool = False,
    progress: Callable[[str], None] | None = None,
    plant: str = "design",
    servo: str = "first_order",
    pade_order: int | None = None,
    two_dof: bool | None = None,
    integral: bool | None = None,
    style: str | None = None,
) -> DesignOutcome:
    """Design one axis's controller with ``method`` and return its coefficient document.

    Parameters
    ----------
    method : {"hinf", "lsdp", "di", "mu"}
    axis : {"pitch", "roll"}
    airframe : Airframe or path or shipped name, optional
        Default the shipped ``joker3``.
    rate_hz : float, optional
        Runtime rate [Hz]; default the airframe's ``loop_rate_hz``.
    gamma : float, optional
        H∞: synthesize at exactly this γ instead of the γ iteration.
    factor : float
        LSDP: γ = factor · γmin (MATLAB ncfsyn's default 1.1).
    order : int, optional
        Reduce the controller to this order by balanced truncation before discretizing.
    fast : {"refuse", "keep", "residualize"}, optional
        Controller poles beyond the loop's Nyquist frequency: refuse (default for H∞, LSDP,
        DI), keep them through Tustin (default for µ, whose D-K controllers carry fast poles
        from the D-scale fits), or residualize them. The discrete loop with the nominal plant
        (zero-order hold at the loop rate) must be stable in every case.
    mu_options : dict, optional
        µ: :class:`fcsitl.design.musyn.DKOptions` fields the user named; they win over the profile.
    mu_thorough : bool
        µ: the longer D-K search and polish (``--thorough``) instead of the quick profile
        (:func:`fcsitl.design.musyn.design_options`).
    plant : {"design", "flown"}
        Synthesize on the thesis's rate model (default) or on the flown plant
        (:mod:`fcsitl.models.flown`: × servo × Padé of the delays; H∞ and µ with the airframe's
        ``wu_flown`` when it gives one).
    servo, pade_order : the flown plant's servo model and Padé order (``plant="flown"`` only).
    two_dof : bool, optional
        H∞, LSDP, µ: the two-input controller ``[rate_cmd, rate]`` with a reference model
        (:mod:`fcsitl.design.twodof`). Default: on with ``plant="flown"``, off otherwise.
    integral : bool, optional
        DI: the output-disturbance estimator (integral action). Default: on with
        ``plant="flown"``, off otherwise (the thesis's DI).
    style : {"px4", "ardupilot"}, optional
        PID: whose rate law the file runs (default px4), tuned by :mod:`fcsitl.design.pid`'s rule.
    """
    if method not in METHODS:
        raise DesignError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    af = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
    ax = af.axis(axis)
    rate = float(rate_hz or af.loop_rate_hz)
    if not schema.MIN_RATE_HZ <= rate <= schema.MAX_RATE_HZ:
        raise DesignError(
            f"--rate {rate:g} Hz is outside the loop rates [{schema.MIN_RATE_HZ:g}, {schema.MAX_RATE_HZ:g}] Hz"
        )
    if style is not None and method != "pid":
        raise DesignError("--style applies to --method pid only")
    if method == "pid" and two_dof is not None:
        raise DesignError("--two-dof / --one-dof do not apply to --method pid (its law is two-input by nature)")
    flown = _flown_options(method, af, axis, rate, plant, servo, pade_order, two_dof, integral)
    if method == "pid":
        from .pid import design_pid

        pid = design_pid(ax, af, rate, style, flown.spec, progress)
        return DesignOutcome(method="pid", axis=ax.name, **pid)
    try:
        return _design(
            method, ax, af, rate, gamma, factor, prewarp_rad_s, fast, order, mu_options, mu_thorough, progress, flown
        )
    except np.linalg.LinAlgError as e:  # values that make a Riccati equation or a discretization singular
        raise DesignError(
            f"{af.source or af.name}: the {method} design of {axis} at {rate:g} Hz is numerically singular ({e}); "
            "check the airframe's values and loop_rate_hz (or --rate)"
        ) from None


@dataclass(frozen=True)
class FlownOptions:
    """What ``plant="flown"`` changes (None: the thesis's design plant)."""

    spec: FlownSpec | None
    two_dof: bool
    integral: bool

    def as_dict(self) -> dict:
        return {
            "plant": "flown" if self.spec else "design",
            "flown": self.spec.as_dict() if self.spec else None,
            "two_dof": self.two_dof,
            "integral": self.integral,
        }


def _flown_options(method, af, axis, rate, plant, servo, pade_order, two_dof, integral) -> FlownOptions:
    if plant not in PLANTS:
        raise DesignError(f"--plant {plant!r}: choose one of {', '.join(PLANTS)}")
    flown = plant == "flown"
    if not flown and (servo != "first_order" or pade_order is not None):
        raise DesignError("--servo and --pade-order apply to --plant flown only")
    if two_dof and method == "di":
        raise DesignError("--two-dof applies to --method hinf, lsdp and mu (DI has its own reference path)")
    if two_dof and not flown:
        raise DesignError("--two-dof needs --plant flown (the reference model is chosen on the flown plant)")
    if integral is not None and method != "di":
        raise DesignError("--integral / --no-integral apply to --method di only")
    spec = (
        flown_spec(af, axis, servo=servo, pade_order=pade_order or DEFAULT_PADE_ORDER, rate_hz=rate) if flown else None
    )
    return FlownOptions(
        spec=spec,
        two_dof=bool(flown if two_dof is None else two_dof) and method != "di",
        integral=bool(flown if integral is None else integral) and method == "di",
    )


def _design(
    method, ax, af, rate, gamma, factor, prewarp_rad_s, fast, order, mu_options, mu_thorough, progress, flown
) -> DesignOutcome:
    axis = ax.name
    say = progress or (lambda s: None)
    figures: dict = {}
    details: dict = {}
    inputs = RATE_INPUTS
    design_inputs = {"method": method, "axis": axis, "rate_hz": rate}
    spec = flown.spec
    if spec is not None or flown.two_dof or flown.integral:
        design_inputs.update(flown.as_dict())
        if spec is not None:
            say(
                f"{axis}: flown plant: {spec.servo} servo {spec.servo_wn_rad_s:g} rad/s, delay "
                f"{spec.delay_s * 1e3:.3g} ms (Padé order {spec.pade_order})"
            )
    wu = ax.wu_flown if spec is not None and ax.wu_flown is not None else ax.wu
    if spec is not None:
        details.update(flown_spec=spec, wu=wu)

    def gen_plant():
        return generalized_plant(ax) if spec is None else flown_generalized_plant(ax, spec, wu=wu)

    if method == "hinf":
        P = performance_plant(gen_plant())
        say(f"{axis}: H∞ mixed sensitivity, γ iteration")
        hinf = mixsyn(
            P, gamma=gamma, progress=lambda t: say(f"  γ = {t.gamma:.5f}  {'pass' if t.passed else 'fail'}  {t.reason}")
        )
        K = hinf.K
        figures.update(gamma=hinf.gamma, gamma_opt=hinf.gamma_opt, hinf_norm=hinf.achieved)
        details["gamma_iterations"] = [t.as_dict() for t in hinf.iterations]
        design_inputs.update(gamma=gamma, gamma_low=1.0, gamma_high=10.0, tol=1e-3, wp=ax.wp.as_dict(), wu=wu.as_dict())
    elif method == "lsdp":
        say(f"{axis}: loop shaping (Glover–McFarlane), factor {factor}")
        G = nominal_plant(ax) if spec is None else flown_plant(ax, spec)
        lsdp = ncfsyn(G, ax.w1.tf(), ax.w2.tf(), factor=factor)
        K = lsdp.K
        figures.update(emax=lsdp.emax, gamma_min=lsdp.gamma_min, gamma=lsdp.gamma, factor=factor)
        design_inputs.update(factor=factor, w1=ax.w1.as_dict(), w2=ax.w2.as_dict())
    elif method == "di":
        say(f"{axis}: dynamic inversion")
        est = None
        if flown.integral:
            est = actuator_ss(spec) if spec is not None else ct.ss([], [], [], [[1.0]])
            say(f"{axis}: output-disturbance estimator (integral action), τ = {DEFAULT_ESTIMATOR_TIME_CONSTANT_S:g} s")
            design_inputs["estimator_time_constant_s"] = DEFAULT_ESTIMATOR_TIME_CONSTANT_S
        K = di_controller(ax, estimator=est)
        inputs = _unit_inputs(DI_INPUTS)
        design_inputs.update(di_wn=ax.di_wn, di_zeta=ax.di_zeta, attitude_gain=ax.di_attitude_gain)
    else:  # mu
        try:
            from .musyn import design_options, dk_iteration
        except ImportError:
            raise DesignError("µ-synthesis (D-K iteration) is not available in this build") from None
        P = gen_plant()
        if spec is not None:
            design_inputs["wu"] = wu.as_dict()
        # the µ-K polish is on by default: D-K alone stalls at RP µ 1.010 on pitch (docs/mu.md §8)
        given = dict(mu_options or {})
        opts = design_options(given, thorough=mu_thorough)
        extra = {k: v for k, v in given.items() if k != "polish"}
        say(
            f"{axis}: µ-synthesis by D-K iteration"
            + (", then the µ-K polish" if opts["polish"] else "")
            + (" (thorough)" if mu_thorough else "")
            + "".join(f", {k} {v}" for k, v in extra.items())
        )
        K, info = dk_iteration(P, progress=say, **opts)
        figures.update({k: v for k, v in info.items() if isinstance(v, (int, float, str))})
        details["iterations"] = info.get("iterations", [])
        design_inputs.update(mu_options=opts)
    if flown.two_dof:
        K = _with_reference(ax, spec, K, rate, say, figures, details, design_inputs)
        inputs = _unit_inputs(TWO_DOF_INPUTS)
    if spec is not None and fast is None and method != "mu":
        fast = "residualize"  # the Padé approximant's observer copy lies beyond Nyquist
    return to_document(
        method,
        ax,
        K,
        airframe=af,
        rate_hz=rate,
        inputs=inputs,
        order=order,
        fast=fast,
        prewarp_rad_s=prewarp_rad_s,
        figures=figures,
        details=details,
        design_inputs=design_inputs,
        spec=spec,
    )


def _with_reference(ax, spec, K, rate, say, figures, details, design_inputs) -> ct.StateSpace:
    """The two-input form ``[K F, −K]`` with the reference model of :mod:`fcsitl.design.twodof`
    (recorded in ``figures``, ``details`` and ``design_inputs``)."""
    from .twodof import choose_reference, reference_model, two_dof

    Kfb = _fast_modes_residualized(K, rate)
    ref = choose_reference(ax, spec, Kfb)
    say(
        f"{ax.name}: two-degree-of-freedom form, reference model wr = {ref.wr_rad_s:.4g} rad/s "
        f"(step {ref.step_rad_s:g} rad/s: command {ref.peak_command:.3g}, slew {ref.peak_deflection_rate_per_s:.3g}/s)"
    )
    figures["reference_model_rad_s"] = ref.wr_rad_s
    details["reference"] = ref.as_dict()
    design_inputs["reference_model"] = {"form": "wr^2/(s+wr)^2", "wr_rad_s": ref.wr_rad_s}
    return two_dof(Kfb, reference_model(ref.wr_rad_s))


def _fast_modes_residualized(K, rate):
    """``K`` with its modes beyond Nyquist/4 replaced by their DC contribution (as ``--fast
    residualize`` does at discretization), so the reference model is chosen on the flown law."""
    from .discretize import split_fast

    K = ct.ss(K)
    nyq = np.pi * rate
    if K.nstates and np.max(np.abs(np.linalg.eigvals(K.A))) > nyq:
        return split_fast(K, nyq / 4)[0]
    return K


def to_document(
    method: str,
    ax,
    K: ct.StateSpace,
    *,
    airframe: Airframe,
    rate_hz: float,
    inputs=RATE_INPUTS,
    order: int | None = None,
    fast: str | None = None,
    prewarp_rad_s: float | None = None,
    figures: dict | None = None,
    details: dict | None = None,
    design_inputs: dict | None = None,
    spec: FlownSpec | None = None,
) -> DesignOutcome:
    """A continuous controller of one axis → (optionally reduced) discretized, checked document.

    The one path from a controller to a coefficient document, for :func:`design` and for
    ``fcsitl reduce``: balanced truncation to ``order`` (refused when the reduced loop is
    unstable), discretization (``fast`` default: keep for µ, refuse otherwise), the check that
    the sampled loop around the nominal plant is stable (rate controllers), and the document.
    """
    figures = dict(figures or {})
    design_inputs = dict(design_inputs or {})
    K = ct.ss(K)
    if order is not None:
        from .reduce import reduce_controller

        K = reduce_controller(K, order, axis=ax)
        design_inputs["order"] = order
    if fast is None:
        fast = "keep" if method == "mu" else "refuse"
    figures.setdefault("order_synthesized", int(K.nstates))
    disc = discretize(K, rate_hz, prewarp_rad_s=prewarp_rad_s, fast=fast)
    figures["order"] = int(disc.Kc.nstates)
    names = tuple(i["name"] for i in inputs)
    if spec is not None and names in (RATE_ERROR, TWO_DOF_INPUTS):
        rho = sampled_loop_radius(disc.Kd, names, ax, spec)
        figures["discrete_loop_spectral_radius"] = rho
        if rho >= 1.0:
            raise DesignError(
                f"the discretized {method} controller does not stabilize the exactly sampled flown plant at "
                f"{rate_hz:g} Hz (closed-loop spectral radius {rho:.6f}); raise --pade-order or --rate"
            )
    elif len(inputs) in (1, 2):  # rate controllers (2: [rate_cmd, rate], their feedback part)
        rho = discrete_loop_radius(nominal_plant(ax), disc.Kd if len(inputs) == 1 else _feedback(disc.Kd))
        figures["discrete_loop_spectral_radius"] = rho
        if rho >= 1.0:
            raise DesignError(
                f"the discretized {method} controller does not stabilize the nominal plant at {rate_hz:g} Hz "
                f"(closed-loop spectral radius {rho:.6f}); raise --rate or try another --fast choice"
            )
    doc = build_document(
        airframe=airframe,
        axis=ax,
        method=method,
        disc=disc,
        inputs=inputs,
        design=_jsonable(figures),
        design_inputs=_jsonable(design_inputs),
        airframe_text=_safe_text(airframe),
    )
    return DesignOutcome(method=method, axis=ax.name, K=disc.Kc, doc=doc, figures=figures, details=dict(details or {}))


def _feedback(Kd: ct.StateSpace) -> ct.StateSpace:
    from ..analysis.loops import feedback_part

    return feedback_part(Kd)


def discrete_loop_radius(G: ct.StateSpace, Kd: ct.StateSpace) -> float:
    """Spectral radius of the loop of a discrete error-feedback controller around ``G``
    sampled with a zero-order hold at the controller's period (< 1: stable)."""
    Gd = ct.sample_system(ct.ss(G), Kd.dt, method="zoh")
    cl = ct.feedback(Gd * Kd, 1)
    return float(np.max(np.abs(cl.poles()))) if cl.nstates else 0.0


def _safe_text(af: Airframe) -> str | None:
    src = af.source
    try:
        return airframe_text(src.removeprefix("shipped:")) if src else None
    except (OSError, AirframeError):  # the file moved or changed since it was loaded
        return None


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x
