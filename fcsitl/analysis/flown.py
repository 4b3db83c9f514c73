"""A rate controller on the flown plant: continuous (Padé) and exactly sampled loops (pure).

Two linear models of the loop the SITL flies (servo, delays, hold: :mod:`fcsitl.models.flown`):

* :func:`continuous_loop`: the continuous controller around the flown plant with the Padé
  approximant of the delay (the design model of ``--plant flown``);
* :func:`sampled_response`: the *discrete* controller (a coefficient file's matrices) around the
  rate model × servo sampled exactly with a zero-order hold at the loop period, with the
  computation and transport delays exact (whole periods as shifts, the fraction of a period by
  the split of the held command over the period). This is the prediction of the SITL flight
  ``fcsitl analyze`` puts beside the as-flown one (no slew or deflection limit: linear).

Controllers: one input ``rate_error`` (``u = K (r − y)``) or two, ``[rate_cmd, rate]``
(``u = K1 r + K2 y``, the two-degree-of-freedom form).
"""

from __future__ import annotations

import control as ct
import numpy as np
import scipy.linalg as la

from ..models.flown import FlownSpec, actuator_ss, servo_ss
from ..models.uncertain import nominal_plant, perturbed_plant
from .loops import feedback_part, rate_loop_abcd, two_dof_loop_abcd

#: the controller input layouts of a rate loop
ERROR_INPUTS = ("rate_error",)
TWO_DOF_INPUTS = ("rate_cmd", "rate")


def loop_abcd(G, K):
    """The loop ``y = G u + d`` of a one- or two-input rate controller (:mod:`fcsitl.analysis.loops`):
    inputs ``[r, d]``, outputs ``[y, u]``; states G's then K's."""
    K = ct.ss(K)
    return two_dof_loop_abcd(G, K) if K.ninputs == 2 else rate_loop_abcd(G, K)


def continuous_loop(axis, spec: FlownSpec, K, delta=None) -> ct.StateSpace:
    """The continuous loop on the flown plant (Padé delay): inputs ``[r, d]``, outputs
    ``[y, u, deflection]``."""
    act = actuator_ss(spec)
    G = nominal_plant(axis) if delta is None else perturbed_plant(axis, delta)
    Gf = ct.ss(G * act)
    A, B, C, D = loop_abcd(Gf, K)
    # the deflection from a second copy of the actuator driven by u (exact; a few more states)
    Aa, Ba, Ca = (np.asarray(X, float) for X in (act.A, act.B, act.C))
    na = Aa.shape[0]
    N = A.shape[0]
    A2 = np.block([[A, np.zeros((N, na))], [Ba @ C[1:2], Aa]])
    B2 = np.vstack([B, Ba @ D[1:2]])
    C2 = np.vstack([np.hstack([C, np.zeros((2, na))]), np.hstack([np.zeros((1, N)), Ca])])
    D2 = np.vstack([D, np.zeros((1, 2))])
    return ct.ss(A2, B2, C2, D2, inputs=["r", "d"], outputs=["y", "u", "deflection"])


def _sampled_rate_servo(axis, spec: FlownSpec, dt: float, delta=None):
    """(Φ, Γ0, Γ1, c, cd): rate model × servo over one period with the input delayed by a fraction
    ``f`` of it: ``x+ = Φ x + Γ0 u_k + Γ1 u_{k−1}``; ``c`` the rate row, ``cd`` the deflection row."""
    G = nominal_plant(axis) if delta is None else perturbed_plant(axis, delta)
    S = servo_ss(spec)
    Ag, Bg, Cg = (np.asarray(X, float) for X in (ct.ss(G).A, ct.ss(G).B, ct.ss(G).C))
    As, Bs, Cs = (np.asarray(X, float) for X in (S.A, S.B, S.C))
    ng, ns = Ag.shape[0], As.shape[0]
    A = np.block([[Ag, Bg @ Cs], [np.zeros((ns, ng)), As]])
    B = np.vstack([np.zeros((ng, 1)), Bs])
    c = np.hstack([Cg[0], np.zeros(ns)])
    cd = np.hstack([np.zeros(ng), Cs[0]])
    whole, frac = divmod(spec.transport_delay_s / dt, 1.0)
    lam = frac * dt

    def integ(h):
        n = A.shape[0]
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n:] = A * h, B * h
        E = la.expm(M)
        return E[:n, :n], E[:n, n:]

    Phi, _ = integ(dt)
    Ph2, Gam0 = integ(dt - lam)  # the current command acts over the last dt − λ of the period
    _, G1 = integ(lam)
    Gam1 = Ph2 @ G1  # the previous command over the first λ
    return Phi, Gam0, Gam1, c, cd, int(whole) + int(round(spec.computation_delay_s / dt))


