"""Robust stability margin of a rate loop against the real parameters (δm, δc, δk).

Like MATLAB's ``robstab``: the smallest scaling ``k`` of the uncertainty box
``|δm|, |δc|, |δk| ≤ 1`` at which some perturbation destabilizes the loop, with bounds, the
destabilizing perturbation and the frequency at which the closed-loop pole crosses the
imaginary axis. ``k = 1 / max_ω µ(M11(jω))`` (thesis 5.3).

Method: the perturbation channels enter the plant through a single signal (row ``ẋ₂`` of the
mass-damper-spring LFT), so ``M11(jω)`` has rank one for *every* controller and real µ is exact
in closed form (:func:`fcsitl.analysis.mu.mu_real_rank_one`). The peak over frequency is refined
by golden-section search around the largest grid maxima (relative frequency accuracy 1e-5), and
the result is verified by the poles of the perturbed closed loop. If ``M11`` is not rank one
(another plant), the AB13MD upper bound and the power-iteration lower bound are used instead and
the margin comes with bounds ``[1/upper, 1/lower]``.
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..airframe import resolve_axis
from ..errors import FcsitlError
from .mu import (
    RS_BLOCKS,
    FrequencyResponder,
    all_rank_one,
    bounds_entry,
    check_bounds,
    mu_lower,
    mu_upper,
    rank_one_lp,
    refine_peak,
)

__all__ = [
    "default_omega",
    "closed_loop_poles_with_delta",
    "check_nominal_stable",
    "robstab_M",
    "robstab",
    "di_uncertainty_loop",
    "robstab_di",
]


def default_omega(n_freq: int = 400) -> np.ndarray:
    """Default analysis grid: ``n_freq`` points log-spaced over 1e-3 … 1e4 rad/s."""
    if n_freq < 10:
        raise FcsitlError(f"n_freq must be at least 10, got {n_freq}")
    return np.logspace(-3, 4, int(n_freq))


def closed_loop_poles_with_delta(M: ct.StateSpace, delta, n_pert: int = 3) -> np.ndarray:
    """Poles of ``F_u(M, diag(delta))``: the closed loop with the real perturbations closed.

    ``M`` is a closed-loop system whose first ``n_pert`` inputs/outputs are the perturbation
    channels; returns the eigenvalues [rad/s] of ``A + B1 Δ (I - D11 Δ)⁻¹ C1``.
    """
    A, B, C, D = (np.asarray(X, float) for X in (M.A, M.B, M.C, M.D))
    Dl = np.diag(np.asarray(delta, float))
    B1, C1, D11 = B[:, :n_pert], C[:n_pert], D[:n_pert, :n_pert]
    X = np.linalg.solve(np.eye(n_pert) - Dl @ D11, Dl)
    return np.linalg.eigvals(A + B1 @ X @ C1)


def check_nominal_stable(M: ct.StateSpace) -> None:
    """Refuse an unstable nominal closed loop (µ analysis needs a stabilizing controller).

    Parameters
    ----------
    M : control.StateSpace
        The nominal closed loop.

    Raises
    ------
    FcsitlError
        If a pole of ``M`` has a non-negative real part (the message names it).
    """
    ev = np.linalg.eigvals(np.asarray(M.A, float)) if M.nstates else np.zeros(0)
    if ev.size and np.max(ev.real) >= 0:
        raise FcsitlError(
            f"the nominal closed loop is unstable (pole at {ev[np.argmax(ev.real)]:.4g}); "
            "µ analysis needs a stabilizing controller (check the feedback sign: u = K·(r − rate))"
        )


def robstab_M(M11: ct.StateSpace, omega=None, *, M: ct.StateSpace | None = None, rtol: float = 1e-5) -> dict:
    """Robust-stability µ and margin of the perturbation channels ``M11`` (3 inputs, 3 outputs).

    Parameters
    ----------
    M11 : control.StateSpace
        Closed loop from the perturbation outputs to their inputs (pertin → pertout).
    omega : array_like, optional
        Frequency grid [rad/s] (default :func:`default_omega`).
    M : control.StateSpace, optional
        Closed loop whose first three channels are M11 (for the pole check; default M11).
    rtol : float
        Relative frequency accuracy of the peak.

    Returns
    -------
    dict
        ``upper, lower`` (peak µ bounds), ``peak_frequency_rad_s``, ``margin`` (=1/µ peak),
        ``margin_bounds [1/upper, 1/lower]``, ``worst_delta [δm, δc, δk]`` (on the margin's
        box surface), ``gap`` (relative, (upper-lower)/upper), ``exact`` (bool), ``method``,
        ``poles_check`` and curves ``omega, upper_curve, lower_curve``.
    """
    omega = default_omega() if omega is None else np.asarray(omega, float)
    M = M11 if M is None else M
    check_nominal_stable(M)
    resp = FrequencyResponder(M11)
    Mf = resp(omega)
    exact = all_rank_one(Mf)
    if exact:

        def mu_at(w):
            return float(rank_one_lp(np.diag(resp.at(w))[None])[0][0])

        curve, _ = rank_one_lp(np.einsum("kii->ki", Mf))
        peak, wpk = refine_peak(mu_at, omega, curve, rtol=rtol)
        Z = resp.at(wpk)
        mu_v, dl = rank_one_lp(np.diag(Z)[None])
        mu_pk = float(mu_v[0])
        delta = dl[0] / mu_pk if mu_pk > 0 else np.zeros(3)
        up_ab = mu_upper(Z, RS_BLOCKS).value  # AB13MD at the peak (conservative cross-check)
        upper = lower = mu_pk
        up_curve = lo_curve = curve
        method = "exact real µ (rank-one M11, closed form), golden-section peak refinement"
    else:
        up_curve = np.array([mu_upper(Mf[k], RS_BLOCKS).value for k in range(len(omega))])
        lo_curve = np.array([mu_lower(Mf[k], RS_BLOCKS)[0] for k in range(len(omega))])
        upper, wpk = refine_peak(lambda w: mu_upper(resp.at(w), RS_BLOCKS).value, omega, up_curve, rtol=rtol)
        Z = resp.at(wpk)
        lower_f, D = mu_lower(Z, RS_BLOCKS, n_starts=8)
        lower = lower_f
        kl = int(np.argmax(lo_curve))
        delta = np.real(np.diag(D)) if D is not None else np.zeros(3)
        if lo_curve[kl] > lower:
            lower = float(lo_curve[kl])
            _, D = mu_lower(Mf[kl], RS_BLOCKS, n_starts=8)
            delta = np.real(np.diag(D)) if D is not None else np.zeros(3)
        up_ab = upper
        mu_pk = lower
        method = "AB13MD upper, power-iteration lower (M11 not rank one)"
    chk = check_bounds(upper, lower, what="RS µ", upper_of="AB13MD", lower_of="power iteration")
    upper = chk["upper"]  # in order: a crossed upper bound is raised to the lower (check_bounds)
    res = {
        "upper": float(upper),
        "lower": float(lower),
        "peak_frequency_rad_s": float(wpk),
        "margin": float(chk["margin"]),
        "margin_bounds": [float(x) for x in chk["margin_bounds"]],
        "bounds_check": bounds_entry(chk),
        "worst_delta": [float(x) for x in delta],
        "gap": float((upper - lower) / upper) if upper > 0 else 0.0,
        "exact": bool(exact),
        "ab13md_upper_at_peak": float(up_ab),
        "method": method,
        "omega": omega,
        "upper_curve": up_curve,
        "lower_curve": lo_curve,
    }
    if mu_pk > 0:
        res["poles_check"] = _poles_check(M, np.asarray(delta, float), wpk)
    else:
        res["poles_check"] = {"note": "µ = 0 at every frequency: no real perturbation destabilizes"}
    return res


def _poles_check(M: ct.StateSpace, delta: np.ndarray, w: float) -> dict:
    """Poles of the loop perturbed by ``delta`` (should sit on ±jw), 0.999·delta (stable) and
    1.001·delta (unstable)."""
    ev = closed_loop_poles_with_delta(M, delta)
    j = int(np.argmin(np.abs(ev - 1j * w))) if w > 0 else int(np.argmin(np.abs(ev)))
    pole = ev[j]
    inner = closed_loop_poles_with_delta(M, 0.999 * delta)
    outer = closed_loop_poles_with_delta(M, 1.001 * delta)
    return {
        "pole": [float(pole.real), float(pole.imag)],
        "distance_to_jw": float(abs(pole - 1j * w)),
        "relative_distance": float(abs(pole - 1j * w) / max(w, 1.0)),
        "max_real_part_0999": float(np.max(inner.real)),
        "max_real_part_1001": float(np.max(outer.real)),
        "crosses": bool(np.max(inner.real) < 0 <= np.max(outer.real)),
    }


def robstab(axis, K: ct.StateSpace, *, P: ct.StateSpace | None = None, omega=None, rtol: float = 1e-5) -> dict:
    """Robust stability margin of the rate loop ``u = K·(r − rate)`` of one axis.

    Parameters
    ----------
    axis : fcsitl.airframe.Axis or str
        The axis (a name loads it from the shipped joker3 airframe).
    K : control.StateSpace
        Rate controller (1 input: rate error [rad/s]; or 2: [rate_cmd, rate], whose feedback
        part :func:`fcsitl.analysis.loops.feedback_part` is analysed; 1 output: cyclic [normalized]).
    P : control.StateSpace, optional
        Generalized plant (default :func:`fcsitl.models.generalized.generalized_plant`).
    omega : array_like, optional
        Frequency grid [rad/s].

    Returns
    -------
    dict
        See :func:`robstab_M`; in addition ``plant_poles_check`` re-does the pole check with
        :func:`fcsitl.models.uncertain.perturbed_plant` and ``K`` (when the perturbed m, c, k
        stay positive).
    """
    from ..models.generalized import close_loop, generalized_plant
    from ..models.uncertain import perturbed_plant
    from .loops import feedback_part

    axis = resolve_axis(axis)
    P = generalized_plant(axis) if P is None else P
    K = feedback_part(K)  # a 2-DOF [rate_cmd, rate] controller: stability is its feedback part's
    M = close_loop(P, K)
    res = robstab_M(M[[0, 1, 2], [0, 1, 2]], omega, M=M, rtol=rtol)
    d = np.asarray(res["worst_delta"])
    if np.any(d != 0):
        try:
            G = perturbed_plant(axis, [float(x) for x in d])
        except ValueError as e:
            res["plant_poles_check"] = {"note": f"not checked with perturbed_plant: {e}"}
        else:
            L = ct.feedback(ct.series(ct.ss(K), G), 1)
            ev = L.poles()
            w = res["peak_frequency_rad_s"]
            j = int(np.argmin(np.abs(ev - 1j * w)))
            res["plant_poles_check"] = {
                "pole": [float(ev[j].real), float(ev[j].imag)],
                "relative_distance": float(abs(ev[j] - 1j * w) / max(w, 1.0)),
            }
    return res


def di_uncertainty_loop(axis, K_di: ct.StateSpace) -> ct.StateSpace:
    """Closed loop pertin(3) → pertout(3) of a dynamic-inversion controller.

    ``K_di`` has inputs ``[attitude_cmd, attitude, rate]`` (``fcsitl.models.di``); the loop is
    the uncertain rate dynamics (mass-damper-spring LFT), the attitude ``∫ rate`` and
    ``u = K_di [0, attitude, rate]`` (rate loop and outer attitude loop together).
    """
    from ..models.uncertain import mds_lft

    axis = resolve_axis(axis)
    K = ct.ss(K_di)
    if K.ninputs != 3 or K.noutputs != 1:
        raise FcsitlError(
            f"a DI controller has 3 inputs [attitude_cmd, attitude, rate] and 1 output; got {K.ninputs}x{K.noutputs}"
        )
    G = mds_lft(axis)
    Gs = ct.ss(G.A, G.B, G.C, G.D, inputs=["u_m", "u_c", "u_k", "u"], outputs=["y_m", "y_c", "y_k", "rate"], name="G")
    integ = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], inputs=["rate"], outputs=["attitude"], name="I")
    Kn = ct.ss(K.A, K.B, K.C, K.D, inputs=["attitude_cmd", "attitude", "rate"], outputs=["u"], name="K")
    cmd = ct.ss([], [], [], [[0.0]], inputs=["zero"], outputs=["attitude_cmd"], name="cmd")
    sys = ct.interconnect([Gs, integ, Kn, cmd], inputs=["u_m", "u_c", "u_k"], outputs=["y_m", "y_c", "y_k"])
    return ct.ss(sys)


def robstab_di(axis, K_di: ct.StateSpace, *, omega=None, rtol: float = 1e-5) -> dict:
    """Robust stability margin of the DI loop (rate + attitude) against (δm, δc, δk).

    Same result as :func:`robstab_M`; ``plant_poles_check`` re-checks the destabilizing δ with
    :func:`fcsitl.models.di.di_closed_loop` around :func:`fcsitl.models.uncertain.perturbed_plant`.
    Robust performance of DI is not defined here (DI has no Wp/Wu performance channel).
    """
    from ..models.di import di_closed_loop
    from ..models.uncertain import perturbed_plant

    axis = resolve_axis(axis)
    M_full = di_uncertainty_loop(axis, K_di)
    # modes the perturbation channels neither excite nor see cannot be moved by any δ: drop them
    # (and report them) before the nominal-stability check
    M11 = ct.minreal(M_full, tol=1e-9, verbose=False)
    ev_full = np.linalg.eigvals(np.asarray(M_full.A, float)) if M_full.nstates else np.zeros(0)
    ev_min = list(np.linalg.eigvals(np.asarray(M11.A, float))) if M11.nstates else []
    hidden = []
    for e in ev_full:
        if ev_min:
            j = int(np.argmin(np.abs(np.asarray(ev_min) - e)))
            if abs(ev_min[j] - e) <= 1e-6 * max(1.0, abs(e)):
                ev_min.pop(j)
                continue
        hidden.append(complex(e))
    res = robstab_M(M11, omega, rtol=rtol)
    res["hidden_poles"] = [[float(e.real), float(e.imag)] for e in hidden]
    if any(e.real >= -1e-9 for e in hidden):
        res["note"] = (
            "the DI loop has pole(s) on the imaginary axis that no (δm, δc, δk) moves "
            f"(uncontrollable/unobservable from the perturbation channels): {res['hidden_poles']}"
        )
    d = np.asarray(res["worst_delta"])
    if np.any(d != 0):
        try:
            G = perturbed_plant(axis, [float(x) for x in d])
        except ValueError as e:
            res["plant_poles_check"] = {"note": f"not checked with perturbed_plant: {e}"}
        else:
            ev = np.linalg.eigvals(np.asarray(di_closed_loop(K_di, G).A, float))
            w = res["peak_frequency_rad_s"]
            j = int(np.argmin(np.abs(ev - 1j * w)))
            res["plant_poles_check"] = {
                "pole": [float(ev[j].real), float(ev[j].imag)],
                "relative_distance": float(abs(ev[j] - 1j * w) / max(w, 1.0)),
            }
    return res
