"""D-K iteration on the pitch axis: what D-K alone reaches (the thorough 8 iterations, ~1.012), and
the µ-K polish of the command's quick profile that takes the pitch loop below RP µ = 1 (docs/mu.md
§6, §8)."""

import control as ct
import numpy as np
import pytest

from fcsitl.airframe import load_airframe
from fcsitl.analysis.mu import RP_BLOCKS
from fcsitl.analysis.robust import robust_analysis
from fcsitl.design.musyn import canonical_realization, dk_iteration, lft_abcd, mu_k_polish
from fcsitl.errors import FcsitlError
from fcsitl.models.generalized import generalized_plant

P = generalized_plant(load_airframe().axis("pitch"))


@pytest.fixture(scope="module")
def pitch(mu_pitch_dk):
    K, info = mu_pitch_dk  # the command's quick profile, shared with test_export_c (conftest)
    return K, info, robust_analysis("pitch", info["dk_controller"]), robust_analysis("pitch", K)


@pytest.fixture(scope="module")
def pitch_dk_alone():
    """D-K alone with DKOptions's defaults (8 iterations with the order candidates: what
    ``--no-polish`` and the thorough profile's D-K run)."""
    K, info = dk_iteration(P)
    return K, info, robust_analysis("pitch", K)


@pytest.mark.slow
def test_pitch_first_iteration_matches_thesis(pitch):
    # thesis Table 7 iteration 1: γ 61.819, peak µ 12.638 (controller order 4); tolerance 1 %
    _, info, _, _ = pitch
    it1 = info["iterations"][0]
    assert it1["controller_order"] == 4
    assert it1["gamma"] == pytest.approx(61.819, rel=0.01)
    assert it1["peak_mu"] == pytest.approx(12.638, rel=0.01)


@pytest.mark.slow
def test_pitch_dk_value_we_reach(pitch_dk_alone):
    # D-K alone (complex-µ D step): measured 1.0120 refined mixed µ (1.0101 with
    # fit_random_starts=4, the default before; docs/mu.md §7; 1.0128 and 1.0163 on two AMD EPYC
    # machines on 2026-12-24: the path depends on the last bits of the linear algebra); the
    # complex µ curve is equalized at ~1.01 from 1e-3 to 1e3 rad/s while the real-δ µ has slack
    # at 4-40 rad/s (docs/mu.md §8)
    _, info, r = pitch_dk_alone
    assert "polish" not in info or not info["polish"]
    assert r["rp"]["upper"] == pytest.approx(1.0120, abs=0.005)
    assert r["rp"]["gap"] < 1e-4  # measured 1.4e-5 (the peak lower bound comes from a grid point 3e-3 rad/s)


@pytest.mark.slow
def test_pitch_dk_reaches_robust_performance(pitch):
    # the quick profile's µ-K polish from its D-K controller (iteration 3, RP µ ~1.26): measured RP
    # µ 0.9863 and 0.9891 at order 6 on two machines (thesis 0.975; the thorough profile 0.975-0.979),
    # upper = lower to ~1e-13 (the time is measured by tools/bench_mu.py)
    K, info, r_dk, r = pitch
    assert r["rp"]["upper"] < 1.0
    assert r["rp"]["gap"] < 1e-4
    assert r["rp"]["upper"] < r_dk["rp"]["upper"]
    assert r["np_peak"]["peak"] < 1.0 and r["rs"]["upper"] < 1.0
    pol = info["polish"]
    assert pol["accepted"] and K.nstates == pol["order"] == 6
    # the judge's refined mixed-µ peak is the same quantity robust_analysis reports
    assert pol["mixed_peak_after"] == pytest.approx(r["rp"]["upper"], rel=1e-3)
    assert pol["objective"] <= r["rp"]["upper"] * (1 + 1e-6)  # sampled δ give a lower bound


def test_closed_loop_and_canonical_form():
    num, den = np.array([2.0, 30.0, 100.0]), np.array([1.0, 40.0, 300.0, 10.0])
    K = ct.ss(*canonical_realization(num, den))
    w = np.array([0.1, 3.0, 50.0])
    np.testing.assert_allclose(
        ct.frequency_response(K, w).complex.ravel(), (np.polyval(num, 1j * w) / np.polyval(den, 1j * w)), rtol=1e-10
    )
    A, B, C, D = lft_abcd(
        tuple(np.asarray(X, float) for X in (P.A, P.B, P.C, P.D)),
        tuple(np.asarray(X, float) for X in (K.A, K.B, K.C, K.D)),
        1,
        1,
    )
    ref = P.lft(K)
    np.testing.assert_allclose(
        ct.frequency_response(ct.ss(A, B, C, D), w).complex,
        ct.frequency_response(ref, w).complex,
        rtol=1e-8,
        atol=1e-10,
    )


def test_polish_refuses_unsupported_structures():
    K = ct.ss(*canonical_realization(np.array([10.0]), np.array([1.0, 0.01])))
    with pytest.raises(FcsitlError, match="real scalars"):
        mu_k_polish(P, K, blocks=[[1, 0], [1, 0], [1, 0], [1, 2]])
    with pytest.raises(FcsitlError, match="SISO"):
        mu_k_polish(P, K, nmeas=2, blocks=RP_BLOCKS)
