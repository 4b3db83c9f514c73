"""``fcsitl design --method pid --style px4|ardupilot``: the autopilots' PID rate laws, tuned by a stated rule.

The laws themselves live in the firmware (:mod:`firmware_model.control.pid`, the file's ``law``
section :mod:`firmware_model.lawspec`); this module chooses their gains on the chosen plant and
writes the coefficient document (``discrete``: the law's exact small-signal linearization,
``continuous``: its inverse-Tustin image, for ``analyze``).

The tuning rules (docs/design.md, "PID baselines"), both on the loop the firmware closes: the
law's linearization around the plant sampled exactly at the loop rate (design plant: the rate
model with a zero-order hold; flown plant: × servo × delays, :func:`fcsitl.analysis.flown.sampled_plant`):

* **px4**, the ideal-form gain: PX4's default ratios P : I : D = 0.15 : 0.2 : 0.003 (FF 0,
  MC_*RATE_FF's default) scaled by the K multiplier (``MC_*RATE_K``, which scales P, I and D
  together): K the largest that keeps the margins below.

Every gain raised is the largest that keeps the loop's gain margin >= 6 dB and phase margin
>= 45 deg (MIL-DTL-9490E, CONDUIT's stability specs): the model-based form of manual tuning's
"raise it until it oscillates, then back off".
* **ardupilot**, the FF-first manual procedure of the ArduPilot traditional-helicopter tuning
  guide (FF first, then D, then P): ``FF = 1 / g`` (the steady-state deflection per rad/s of
  the rate model, so the feed-forward alone makes the rate match the target); D half the largest
  D that keeps the margins below with P = I = 0 (backed off, leaving margin for P); ``I = FF``
  (the ratio of ArduPilot's heli defaults, I 0.15 and FF 0.15); then P the largest that keeps
  the margins with that D and I; IMAX, ILMI and the filters at their defaults.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import control as ct
import numpy as np

import firmware_model.coeffs as schema
from firmware_model.control.pid import linearization
from firmware_model.lawspec import ARDUPILOT, DEFAULTS, PX4, law_section, parse_law

from ..errors import DesignError
from .coefffile import TWO_DOF_INPUTS, build_document
from .discretize import Discretized

#: ``--style`` -> law type
STYLES = {"px4": PX4, "ardupilot": ARDUPILOT}
DEFAULT_STYLE = "px4"
#: the fraction of its margin-limited maximum D is backed off to before P is raised
GAIN_FRACTION = 0.5
#: the loop margins every tuned gain keeps (MIL-DTL-9490E, as CONDUIT's stability specs):
#: gain margin >= 6 dB, phase margin >= 45 deg
MIN_GAIN_MARGIN = 10 ** (6.0 / 20.0)
MIN_PHASE_MARGIN_DEG = 45.0
RULES = {
    "px4": "px4: PX4's default P:I:D (FF 0); K = the largest MC_*RATE_K with GM >= 6 dB and PM >= 45 deg",
    "ardupilot": "ardupilot (FF first): FF = 1/g; D = half the largest D with GM >= 6 dB, PM >= 45 deg "
    "(P = I = 0); I = FF; P = the largest with those margins (with that D and I)",
}
#: relative accuracy of the stability-limit search
LIMIT_RTOL = 1e-4


def inverse_tustin(A, B, C, D, dt: float) -> ct.StateSpace:
    """The continuous system whose Tustin (bilinear) discretization at ``dt`` is ``(A, B, C, D)``.

    ``Ac = (2/dt)(A − I)(A + I)⁻¹``, ``Bc = (2/dt)(A + I)⁻¹ B``, ``Cc = 2 C (A + I)⁻¹``,
    ``Dc = D − C (A + I)⁻¹ B``: the transfer function maps exactly under ``z = (1 + s dt/2)/(1 − s dt/2)``
    (needs no pole at z = −1; the laws' poles are at 1, 0 and 1 − α).
    """
    A, B, C, D = (np.atleast_2d(np.asarray(X, float)) for X in (A, B, C, D))
    n = A.shape[0]
    Pi = np.linalg.inv(A + np.eye(n))
    return ct.ss((2.0 / dt) * (A - np.eye(n)) @ Pi, (2.0 / dt) * Pi @ B, 2.0 * C @ Pi, D - C @ Pi @ B)


def sampled_plant(axis, dt: float, spec=None) -> ct.StateSpace:
    """The plant the law closes its loop around, sampled exactly at ``dt``: the design plant with
    a zero-order hold, or the flown plant (``spec``) with servo and delays."""
    if spec is None:
        from ..models.uncertain import nominal_plant

        return ct.ss(ct.sample_system(nominal_plant(axis), dt, method="zoh"))
    from ..analysis.flown import sampled_plant as flown_sampled

    return flown_sampled(axis, spec, dt)


def _feedback_ss(kind: str, gains: dict, dt: float) -> ct.StateSpace:
    """The law's feedback part (measured rate -> command, negated) as a minimal discrete system."""
    A, B, C, D = linearization(parse_law(law_section(kind, "pitch", gains), "pitch"), dt)
    keep = list(range(A.shape[0]))
    ki = gains.get("I", DEFAULTS[kind]["I"]) * (gains.get("K", 1.0) if kind == PX4 else 1.0)
    if ki == 0.0:  # the integrator state is then unreachable: its pole at 1 is not the loop's
        keep.remove(0 if kind == PX4 else 3)
    ix = np.ix_(keep, keep)
    return ct.ss(A[ix], -B[keep, 1:2], C[:, keep], -D[:, 1:2], dt)


def loop_radius(kind: str, gains: dict, Pd: ct.StateSpace) -> float:
    """Spectral radius of the law's feedback loop around the sampled plant ``Pd`` (< 1: stable)."""
    cl = ct.feedback(Pd * _feedback_ss(kind, gains, float(Pd.dt)), 1)
    return float(np.max(np.abs(cl.poles()))) if cl.nstates else 0.0


def margins(kind: str, gains: dict, Pd: ct.StateSpace) -> tuple[float, float, bool]:
    """(gain margin [abs], phase margin [deg], stable) of the law's feedback loop around ``Pd``."""
    L = ct.ss(_feedback_ss(kind, gains, float(Pd.dt)) * Pd)
    stable = loop_radius(kind, gains, Pd) < 1.0
    with warnings.catch_warnings():  # python-control notes it evaluates on the frequency grid ('frd')
        warnings.filterwarnings("ignore", message="stability_margins: Falling back", category=UserWarning)
        gm, pm, *_ = ct.stability_margins(L)
    gm = float("inf") if gm is None or not np.isfinite(gm) else float(gm)
    pm = float("inf") if pm is None or not np.isfinite(pm) else float(pm)
    return gm, pm, stable


def meets_margins(kind: str, gains: dict, Pd: ct.StateSpace) -> bool:
    """Stable with GM >= 6 dB and PM >= 45 deg (:data:`MIN_GAIN_MARGIN`, :data:`MIN_PHASE_MARGIN_DEG`)."""
    gm, pm, stable = margins(kind, gains, Pd)
    return stable and gm >= MIN_GAIN_MARGIN and pm >= MIN_PHASE_MARGIN_DEG


def largest_gain(ok: Callable[[float], bool], start: float) -> float:
    """The largest scale ``s`` with ``ok(s)``, by expansion then bisection (``ok`` holds near 0)."""
    lo, hi = 0.0, float(start)
    for _ in range(60):
        if not ok(hi):
            break
        lo, hi = hi, hi * 2.0
    else:
        raise DesignError(f"the margins hold for every gain up to {hi:g}: no gain to tune against")
    while hi - lo > LIMIT_RTOL * hi:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def stability_limit(radius: Callable[[float], float], start: float) -> float:
    """The smallest scale ``s > 0`` at which ``radius(s)`` reaches 1, by expansion then bisection."""
    lo, hi = 0.0, float(start)
    for _ in range(60):
        if radius(hi) >= 1.0:
            break
        lo, hi = hi, hi * 2.0
    else:
        raise DesignError(f"the loop stays stable for every gain up to {hi:g}: no stability limit to tune against")
    while hi - lo > LIMIT_RTOL * hi:
        mid = 0.5 * (lo + hi)
        if radius(mid) >= 1.0:
            hi = mid
        else:
            lo = mid
    return lo


def tune(style: str, axis, Pd: ct.StateSpace) -> tuple[dict, dict]:
    """The gains (generic keys) of ``style`` tuned on the sampled plant ``Pd``, and the record of how."""
    if style not in STYLES:
        raise DesignError(f"--style {style!r}: choose one of {', '.join(STYLES)}")
    kind = STYLES[style]
    base = dict(DEFAULTS[kind])
    base.pop("H_OPTIONS", None)
    if kind == PX4:
        k_lim = stability_limit(lambda k: loop_radius(kind, {**base, "K": k}, Pd), 1.0)
        k = largest_gain(lambda k: meets_margins(kind, {**base, "K": k}, Pd), 1e-2)
        gains = {**base, "K": k}
        rec = {"rule": RULES["px4"], "K_stability_limit": k_lim}
    else:
        ff = 1.0 / float(axis.dc_gain)
        zero = {**base, "FF": ff, "P": 0.0, "I": 0.0, "D": 0.0}
        d_lim = largest_gain(lambda d: meets_margins(kind, {**zero, "D": d}, Pd), 1e-4)
        d = GAIN_FRACTION * d_lim  # backed off, leaving margin for P
        p = largest_gain(lambda p: meets_margins(kind, {**zero, "D": d, "I": ff, "P": p}, Pd), 1e-3)
        gains = {**base, "FF": ff, "D": d, "P": p, "I": ff}
        rec = {"rule": RULES["ardupilot"], "D_margin_limit": d_lim}
    gm, pm, _ = margins(kind, gains, Pd)
    rec.update(gain_margin_db=float(20 * np.log10(gm)) if np.isfinite(gm) else None, phase_margin_deg=pm)
    return gains, rec


def step_metrics_linear(kind: str, gains: dict, Pd: ct.StateSpace, seconds: float = 3.0) -> dict:
    """Overshoot [%], 2 % settling [s] and peak command of the law's linear 2-DOF loop for a unit rate step."""
    from ..analysis.metrics import step_metrics

    dt = float(Pd.dt)
    A, B, C, D = linearization(parse_law(law_section(kind, "pitch", gains), "pitch"), dt)
    K = ct.ss(A, B, C, D, dt)
    from ..analysis.loops import two_dof_loop_abcd

    # u = K [r; y], y = Pd u (+ d): the same interconnection algebra in discrete time
    cl = ct.ss(*two_dof_loop_abcd(Pd, K), dt)
    n = int(round(seconds / dt))
    t = np.arange(n) * dt
    out = np.asarray(ct.step_response(cl[:, 0], t).outputs)
    y, u = out[0].ravel(), out[1].ravel()
    m = step_metrics(t, y, 1.0)
    return {
        "overshoot_pct": float(m["overshoot_pct"]),
        "settling_time_s": float(m["settling_time_s"]),
        "peak_command_per_rad_s": float(np.max(np.abs(u))),
    }


def _airframe_text(af) -> str | None:
    """The airframe file's text for the provenance hash (None when it moved since it was loaded)."""
    from ..airframe import airframe_text
    from ..errors import AirframeError

    src = af.source
    try:
        return airframe_text(src.removeprefix("shipped:")) if src else None
    except (OSError, AirframeError):
        return None


def _plain(x):
    """``x`` with numpy scalars as Python numbers and non-finite numbers as None (JSON-ready)."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None  # JSON has no inf (a step not settled in the window)
    return x


def design_pid(ax, af, rate_hz: float, style: str | None, spec=None, progress=None) -> dict:
    """Tune and document one axis's PID law (see the module docstring).

    Returns ``{"K": continuous controller (inverse Tustin of the linearization), "doc": the
    finalized document, "figures": ..., "details": ...}`` (the pipeline wraps it in its outcome).
    """
    style = style or DEFAULT_STYLE
    if style not in STYLES:
        raise DesignError(f"--style {style!r}: choose one of {', '.join(STYLES)}")
    say = progress or (lambda s: None)
    kind = STYLES[style]
    dt = 1.0 / rate_hz
    Pd = sampled_plant(ax, dt, spec)
    say(f"{ax.name}: {kind}: tuning on the {'flown' if spec is not None else 'design'} plant sampled at {rate_hz:g} Hz")
    gains, record = tune(style, ax, Pd)
    sec = law_section(kind, ax.name, gains)
    law = parse_law(sec, ax.name)
    A, B, C, D = linearization(law, dt)
    Kd = ct.ss(A, B, C, D, dt)
    Kc = inverse_tustin(A, B, C, D, dt)
    step = step_metrics_linear(kind, gains, Pd)
    figures: dict = {
        "style": style,
        "law": kind,
        "tuning": record,
        "gains": {k: float(v) for k, v in gains.items()},
        "discrete_loop_spectral_radius": loop_radius(kind, gains, Pd),
        "linear_step": step,
        "order": int(A.shape[0]),
    }
    say(
        f"{ax.name}: {kind}: {record['rule']}; linear step overshoot {step['overshoot_pct']:.3g} %, "
        f"settling {step['settling_time_s']:.3g} s"
    )
    design_inputs = {"method": "pid", "style": style, "axis": ax.name, "rate_hz": rate_hz}
    if spec is not None:
        design_inputs.update(plant="flown", flown=spec.as_dict())
    warns = []
    if spec is None:
        warns.append(
            "tuned on the design plant (no servo, no delay): its margins allow gains the flown plant does not; "
            "tune PID baselines with --plant flown (docs/design.md, 'PID baselines')"
        )
    disc = Discretized(
        Kc=Kc, Kd=Kd, dt=dt, method="law", prewarp_rad_s=None, realization="law linearization", warnings=warns
    )
    doc = build_document(
        airframe=af,
        axis=ax,
        method="pid",
        disc=disc,
        inputs=TWO_DOF_INPUTS,
        design=_plain(figures),
        design_inputs=_plain(design_inputs),
        airframe_text=_airframe_text(af),
    )
    doc = {k: v for k, v in doc.items() if k not in ("sha256", "anti_windup")}
    doc["law"] = sec
    doc["sos"] = None
    doc["discrete"] = {**doc["discrete"], "method": "exact linearization of the law (no discretization)"}
    doc = schema.finalize(doc)
    schema.validate(doc, f"pid_{ax.name}")
    details = {"law": law} if spec is None else {"law": law, "flown_spec": spec}
    return {"K": Kc, "doc": doc, "figures": figures, "details": details}
