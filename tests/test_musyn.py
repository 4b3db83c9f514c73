"""µ-synthesis by D-K iteration: K step, D fits, scaled plant, and the roll axis end to end."""

import control as ct
import numpy as np
import pytest

from fcsitl.airframe import load_airframe
from fcsitl.analysis.mu import RP_BLOCKS, frequency_response
from fcsitl.analysis.robust import robust_analysis
from fcsitl.design.musyn import dk_iteration, fit_dscale, format_iterations, hinf_kstep, scaled_plant
from fcsitl.errors import DesignError, FcsitlError
from fcsitl.models.generalized import generalized_plant

AF = load_airframe()
W = np.logspace(-3, 3, 120)


def test_fit_dscale_recovers_stable_minimum_phase_magnitude():
    true = ct.tf([1.0, 3.0, 20.0], [1.0, 8.0, 10.0]) * ct.tf([1.0, 50.0], [1.0, 5.0])
    d = np.abs(frequency_response(ct.ss(true), W)[:, 0, 0])
    D = fit_dscale(W, d, 3)
    f = np.abs(frequency_response(D, W)[:, 0, 0])
    assert np.max(np.abs(np.log(f / d))) < 1e-3
    assert np.all(np.linalg.eigvals(D.A).real < 0)  # stable
    assert np.all(np.real(ct.ss2tf(D).zeros()) < 0)  # minimum phase
    D0 = fit_dscale(W, np.full(W.size, 2.5), 0)
    assert D0.nstates == 0 and float(np.asarray(D0.D)[0, 0]) == pytest.approx(2.5)
    with pytest.raises(DesignError):
        fit_dscale(W, -d, 2)


def test_scaled_plant_is_D_P_Dinv():
    P = generalized_plant(AF.axis("pitch"))
    Ds = [
        ct.ss(ct.tf([1.0, 2.0], [1.0, 20.0])),
        ct.ss([], [], [], [[3.0]]),
        ct.ss(ct.tf([2.0, 1.0], [1.0, 4.0])),
        ct.ss([], [], [], [[1.0]]),
    ]
    Ps = scaled_plant(P, Ds, RP_BLOCKS)
    w = np.array([0.1, 3.0, 40.0])
    Pf = frequency_response(P, w)
    Psf = frequency_response(Ps, w)
    for k, wk in enumerate(w):
        dv = np.array([complex(ct.evalfr(D, 1j * wk)) if D.nstates else complex(np.asarray(D.D)[0, 0]) for D in Ds])
        left = np.r_[dv[:3], 1.0, 1.0, 1.0]
        right = np.r_[1 / dv[:3], 1.0, 1.0]
        np.testing.assert_allclose(Psf[k], left[:, None] * Pf[k] * right[None, :], rtol=1e-9, atol=1e-12)


def test_hinf_kstep_pitch_first_iteration_matches_thesis():
    # thesis Table 7 iteration 1 (D = I): γ achieved 61.819; tolerance 1 %
    P = generalized_plant(AF.axis("pitch"))
    K, g = hinf_kstep(P)
    assert g == pytest.approx(61.819, rel=0.01)
    cl = P.lft(K)
    assert np.max(np.linalg.eigvals(cl.A).real) < 0
    assert float(ct.linfnorm(cl)[0]) == pytest.approx(g, rel=1e-6)


def test_bad_arguments():
    P = generalized_plant(AF.axis("roll"))
    with pytest.raises(FcsitlError, match="mode"):
        dk_iteration(P, mode="real")
    with pytest.raises(FcsitlError, match="max_iter"):
        dk_iteration(P, max_iter=0)


@pytest.fixture(scope="module")
def roll_dk():
    lines = []
    P = generalized_plant(AF.axis("roll"))
    K, info = dk_iteration(P, progress=lines.append)
    return K, info, lines


@pytest.mark.slow
def test_roll_dk_reaches_robust_performance(roll_dk):
    # thesis Table 8: peak µ 0.966 after 4 iterations (complex µ, gridded); our target: RP µ < 1
    # with the refined mixed µ of robust_analysis (real δm, δc, δk)
    K, info, _ = roll_dk
    r = robust_analysis("roll", K)
    assert r["rp"]["upper"] < 1.0
    assert r["rp"]["lower"] <= r["rp"]["upper"]
    assert r["np_peak"]["peak"] < 1.0
    # thesis RS of the µ controller 0.2503; ours (exact) is pinned loosely: the D-K path is not
    # the thesis's (different K steps and fits), documented in docs/mu.md
    assert 0.2 < r["rs"]["upper"] < 0.45


