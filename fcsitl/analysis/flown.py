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

#: a closed-loop pole with a real part above −MARGINAL_1_S [1/s] counts as not stable (marginal)
MARGINAL_1_S = 1e-6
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


def flown_robust(axis, spec: FlownSpec, unc, K, wu=None, *, n_freq: int = 300, rtol: float = 1e-5) -> dict:
    """RS and RP µ of the feedback part of ``K`` on the flown plant with the servo-bandwidth (real)
    and delay (complex, weighted) blocks beside (δm, δc, δk) (:func:`fcsitl.models.flown.flown_uncertain_plant`).

    Upper bounds AB13MD with the peak refined; lower bounds by power iteration on the grid and at
    the peak (:func:`fcsitl.analysis.mu.mu_lower`, real polish), whose perturbation, divided by
    the lower bound, is the reported smallest destabilizing (RS) or performance-breaking (RP)
    ``worst`` perturbation: δm, δc, δk, δs (servo, real) and |Δd| with its phase (delay).
    """
    from ..models.flown import flown_uncertain_plant
    from ..models.generalized import close_loop
    from .loops import is_stable
    from .mu import Block, FrequencyResponder, mu_lower, power_lower_batch, upper_peak

    P = flown_uncertain_plant(axis, spec, unc, wu=wu)
    M = close_loop(P, feedback_part(K))
    if not is_stable(M):
        return {"stable": False, "blocks": ["dm", "dc", "dk", *unc.names]}
    n_unc = M.ninputs - 1
    rs_blocks = [Block("real")] * (3 + (1 if unc.servo_p else 0)) + ([Block("complex")] if unc.delay_max_s else [])
    rp_blocks = [*rs_blocks, Block("full", 1, 2)]
    omega = np.logspace(-2, 4, n_freq)
    out: dict = {"stable": True, "blocks": ["dm", "dc", "dk", *unc.names], "uncertainty": unc.as_dict()}
    for key, Msys, blocks in (
        ("rs", M[list(range(n_unc)), list(range(n_unc))], rs_blocks),
        ("rp", M, rp_blocks),
    ):
        resp = FrequencyResponder(Msys)
        up, w_up, curve = upper_peak(resp, omega, blocks, rtol=rtol)
        lo_grid, _ = power_lower_batch(resp(omega), blocks, n_starts=1)
        lo, D = mu_lower(resp.at(w_up), blocks, polish=True)
        k = int(np.argmax(lo_grid))
        lo_w = w_up
        if lo_grid[k] > lo:
            lo, lo_w, D = float(lo_grid[k]), float(omega[k]), None
        worst: list | None = None
        if D is not None and lo > 0:
            d = np.diag(np.asarray(D))[:n_unc] / lo
            worst = [float(np.real(x)) for x in d[: 3 + (1 if unc.servo_p else 0)]]
            if unc.delay_max_s:
                worst.append({"abs": float(abs(d[-1])), "phase_deg": float(np.degrees(np.angle(d[-1])))})
        out[key] = {
            "upper": float(up),
            "lower": float(lo),
            "peak_frequency_rad_s": float(w_up),
            "lower_frequency_rad_s": float(lo_w),
            "gap": float((up - lo) / up) if up > 0 else 0.0,
            "worst": worst,
        }
        out.setdefault("curves", {})[key] = {"omega": omega, "upper": curve}
    return out


def predict_flight(c, axis, spec: FlownSpec, scenario, curves: dict) -> dict:
    """The exactly sampled linear prediction of a scenario's flight of the coefficient file ``c``
    (rate mode; the setpoint of the flown ``curves``, the scenario's ``disturbance_step`` events;
    gusts, turbulence, noise and the limits are not in it), in the flight metrics' definitions:
    ``overshoot_pct`` of the axis's first step, ``peak_actuator`` (command), ``peak_deflection``
    over the flight and ``peak_deflection_step`` over the first step's window; the flown values
    of the two deflection peaks from ``curves`` beside them (``*_flown``)."""
    t = np.asarray(curves["t"], float)
    d = np.zeros_like(t)
    for e in scenario.events:
        if e.kind == "disturbance_step" and e.axis in (axis.name, "both"):
            d[t >= e.time_s - 1e-9] += e.amplitude
    p = sampled_response((c.A, c.B, c.C, c.D), c.input_names, axis, spec, np.asarray(curves["setpoint"], float), d)
    steps = sorted(
        (e for e in scenario.events if e.axis in (axis.name, "both") and e.kind in ("step", "doublet") and e.amplitude),
        key=lambda e: e.time_s,
    )
    out: dict = {
        "peak_actuator": float(np.max(np.abs(p["u"]))),
        "peak_deflection": float(np.max(np.abs(p["deflection"]))),
        "peak_deflection_flown": float(np.max(np.abs(curves["deflection"]))),
        "overshoot_pct": None,
        "peak_deflection_step": None,
        "peak_deflection_step_flown": None,
        "curves": {"t": t, "y": p["y"], "u": p["u"], "deflection": p["deflection"]},
    }
    if steps:
        s0 = steps[0]
        later = [e.time_s for e in scenario.events if e.axis in (axis.name, "both") and e.time_s > s0.time_s]
        w = (t >= s0.time_s - 1e-9) & (t < (min(later) if later else np.inf) - 1e-9)
        r0 = float(np.asarray(curves["setpoint"])[max(np.flatnonzero(w)[0] - 1, 0)]) if w.any() else 0.0
        amp = s0.amplitude
        out["overshoot_pct"] = float(100 * max(0.0, np.max(np.sign(amp) * (p["y"][w] - r0)) / abs(amp) - 1))
        out["peak_deflection_step"] = float(np.max(np.abs(p["deflection"][w])))
        out["peak_deflection_step_flown"] = float(np.max(np.abs(np.asarray(curves["deflection"])[w])))
    return out


