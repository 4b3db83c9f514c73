"""D-K iteration on the pitch axis: what we reach, and the open gap to the thesis (docs/mu.md)."""

import pytest

from fcsitl.airframe import load_airframe
from fcsitl.analysis.robust import robust_analysis
from fcsitl.design.musyn import dk_iteration
from fcsitl.models.generalized import generalized_plant


@pytest.fixture(scope="module")
def pitch():
    P = generalized_plant(load_airframe().axis("pitch"))
    K, info = dk_iteration(P)
    return K, info, robust_analysis("pitch", K)


def test_pitch_first_iteration_matches_thesis(pitch):
    # thesis Table 7 iteration 1: γ 61.819, peak µ 12.638 (controller order 4); tolerance 1 %
    _, info, _ = pitch
    it1 = info["iterations"][0]
    assert it1["controller_order"] == 4
    assert it1["gamma"] == pytest.approx(61.819, rel=0.01)
    assert it1["peak_mu"] == pytest.approx(12.638, rel=0.01)


def test_pitch_dk_value_we_reach(pitch):
    # thesis: 0.975 (complex µ on dkit's grid). We reach 1.0101 refined mixed µ (docs/mu.md: the
    # µ curve is equalized at ~1.01 from 1e-3 to 1e3 rad/s over every setting we tried).
    _, _, r = pitch
    assert r["rp"]["upper"] == pytest.approx(1.0101, abs=0.005)
    assert r["rp"]["gap"] < 1e-4  # measured 1.9e-5 (the peak lower bound comes from a grid point 3e-3 rad/s)


@pytest.mark.xfail(strict=True, reason="open: pitch D-K stalls at RP µ ≈ 1.010 (thesis 0.975); see docs/mu.md")
def test_pitch_dk_reaches_robust_performance(pitch):
    _, _, r = pitch
    assert r["rp"]["upper"] < 1.0