@pytest.mark.slow
def test_roll_dk_info_and_progress(roll_dk):
    K, info, lines = roll_dk
    it = info["iterations"]
    assert info["mode"] == "complex"
    assert len(lines) == len(it) and all("peak mu" in s and "complex" in s for s in lines)
    for row in it:
        assert set(row) >= {"iteration", "controller_order", "dscale_order", "gamma", "peak_mu"}
        # K step γ bounds the complex µ of the loop (the D-scaled norm is an upper bound)
        assert row["peak_mu"] <= row["gamma"] * (1 + 1e-3)
        assert row["peak_mu_mixed"] <= row["peak_mu"] * (1 + 1e-6)
    best = it[info["best_iteration"] - 1]
    assert best["peak_mu"] == min(r["peak_mu"] for r in it)
    assert K.nstates == best["controller_order"]
    assert it[0]["dscale_order"] == 0 and it[0]["controller_order"] == 4
    table = format_iterations(it, info["mode"])
    assert "Peak mu-Value" in table and "treated as complex" in table


def test_initial_controller_is_analyzed_first():
    import slycot

    P = generalized_plant(AF.axis("pitch"))
    Pp = P[[3, 4, 5], [3, 4]]
    Ak, Bk, Ck, Dk, _ = slycot.sb10fd(Pp.nstates, 2, 3, 1, 1, 1.0, Pp.A, Pp.B, Pp.C, Pp.D)
    K0 = ct.ss(Ak, Bk, Ck, Dk)
    K, info = dk_iteration(P, initial_controller=K0, max_iter=1)
    it1 = info["iterations"][0]
    assert it1["controller_order"] == 4
    assert it1["gamma"] == pytest.approx(float(ct.linfnorm(P.lft(K0))[0]), rel=1e-9)
    # the H∞ mixed-sensitivity controller's complex RP µ (all δ complex) is above its mixed µ 1.5617
    assert it1["peak_mu"] >= it1["peak_mu_mixed"] >= 1.5
    np.testing.assert_allclose(frequency_response(K, W), frequency_response(K0, W))
    with pytest.raises(Exception, match="stabilize"):
        dk_iteration(P, initial_controller=-K0, max_iter=1)


def test_iteration_rows_mixed_peak_is_the_full_sweeps_maximum():
    # the iteration rows' mixed-µ peak stops its sweep early (frequencies in decreasing order of
    # the complex bound, until the complex bound is below the mixed maximum found): it must be the
    # maximum of the full AB13MD sweep, on a D-K iterate (iteration 1's loop, and a D-scaled one)
    from fcsitl.analysis.mu import complexified, mu_upper, parse_blocks
    from fcsitl.design.musyn import mu_grid
    from fcsitl.design.musyn.mugrid import mixed_grid_peak

    blocks = parse_blocks(RP_BLOCKS)
    P = generalized_plant(AF.axis("pitch"))
    K1, _ = hinf_kstep(P)
    one = ct.ss([], [], [], [[1.0]])
    Ds = [ct.ss(ct.tf([1.0, 2.0], [1.0, 20.0])), 3.0 * one, 0.5 * one, one]
    K2, _ = hinf_kstep(scaled_plant(P, Ds, RP_BLOCKS))
    for K in (K1, K2):
        Mf = frequency_response(P.lft(K), W)
        up_c, _ = mu_grid(Mf, complexified(blocks))
        full = max(mu_upper(Mf[k], blocks).value for k in range(len(W)))
        assert mixed_grid_peak(Mf, up_c, blocks) == full


@pytest.mark.slow
def test_lowest_gamma_first_chooses_the_in_order_candidate():
    # the D step's candidates: all K steps first, then the µ steps in increasing order of γ; it
    # must choose what trying them in rule order chooses (the same orders, the same iterate bit
    # for bit, the same count), on the first two D steps of pitch
    from fcsitl.analysis.mu import complexified, parse_blocks
    from fcsitl.design.musyn import DKGrid, DKOptions, analysis_step, d_step, k_step
    from fcsitl.design.musyn.dk import choose_in_order, choose_lowest_gamma_first

    blocks = parse_blocks(RP_BLOCKS)
    dblocks = complexified(blocks)
    P = generalized_plant(AF.axis("pitch"))
    opts = DKOptions()
    grid = DKGrid.around(W)
    one = ct.ss([], [], [], [[1.0]])

    def next_state(Ds, K=None, beat=None):
        K, gam = k_step(P, Ds, blocks, 1, 1, opts.gamma_rel, K)
        return analysis_step(P, K, gam, 1, 1, grid, dblocks, beat)

    state = next_state([one] * len(blocks))
    for _ in range(2):
        fitted = [d_step(state, grid, blocks, opts, rule) for rule in (None, 1, 2, 3, 4)]
        fitted = [fs for fs in fitted if fs is not None]
        a, na = choose_in_order(fitted, next_state)
        b, nb = choose_lowest_gamma_first(fitted, P, blocks, 1, 1, opts, grid, dblocks)
        assert na == nb == len({tuple(fs[1]) for fs in fitted})
        assert a[1] == b[1]
        for name in ("up", "dd", "Mf", "Mx"):
            np.testing.assert_array_equal(getattr(a[2], name), getattr(b[2], name))
        assert a[2].peak == b[2].peak and a[2].gamma == b[2].gamma
        state = a[2]


