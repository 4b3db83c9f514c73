"""fcsitl.design.musyn.polish: the sampled RP objective (SampledRP), one round (polish_step), and
the shortcuts that must not change a number (the Y/Z solve, the reused spectrum, the objective's
gradient)."""

import control as ct
import numpy as np
import pytest
import slycot

from fcsitl.airframe import load_airframe
from fcsitl.analysis.mu import frequency_response
from fcsitl.design.musyn.lft import tf_coeffs
from fcsitl.design.musyn.polish import SampledRP, polish_step, rightmost_pole_gradient, rp_levels_and_gradient
from fcsitl.models.generalized import generalized_plant

W = np.geomspace(1e-2, 1e3, 40)


@pytest.fixture(scope="module")
def prob():
    P = generalized_plant(load_airframe().axis("pitch"))
    Pp = P[[3, 4, 5], [3, 4]]
    Ak, Bk, Ck, Dk, _ = slycot.sb10fd(Pp.nstates, 2, 3, 1, 1, 1.0, Pp.A, Pp.B, Pp.C, Pp.D)
    K = ct.ss(Ak, Bk, Ck, Dk)
    num0, den0 = tf_coeffs(K)
    return P, K, SampledRP(P, num0, den0, 1, 1, 3, W, (-1.0, 0.0, 1.0), 1e-6)


def test_sampled_level_is_the_perturbed_loops_performance_gain(prob):
    # σ̄ of F_u(F_l(P, K), diag(δ)/t) at one sample and frequency, closed with python-control objects
    P, K, rp = prob
    p, t = np.zeros(rp.npar), 1.3
    lv = rp.levels_at(p, t)  # (27 samples, 40 frequencies)
    assert lv.shape == (27, len(W))
    j, f = 5, 17
    M = P.lft(K, nu=1, ny=1)
    Mw = frequency_response(M, W[f : f + 1])[0]
    D = np.diag(rp.dl[j] / t)
    F = Mw[3:, 3:] + Mw[3:, :3] @ D @ np.linalg.solve(np.eye(3) - Mw[:3, :3] @ D, Mw[:3, 3:])
    assert lv[j, f] == pytest.approx(np.linalg.norm(F, 2), rel=1e-9)


def test_fixed_point_is_the_level_whose_sampled_gain_equals_it(prob):
    _, _, rp = prob
    p = np.zeros(rp.npar)
    t = rp.fixed_point(p, 1.0)
    assert np.isfinite(t) and rp.objective(p, t) == pytest.approx(t, rel=1e-8)
    assert rp.objective(p, 0.9 * t) > 0.9 * t  # below the root the sampled box is too big


def test_one_round_does_not_raise_the_level(prob):
    _, _, rp = prob
    p = np.zeros(rp.npar)
    t = rp.fixed_point(p, 1.0)
    pn, tn = polish_step(rp, p, t, 0.05)
    assert pn.shape == p.shape and (tn == np.inf or tn < t)


def test_the_shortcuts_give_the_same_numbers(prob):
    # the Jacobian with the kept pair constants equals the one computed from scratch, bit for bit;
    # the rightmost-pole gradient from the reused spectrum equals the one that recomputes it
    _, _, rp = prob
    p, t = np.full(rp.npar, 0.01), 1.2
    lv = rp.levels_at(p, t)
    pairs = np.argwhere(lv > 0.9 * lv.max())
    cache = rp.sliced(pairs[:, 1])
    x = np.r_[p, t]
    np.testing.assert_array_equal(
        rp.levels_jacobian(x, pairs, cache, rp.pair_constants(cache)), rp.levels_jacobian(x, pairs, cache)
    )
    rp.worst_pole(p, t)  # keeps the spectrum at x
    a = rightmost_pole_gradient(rp.sampled_matrices, x, rp.sample_rows, rp.spectrum)
    b = rightmost_pole_gradient(rp.sampled_matrices, x, rp.sample_rows)
    assert a is not None and b is not None
    np.testing.assert_array_equal(a, b)


def test_the_joint_solve_is_two_separate_solves(prob):
    # rp_levels_and_gradient solves for Y and Z in one LAPACK call: each column as alone
    _, _, rp = prob
    rng = np.random.default_rng(0)
    A = np.eye(3) - 0.3 * (rng.normal(size=(500, 3, 3)) + 1j * rng.normal(size=(500, 3, 3)))
    b1, b2 = (rng.normal(size=(500, 3, 1)) + 1j * rng.normal(size=(500, 3, 1)) for _ in range(2))
    both = np.linalg.solve(A, np.concatenate([b1, b2], axis=-1))
    np.testing.assert_array_equal(both[..., :1], np.linalg.solve(A, b1))
    np.testing.assert_array_equal(both[..., 1:], np.linalg.solve(A, b2))
    # and the levels of the gradient routine are the levels of the objective (to rounding)
    p, t = np.zeros(rp.npar), 1.2
    pairs = np.argwhere(np.ones((27, len(W)), bool))
    cache = rp.sliced(pairs[:, 1])
    args = (rp.num0, rp.den0, rp.inum, rp.iden, rp.dl[pairs[:, 0]])
    sig, _ = rp_levels_and_gradient(np.r_[p, t], *cache, *args)
    np.testing.assert_allclose(sig, rp.levels_at(p, t, pairs, cache).ravel(), rtol=1e-10)
