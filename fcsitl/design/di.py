"""Linear dynamic inversion (thesis chapter 2) as one LTI controller.

Blocks, per axis (rate ``x`` = q or p, attitude ``a`` = θ or φ):

* outer attitude loop / command inverter: ``x_in = Ka (a_cmd − a)`` [rad/s]. The thesis writes
  the command inverter as a derivative of the attitude command; a pure derivative is not proper,
  so, as in its Figure 2, the attitude *error* is turned into a rate command by a gain ``Ka``
  (airframe ``di.attitude_gain_1_s``), chosen for the thesis's 0.2 s settling and ≤ 5 % overshoot.
* desired dynamics (2.3-3): ``ẍ_des + 2 ζd wd ẋ_des + wd² x_des = wd² x_in``.
* inversion (2.4-4): ``δ = (ẍ_des + 2 ζ w ẋ_des + w² x_meas) / (g w²)`` with the airframe's
  w, ζ and DC gain g.

With the nominal plant the rate follows ``x_des`` exactly (the inversion cancels the plant);
the attitude loop is then ``Ka wd² / (s (s² + 2 ζd wd s + wd²) + Ka wd²)``.

The controller's inputs are ``[attitude_cmd, attitude, rate]`` and its output the cyclic. The
loop it closes around a plant (for analysis, and for any DI controller, e.g. one read from a
coefficient file) is :func:`fcsitl.models.di.di_closed_loop`.
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..airframe import Axis
from ..models.di import DI_INPUTS

__all__ = ["DEFAULT_ESTIMATOR_TIME_CONSTANT_S", "DI_INPUTS", "di_controller", "thesis_di", "with_disturbance_estimator"]

#: time constant of the disturbance estimator's low-pass [s] (docs/design.md, "DI that rejects disturbances")
DEFAULT_ESTIMATOR_TIME_CONSTANT_S = 0.05
#: decay rate the estimator gives the inversion's conserved quantity [1/s]
DEFAULT_CONSERVED_GAIN_1_S = 20.0


def di_controller(
    axis: Axis, *, estimator: ct.StateSpace | None = None, tau_s: float = DEFAULT_ESTIMATOR_TIME_CONSTANT_S
) -> ct.StateSpace:
    """The DI controller of one axis: the thesis's 2-state, 3-input, 1-output system, or, with
    ``estimator`` (the actuator model command → deflection, e.g.
    :func:`fcsitl.models.flown.actuator_ss`, or a static 1), that controller with the output
    disturbance estimator of :func:`with_disturbance_estimator` (integral action).
    """
    K = thesis_di(axis)
    return K if estimator is None else with_disturbance_estimator(axis, K, estimator, tau_s)


def with_disturbance_estimator(
    axis: Axis, K0: ct.StateSpace, actuator, tau_s: float, kz_1_s: float = DEFAULT_CONSERVED_GAIN_1_S
) -> ct.StateSpace:
    """DI with an output-disturbance estimator and feedback of the inversion's conserved quantity.

    A model of the plant (the nominal rate dynamics behind the actuator model ``act``, driven by
    the command) runs in the controller. Two terms are added to the inversion:

    * ``− d̂ / g`` with ``d̂ = F (rate_meas − x_model)``, ``F = 1 / (τ s + 1)``: a constant output
      disturbance or gyro bias is estimated (``d̂ → d``) and no longer fed into the inversion;
    * ``− kz ẑ / (g w²)`` with ``ẑ = (ẋ_model − ẋ_des) + 2 ζ w (x_model − x_des)``: the quantity the
      thesis's inversion leaves uncontrolled (its closed-loop pole at s = 0, docs/design.md) now
      obeys ``z' = −kz z + w² (d − d̂)``: it decays instead of integrating.

    The attitude loop (gain Ka) then brings the measured rate back. States: K0's (x_des,
    ẋ_des), the model's (rate model [x, ẋ], then the actuator's), the filter's.
    """
    if not tau_s > 0 or not kz_1_s > 0:
        raise ValueError(f"the estimator time constant and kz must be > 0, got {tau_s} s, {kz_1_s} 1/s")
    from ..models.rate_dynamics import perturbed_matrices

    act = ct.ss(actuator)
    Ag, Bg, Cg, _ = perturbed_matrices(axis, np.zeros(3))  # states [x, ẋ]
    Aa, Ba, Ca, Da = (np.atleast_2d(np.asarray(X, float)) for X in (act.A, act.B, act.C, act.D))
    na = act.nstates
    Aa, Ba, Ca = Aa.reshape(na, na), Ba.reshape(na, 1), Ca.reshape(1, na)
    Am = np.block([[Ag, Bg @ Ca], [np.zeros((na, 2)), Aa]])
    Bm = np.vstack([Bg @ Da, Ba])
    A0, B0, C0, D0 = (np.asarray(X, float) for X in (K0.A, K0.B, K0.C, K0.D))
    nm = Am.shape[0]
    g, w, z = axis.dc_gain, axis.wn, axis.zeta
    n = 2 + nm + 1
    k, m, f = slice(0, 2), slice(2, 2 + nm), 2 + nm
    C = np.zeros((1, n))
    C[0, k] = C0[0]
    C[0, f] = -1.0 / g
    c_z = kz_1_s / (g * w**2)  # δ −= c_z ẑ
    C[0, 0] += c_z * 2 * z * w
    C[0, 1] += c_z
    C[0, 2] -= c_z * 2 * z * w  # x_model
    C[0, 3] -= c_z  # ẋ_model
    A = np.zeros((n, n))
    B = np.zeros((n, 3))
    A[k, k] = A0
    B[k] = B0
    A[m] = Bm @ C  # the model driven by δ
    A[m, m] += Am
    B[m] = Bm @ D0
    A[f, 2] = -1.0 / tau_s  # τ xf' = −xf + (rate − x_model)
    A[f, f] = -1.0 / tau_s
    B[f, 2] = 1.0 / tau_s
    return ct.ss(A, B, C, D0.copy(), inputs=list(DI_INPUTS), outputs=["delta"], name=f"DI_{axis.name}_estimator")


def thesis_di(axis: Axis) -> ct.StateSpace:
    """The thesis's DI controller of one axis as a 2-state, 3-input, 1-output system."""
    wd, zd, Ka = axis.di_wn, axis.di_zeta, axis.di_attitude_gain
    w, z, g = axis.wn, axis.zeta, axis.dc_gain
    A = np.array([[0.0, 1.0], [-(wd**2), -2 * zd * wd]])
    B = np.array([[0.0, 0.0, 0.0], [wd**2 * Ka, -(wd**2) * Ka, 0.0]])
    inv = 1.0 / (g * w**2)
    # δ = (ẍ_des + 2 ζ w ẋ_des)/(g w²) + x/g, with ẍ_des = wd² (x_in − x_des) − 2 ζd wd ẋ_des
    C = inv * np.array([[-(wd**2), -2 * zd * wd + 2 * z * w]])
    D = np.array([[inv * wd**2 * Ka, -inv * wd**2 * Ka, 1.0 / g]])
    return ct.ss(
        A, B, C, D, inputs=list(DI_INPUTS), outputs=["delta"], states=["x_des", "xdot_des"], name=f"DI_{axis.name}"
    )