def test_batched_fit_jacobian_is_scipys_two_point_jacobian():
    # fit_dscale passes least_squares its own Jacobian: scipy's '2-point' steps and bound
    # handling with the perturbed points evaluated at once; it must be the same numbers (so the
    # D-K path does not change), also with parameters on their bounds
    from scipy.optimize._numdiff import approx_derivative

    from fcsitl.design.musyn.dscale import logmag_params
    from fcsitl.design.musyn.numdiff import fd_jacobian

    rng = np.random.default_rng(7)
    w = np.logspace(-3, 3, 120)
    lw = np.log(w)
    for n in (1, 2, 3, 4):
        npar = 1 + (2 if n % 2 else 0) + 4 * (n // 2)
        lb, ub = np.full(npar, -np.inf), np.full(npar, np.inf)
        k = 1
        if n % 2:
            lb[1:3], ub[1:3] = lw[0], lw[-1]
            k = 3
        for _ in range(n // 2):
            lb[k : k + 4] = [lw[0], np.log(0.05), lw[0], np.log(0.05)]
            ub[k : k + 4] = [lw[-1], np.log(20.0), lw[-1], np.log(20.0)]
            k += 4
        ld, sw = rng.normal(size=w.size), rng.uniform(0.1, 1.0, w.size)

        def f(p, n=n, ld=ld, sw=sw):
            return sw * (logmag_params(p, w, n) - ld)

        for trial in range(40):
            lo = np.where(np.isfinite(lb), lb, -2.0)
            hi = np.where(np.isfinite(ub), ub, 2.0)
            p = rng.uniform(lo, hi)
            if trial % 4 == 0:
                j = int(rng.integers(1, npar))
                p[j] = ub[j] if trial % 8 == 0 else lb[j]
            np.testing.assert_array_equal(logmag_params(p[None, :], w, n)[0], logmag_params(p, w, n))
            J = fd_jacobian(lambda X, n=n, ld=ld, sw=sw: sw * (logmag_params(X, w, n) - ld), p, f(p), lb, ub)
            np.testing.assert_array_equal(J, approx_derivative(f, p, method="2-point", f0=f(p), bounds=(lb, ub)))


def test_slsqp_jacobian_is_scipys_constraint_jacobian():
    # the polish hands SLSQP its stability constraint's Jacobian computed in one batched call; it
    # must be the numbers SLSQP's own differences give (approx_derivative, absolute step √ε, the
    # variables' bounds), also on a bound and for one or several constraint values
    from scipy.optimize._numdiff import approx_derivative

    from fcsitl.design.musyn.numdiff import SLSQP_EPS, slsqp_jacobian

    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 4))

    def f(x):
        return np.tanh(A @ x) + x[0] ** 3

    for trial in range(20):
        x = rng.normal(size=4)
        bounds = [(xi - 0.1, xi + 0.1) for xi in x]
        if trial % 2:
            x[1] = bounds[1][1]  # on the upper bound: the step is flipped
        lb, ub = np.array(bounds).T
        want = approx_derivative(f, x, method="2-point", abs_step=SLSQP_EPS, bounds=(lb, ub))
        np.testing.assert_array_equal(slsqp_jacobian(lambda X: np.array([f(r) for r in X]), x, bounds), want)
        want1 = approx_derivative(lambda x: f(x)[:1], x, method="2-point", abs_step=SLSQP_EPS, bounds=(lb, ub))
        got1 = slsqp_jacobian(lambda X: np.array([f(r)[:1] for r in X]), x, bounds)
        assert got1.shape == want1.shape == (4,)
        np.testing.assert_array_equal(got1, want1)


