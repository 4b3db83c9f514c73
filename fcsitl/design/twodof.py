"""Two degrees of freedom: a reference model ahead of the feedback controller (pure).

The feedback controller ``K`` (synthesized on the flown plant) is kept for the measurement; the
reference enters through a reference model ``F(s) = wr² / (s + wr)²`` (critically damped, unit
DC gain), so the controller the firmware flies is

    u = K (F r − y),   inputs [rate_cmd, rate]:   [K F, −K]

(the coefficient file's two-input form). The loop's robustness (its sensitivity, µ) is ``K``'s,
unchanged; only the reference path is slowed to what the servo can follow.

``wr`` is chosen by a stated rule (:func:`choose_reference`): the fastest reference model for
which a step of ``step`` [rad/s] (default the thesis's 0.2 rad/s) on the nominal flown plant keeps
the command within :data:`COMMAND_FRACTION` of the deflection limit and the servo's deflection
rate within :data:`SLEW_FRACTION` of its slew limit, bisected on ``log wr`` over
[:data:`WR_MIN`, :data:`WR_MAX`] rad/s to 1 %. Within those margins the flight stays linear, so
the linear flown model predicts it (docs/design.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..analysis.flown import continuous_loop
from ..analysis.metrics import step_metrics
from ..errors import DesignError
from ..models.flown import FlownSpec

DEFAULT_STEP_RAD_S = 0.2
COMMAND_FRACTION = 0.8
SLEW_FRACTION = 0.8
WR_MIN, WR_MAX = 0.5, 500.0
_T = np.linspace(0.0, 3.0, 6001)


@dataclass(frozen=True)
class ReferenceChoice:
    wr_rad_s: float  #: reference-model corner [rad/s]
    step_rad_s: float
    peak_command: float  #: of the step, on the nominal flown plant [normalized]
    peak_deflection_rate_per_s: float
    overshoot_pct: float
    settling_time_s: float

    def as_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


def reference_model(wr_rad_s: float) -> ct.StateSpace:
    """``F(s) = wr² / (s + wr)²``."""
    w = float(wr_rad_s)
    return ct.ss([[0.0, 1.0], [-(w**2), -2.0 * w]], [[0.0], [w**2]], [[1.0, 0.0]], [[0.0]])


def two_dof(K: ct.StateSpace, F: ct.StateSpace) -> ct.StateSpace:
    """``[K F, −K]``: inputs ``[rate_cmd, rate]``, one output; states F's then K's."""
    K, F = ct.ss(K), ct.ss(F)
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(X, float)) for X in (K.A, K.B, K.C, K.D))
    Af, Bf, Cf = (np.atleast_2d(np.asarray(X, float)) for X in (F.A, F.B, F.C))
    nk, nf = K.nstates, F.nstates
    Ak, Bk, Ck = Ak.reshape(nk, nk), Bk.reshape(nk, 1), Ck.reshape(1, nk)
    A = np.block([[Af, np.zeros((nf, nk))], [Bk @ Cf, Ak]])
    B = np.block([[Bf, np.zeros((nf, 1))], [np.zeros((nk, 1)), -Bk]])
    C = np.hstack([Dk @ Cf, Ck])
    D = np.hstack([np.zeros((1, 1)), -Dk])
    return ct.ss(A, B, C, D, inputs=["rate_cmd", "rate"], outputs=["u"])


def step_peaks(axis, spec: FlownSpec, K2: ct.StateSpace, step: float) -> dict:
    """Peak command, peak deflection rate, overshoot and settling of a ``step`` on the nominal flown plant."""
    cl = continuous_loop(axis, spec, K2)
    r = ct.forced_response(cl[:, 0], _T, step * np.ones_like(_T))
    y, u, dfl = r.outputs
    m = step_metrics(_T, y / step)
    return {
        "peak_command": float(np.max(np.abs(u))),
        "peak_deflection_rate_per_s": float(np.max(np.abs(np.gradient(dfl, _T)))),
        "overshoot_pct": float(m["overshoot_pct"]),
        "settling_time_s": float(m["settling_time_s"]),
    }


def choose_reference(axis, spec: FlownSpec, K: ct.StateSpace, step: float = DEFAULT_STEP_RAD_S) -> ReferenceChoice:
    """The fastest reference model within the command and slew margins (module docstring).

    Raises
    ------
    DesignError
        When even ``wr`` = :data:`WR_MIN` exceeds a margin (the feedback path alone kicks).
    """
    u_lim = COMMAND_FRACTION * min(abs(axis.u_min), abs(axis.u_max))
    slew = SLEW_FRACTION * axis.u_rate_limit

    def ok(w):
        p = step_peaks(axis, spec, two_dof(K, reference_model(w)), step)
        return p["peak_command"] <= u_lim and p["peak_deflection_rate_per_s"] <= slew, p

    good, p = ok(WR_MIN)
    if not good:
        raise DesignError(
            f"--two-dof: even a {WR_MIN} rad/s reference model makes a {step} rad/s step command "
            f"{p['peak_command']:.3g} (limit {u_lim:.3g}) or slew {p['peak_deflection_rate_per_s']:.3g}/s "
            f"(limit {slew:.3g}/s) on the flown {axis.name} plant"
        )
    lo, hi = np.log(WR_MIN), np.log(WR_MAX)
    best = p
    if ok(WR_MAX)[0]:
        lo = hi
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        g, pm = ok(np.exp(mid))
        if g:
            lo, best = mid, pm
        else:
            hi = mid
    wr = float(np.exp(lo))
    best = ok(wr)[1]
    return ReferenceChoice(wr_rad_s=wr, step_rad_s=step, **best)
