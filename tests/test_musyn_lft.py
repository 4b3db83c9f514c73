"""fcsitl.design.musyn.lft: the lower LFT, the L∞ norm and the SISO realization on matrices."""

import control as ct
import numpy as np
import pytest
import slycot

from fcsitl.airframe import load_airframe
from fcsitl.analysis.mu import frequency_response
from fcsitl.design.musyn.lft import canonical_realization, lft_abcd, linfnorm_abcd, tf_coeffs
from fcsitl.models.generalized import generalized_plant

W = np.logspace(-2, 3, 60)


def _abcd(sys):
    return tuple(np.asarray(X, float) for X in (sys.A, sys.B, sys.C, sys.D))


def _plant_and_controller():
    P = generalized_plant(load_airframe().axis("pitch"))
    Pp = P[[3, 4, 5], [3, 4]]
    Ak, Bk, Ck, Dk, _ = slycot.sb10fd(Pp.nstates, 2, 3, 1, 1, 1.0, Pp.A, Pp.B, Pp.C, Pp.D)
    return P, ct.ss(Ak, Bk, Ck, Dk)


def test_lft_abcd_is_python_controls_lower_lft():
    P, K = _plant_and_controller()
    mine = ct.ss(*lft_abcd(_abcd(P), _abcd(K), 1, 1))
    ref = P.lft(K, nu=1, ny=1)
    np.testing.assert_allclose(frequency_response(mine, W), frequency_response(ref, W), rtol=1e-9, atol=1e-12)


def test_lft_abcd_stacks_controllers_on_leading_axes():
    P, K = _plant_and_controller()
    K2 = ct.ss(K.A, K.B, 1.5 * K.C, 0.5 * K.D)
    stacked = tuple(np.stack([a, b]) for a, b in zip(_abcd(K), _abcd(K2), strict=True))
    both = lft_abcd(_abcd(P), stacked, 1, 1)
    for i, k in enumerate((K, K2)):
        one = lft_abcd(_abcd(P), _abcd(k), 1, 1)
        for X, Y in zip(both, one, strict=True):
            np.testing.assert_allclose(X[i] if X.ndim == 3 else X, Y, rtol=1e-13, atol=1e-13)


def test_linfnorm_abcd_is_ab13dd_as_python_control_calls_it():
    P, K = _plant_and_controller()
    cl = P.lft(K, nu=1, ny=1)
    assert linfnorm_abcd(*_abcd(cl)) == pytest.approx(float(ct.linfnorm(cl)[0]), rel=1e-9)
    assert linfnorm_abcd(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), np.array([[3.0, 4.0]])) == 5.0


def test_canonical_realization_and_tf_coeffs_round_trip():
    num, den = np.array([2.0, 3.0, 5.0]), np.array([1.0, 4.0, 6.0, 8.0])
    A, B, C, D = canonical_realization(num, den)
    assert A.shape == (3, 3) and np.all(A[0] == -den[1:]) and B[0, 0] == 1.0
    n2, d2 = tf_coeffs(ct.ss(A, B, C, D))
    np.testing.assert_allclose(d2, den, rtol=1e-12)
    np.testing.assert_allclose(n2, num, rtol=1e-12)
    # biproper: the direct term is the leading numerator coefficient
    A, B, C, D = canonical_realization(np.array([2.0, 1.0]), np.array([1.0, 4.0]))
    assert D[0, 0] == 2.0 and C[0, 0] == 1.0 - 2.0 * 4.0