def loop_frequency_responses(axis, spec: FlownSpec, K, omega=None) -> dict:
    """The loop ``L = G K_y`` on the design plant and ``G act K_y`` on the flown plant (Padé),
    with each loop's crossover [rad/s] and phase margin [deg] (first 0 dB crossing)."""
    omega = np.logspace(-1, 3.5, 800) if omega is None else np.asarray(omega, float)
    Ky = feedback_part(K)
    G = nominal_plant(axis)
    out: dict = {"omega": omega}
    for name, L in (("design", ct.ss(G * Ky)), ("flown", ct.ss(G * actuator_ss(spec) * Ky))):
        h = np.asarray(L(1j * omega)).reshape(-1)
        mag = np.abs(h)
        ph = np.unwrap(np.angle(h))
        k = np.flatnonzero((mag[:-1] >= 1) & (mag[1:] < 1))
        wc = pm = None
        if k.size:
            i = int(k[0])
            f = np.log(mag[i]) / (np.log(mag[i]) - np.log(mag[i + 1]))
            wc = float(np.exp(np.log(omega[i]) + f * (np.log(omega[i + 1]) - np.log(omega[i]))))
            phc = ph[i] + f * (ph[i + 1] - ph[i])
            pm = float(np.degrees((phc + np.pi) % (2 * np.pi)))
        out[name] = {"mag": mag, "phase_deg": np.degrees(ph), "crossover_rad_s": wc, "phase_margin_deg": pm}
    return out


def di_flown_robust(axis, spec: FlownSpec, unc, K, *, n_freq: int = 300, rtol: float = 1e-5) -> dict:
    """RS µ of a DI controller's loop (inputs ``[attitude_cmd, attitude, rate]``) on the flown plant
    with the servo-bandwidth and delay blocks beside (δm, δc, δk) (the DI loop has no performance
    weight: robust stability only, as for the thesis's DI)."""
    from ..models.flown import flown_uncertain_plant
    from .mu import Block, FrequencyResponder, mu_lower, power_lower_batch, upper_peak

    P = flown_uncertain_plant(axis, spec, unc)
    n_unc = P.ninputs - 2
    # P's y = −(x + d): the rate the DI measures is −y (d = 0); the attitude integrates it
    Pp = ct.ss(
        P.A,
        P.B[:, list(range(n_unc)) + [n_unc + 1]],
        P.C[list(range(n_unc)) + [n_unc + 2], :],
        P.D[np.ix_(list(range(n_unc)) + [n_unc + 2], list(range(n_unc)) + [n_unc + 1])],
    )
    pin = [f"w{i}" for i in range(n_unc)]
    pout = [f"z{i}" for i in range(n_unc)]
    Pp = ct.ss(Pp.A, Pp.B, Pp.C, Pp.D, inputs=[*pin, "u"], outputs=[*pout, "ym"], name="P")
    neg = ct.ss([], [], [], [[-1.0]], inputs=["ym"], outputs=["rate"], name="neg")
    integ = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], inputs=["rate"], outputs=["att"], name="att")
    Kc = ct.ss(K)
    Kn = ct.ss(Kc.A, Kc.B, Kc.C, Kc.D, inputs=["att_cmd", "att", "rate"], outputs=["u"], name="K")
    zero = ct.ss([], [], [], [[0.0]], inputs=["none"], outputs=["att_cmd"], name="zero")
    M = ct.interconnect([Pp, neg, integ, Kn, zero], inplist=pin, outlist=pout, check_unused=False)
    rightmost = float(np.max(np.linalg.eigvals(np.asarray(M.A, float)).real)) if M.nstates else -np.inf
    if rightmost > -MARGINAL_1_S:  # the thesis's DI: its pole at s = 0, in rounding either side of 0
        return {"stable": False, "rightmost_pole_1_s": rightmost, "blocks": ["dm", "dc", "dk", *unc.names]}
    blocks = [Block("real")] * (3 + (1 if unc.servo_p else 0)) + ([Block("complex")] if unc.delay_max_s else [])
    omega = np.logspace(-2, 4, n_freq)
    resp = FrequencyResponder(M)
    up, w_up, curve = upper_peak(resp, omega, blocks, rtol=rtol)
    lo_grid, _ = power_lower_batch(resp(omega), blocks, n_starts=1)
    lo, _ = mu_lower(resp.at(w_up), blocks, polish=True)
    lo = max(float(lo), float(np.max(lo_grid)))
    return {
        "stable": True,
        "blocks": ["dm", "dc", "dk", *unc.names],
        "uncertainty": unc.as_dict(),
        "rs": {
            "upper": float(up),
            "lower": lo,
            "peak_frequency_rad_s": float(w_up),
            "gap": float((up - lo) / up) if up > 0 else 0.0,
        },
        "curves": {"rs": {"omega": omega, "upper": curve}},
    }