def sampled_response(
    Kd_abcd, input_names, axis, spec: FlownSpec, r: np.ndarray, d: np.ndarray | None = None, delta=None
) -> dict:
    """Simulate the discrete controller ``Kd_abcd = (A, B, C, D)`` (inputs ``input_names``) on the
    exactly sampled flown plant: per cycle ``k`` the measured rate ``y_k = x_k + d_k``, the command
    ``u_k`` from it, applied after the delays. Returns arrays ``y``, ``u``, ``deflection``."""
    A, B, C, D = (np.atleast_2d(np.asarray(X, float)) for X in Kd_abcd)
    dt = 1.0 / spec.loop_rate_hz
    Phi, G0, G1, c, cd, shift = _sampled_rate_servo(axis, spec, dt, delta)
    n = len(r)
    d = np.zeros(n) if d is None else np.asarray(d, float)
    nk = A.shape[0] if A.size else 0
    xk = np.zeros(nk)
    xp = np.zeros(Phi.shape[0])
    queue = [0.0] * shift  # the commands still in the computation/whole-period delay line
    prev = 0.0
    y, u, defl = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        yk = float(c @ xp) + d[k]
        sig = {"rate_error": r[k] - yk, "rate_cmd": r[k], "rate": yk}
        e = np.array([sig[nm] for nm in input_names])
        uk = float((C @ xk)[0] + (D @ e)[0]) if nk else float((D @ e)[0])
        if nk:
            xk = A @ xk + B @ e
        queue.append(uk)
        applied = queue.pop(0) if shift else uk
        y[k], u[k], defl[k] = yk, uk, float(cd @ xp)
        xp = Phi @ xp + G0[:, 0] * applied + G1[:, 0] * prev
        prev = applied
    return {"y": y, "u": u, "deflection": defl}


def sampled_plant(axis, spec: FlownSpec, dt: float, delta=None) -> ct.StateSpace:
    """The flown plant sampled exactly: command ``u_k`` → measured rate ``y_k`` (discrete, period
    ``dt``), delays exact; states the rate model's and the servo's, the previous applied command,
    the delay line."""
    Phi, G0, G1, c, _, shift = _sampled_rate_servo(axis, spec, dt, delta)
    n = Phi.shape[0]
    A = np.block([[Phi, G1], [np.zeros((1, n)), np.zeros((1, 1))]])
    B = np.vstack([G0, np.ones((1, 1))])
    P = ct.ss(A, B, np.hstack([c, [0.0]])[None, :], [[0.0]], dt)
    if shift:
        Zs = ct.ss(np.eye(shift, k=-1), np.eye(shift, 1), np.eye(1, shift, shift - 1), [[0.0]], dt)
        P = ct.ss(P * Zs)
    return P


def sampled_loop_radius(Kd, input_names, axis, spec: FlownSpec, delta=None) -> float:
    """Spectral radius of the discrete controller's feedback loop on the exactly sampled flown
    plant (< 1: stable). ``input_names`` is ``("rate_error",)`` or ``("rate_cmd", "rate")``."""
    Kd = ct.ss(Kd)
    Ky = Kd if tuple(input_names) == ERROR_INPUTS else feedback_part(Kd)
    P = sampled_plant(axis, spec, float(Kd.dt), delta)
    cl = ct.feedback(P * Ky, 1)
    return float(np.max(np.abs(cl.poles()))) if cl.nstates else 0.0


def analyze_flown(axis, spec: FlownSpec, K, wu=None, duration: float = 5.0) -> dict:
    """The continuous controller ``K`` (1 or 2 inputs) on the flown plant: unit-step and 0.1
    disturbance-step metrics, peak command and deflection, and the nominal-performance peak
    ‖[Wp S; Wu K_y S]‖∞ of its feedback part on the flown generalized plant."""
    from ..models.flown import flown_generalized_plant
    from ..models.generalized import IN_D, OUT_EP, OUT_EU, close_loop
    from .loops import is_stable
    from .metrics import disturbance_metrics, step_metrics
    from .nominal import DISTURBANCE

    K = ct.ss(K)
    Ky = feedback_part(K)
    cl = continuous_loop(axis, spec, K)
    t = np.linspace(0.0, duration, 4001)
    st = ct.forced_response(cl[:, 0], t, np.ones_like(t)).outputs
    ds = ct.forced_response(cl[:, 1], t, DISTURBANCE * np.ones_like(t)).outputs
    stable = is_stable(cl)
    M = close_loop(flown_generalized_plant(axis, spec, wu=wu), Ky)
    if is_stable(M):
        peak, w = ct.linfnorm(M[[OUT_EP, OUT_EU], [IN_D]])
        npk: dict = {"peak": float(peak), "peak_frequency_rad_s": float(w), "stable": True}
    else:
        npk = {"peak": float("inf"), "peak_frequency_rad_s": None, "stable": False}
    return {
        "kind": "rate",
        "plant": "flown",
        "flown": spec.as_dict(),
        "stable": stable,
        "np_peak": npk,
        "step": step_metrics(t, st[0]),
        "step_peak_actuator": float(np.max(np.abs(st[1]))),
        "step_peak_deflection": float(np.max(np.abs(st[2]))),
        "disturbance": {"size": DISTURBANCE, **disturbance_metrics(t, ds[0], DISTURBANCE)},
        "disturbance_peak_actuator": float(np.max(np.abs(ds[1]))),
        "curves": {"t": t, "step_y": st[0], "step_u": st[1], "step_deflection": st[2], "dist_y": ds[0]},
    }