def test_polish_gradient_is_the_derivative_of_the_sampled_level():
    # the polish's closed-form gradient of σ̄(F_u(F_l(P, K), δ/t)) against central differences
    # (step 1e-6): they agree to 1e-5 of each column's scale (measured ≤ 2e-6, the differences' error)
    import itertools

    from fcsitl.design.musyn.lft import tf_coeffs
    from fcsitl.design.musyn.polish import rp_levels_and_gradient

    P = generalized_plant(AF.axis("pitch"))
    K = ct.ss(ct.tf([40.0, 900.0, 300.0, 2.0], [1.0, 60.0, 700.0, 30.0, 0.05]))
    num0, den0 = tf_coeffs(K)
    inum, iden = np.flatnonzero(num0), np.flatnonzero(den0[1:]) + 1
    w = np.geomspace(1e-4, 1e4, 200)
    Pf = frequency_response(P, w)
    rng = np.random.default_rng(1)
    dl = np.array(list(itertools.product([-1.0, 0.0, 1.0], repeat=3)))
    pairs = np.c_[rng.integers(0, 27, 200), rng.integers(0, 200, 200)]
    f = pairs[:, 1]
    args = (
        1j * w[f],
        Pf[f, :5, :4],
        Pf[f, :5, 4:],
        Pf[f, 5:, :4],
        Pf[f, 5, 4],
        num0,
        den0,
        inum,
        iden,
        dl[pairs[:, 0]],
    )
    x = np.r_[rng.normal(0, 0.05, len(inum) + len(iden)), 1.3]
    sig, J = rp_levels_and_gradient(x, *args)
    assert J.shape == (200, len(x)) and np.all(sig > 0)
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = 1e-6
        fd = (rp_levels_and_gradient(x + e, *args)[0] - rp_levels_and_gradient(x - e, *args)[0]) / 2e-6
        assert np.max(np.abs(J[:, i] - fd)) <= 1e-5 * np.max(np.abs(fd))


def test_rightmost_pole_gradient_is_the_derivative_of_the_stability_constraint():
    """The polish's stability constraint (rightmost closed-loop pole over the sampled δ) has its
    gradient from one eigenvector pair; against central differences of the constraint itself
    (step 1e-6) on random affine matrix families A_j(x) = A0_j + Σ x_i A_ij (a real rightmost
    pole and a complex pair): they agree to 1e-5 of the gradient's scale. A defective rightmost
    eigenvalue (a Jordan block: no derivative) gives None, and the caller differences instead."""
    from fcsitl.design.musyn import rightmost_pole_gradient

    rng = np.random.default_rng(4)
    for n, k, m in ((5, 3, 4), (8, 27, 7)):
        A0 = rng.normal(size=(k, n, n)) - 3 * np.eye(n)
        Ai = rng.normal(size=(m, k, n, n))

        def mats(x, samples, A0=A0, Ai=Ai):
            idx = slice(None) if samples is None else samples
            return A0[idx] + np.einsum("i,ijab->jab", x, Ai[:, idx])

        def worst(x, mats=mats):
            return np.linalg.eigvals(mats(x, None)).real.max()

        x = rng.normal(0, 0.1, m)
        g = rightmost_pole_gradient(mats, x)
        fd = np.array([(worst(x + e) - worst(x - e)) / 2e-6 for e in 1e-6 * np.eye(m)])
        np.testing.assert_allclose(g, fd, atol=1e-5 * np.max(np.abs(fd)))
        # the batched perturbations (one call for every perturbed point) give the same numbers
        rows = lambda X, j, mats=mats: np.stack([mats(r, [j])[0] for r in X])  # noqa: E731
        np.testing.assert_array_equal(rightmost_pole_gradient(mats, x, rows), g)
    jordan = np.array([[[-1.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -5.0]]])
    assert rightmost_pole_gradient(lambda x, s: jordan + x[0] * np.eye(3), np.zeros(1)) is None


def test_analysis_step_rejects_a_worse_candidate_without_changing_a_kept_one():
    # with `beat`, the µ step stops at the first frequency whose bound reaches beat's peak (that
    # candidate could not be kept); a candidate it keeps is the full sweep, number for number
    from fcsitl.analysis.mu import complexified
    from fcsitl.design.musyn import DKGrid, analysis_step

    P = generalized_plant(AF.axis("pitch"))
    K, g = hinf_kstep(P)
    grid = DKGrid.around(W)
    cb = complexified(RP_BLOCKS)
    full = analysis_step(P, K, g, 1, 1, grid, cb)
    assert full is not None
    higher = type(full)(K, g, full.Mf, full.Mx, full.up * 1.5, full.dd, full.peak * 1.5)
    kept = analysis_step(P, K, g, 1, 1, grid, cb, beat=higher)
    assert kept is not None
    np.testing.assert_array_equal(kept.up, full.up)
    np.testing.assert_array_equal(kept.dd, full.dd)
    assert kept.peak == full.peak
    assert analysis_step(P, K, g, 1, 1, grid, cb, beat=full) is None  # equal peak: not lower
