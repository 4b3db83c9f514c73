"""Dynamic inversion against the thesis (chapter 2)."""

import numpy as np
import pytest

from fcsitl.airframe import load_airframe
from fcsitl.analysis.nominal import analyze_di
from fcsitl.design.di import di_controller


@pytest.fixture(scope="module")
def af():
    return load_airframe()


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_settling_and_overshoot(af, axis):
    r = analyze_di(af.axis(axis))
    # thesis figs 4/6: settling 0.2 s and a small overshoot of 5 % -> ours must not exceed them
    assert r["step"]["settling_time_s"] <= 0.2
    assert r["step"]["overshoot_pct"] <= 5.0
    # and the rate follows the desired rate exactly (figs 5/7: "difference not visible")
    assert r["nominal"]["rate_tracking_error_max"] < 1e-9


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_degradation_with_uncertainty(af, axis):
    r = analyze_di(af.axis(axis))
    p = r["perturbed"]
    # thesis figs 8/9: 10 % on w and 5 % on zeta degrade the response
    assert (p["wn_pct"], p["zeta_pct"]) == (10.0, 5.0)
    assert p["attitude"]["overshoot_pct"] > r["step"]["overshoot_pct"] + 1.0
    assert p["rate_tracking_error_max"] > 0.1  # rad/s per rad of command: clearly visible


def test_controller_structure(af):
    K = di_controller(af.axis("pitch"))
    assert (K.ninputs, K.noutputs, K.nstates) == (3, 1, 2)
    # the inversion feeds the measured rate straight through with 1/g
    assert K.D[0, 2] == pytest.approx(1.0 / af.axis("pitch").dc_gain)
    # the controller itself is stable (desired dynamics wd = 50 rad/s, zeta 0.7)
    assert np.all(np.linalg.eigvals(K.A).real < 0)


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_rate_disturbance_makes_the_attitude_drift(af, axis):
    # the inversion's pole at s = 0 integrates a constant disturbance on the measured rate:
    # after 20 s the attitude is still moving (a finding; the thesis shows no DI disturbance test)
    d = analyze_di(af.axis(axis))["disturbance_drift"]
    assert d["attitude_drift_rad_s"] > 0.1 and d["attitude_after_20_s"] > 2.0
