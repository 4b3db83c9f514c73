"""Dynamic inversion against the thesis (chapter 2)."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

import firmware_model.coeffs as schema
from fcsitl.analysis.nominal import analyze_di
from fcsitl.design.di import di_controller
from fcsitl.design.pipeline import design


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_settling_and_overshoot(af, axis):
    r = analyze_di(af.axis(axis), di_controller(af.axis(axis)))
    # thesis figs 4/6: settling 0.2 s and a small overshoot of 5 % -> ours must not exceed them
    assert r["step"]["settling_time_s"] <= 0.2
    assert r["step"]["overshoot_pct"] <= 5.0
    # and the rate follows the desired rate exactly (figs 5/7: "difference not visible")
    assert r["nominal"]["rate_tracking_error_max"] < 1e-9


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_degradation_with_uncertainty(af, axis):
    r = analyze_di(af.axis(axis), di_controller(af.axis(axis)))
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
    d = analyze_di(af.axis(axis), di_controller(af.axis(axis)))["disturbance_drift"]
    assert d["attitude_drift_rad_s"] > 0.1 and d["attitude_after_20_s"] > 2.0


@pytest.mark.slow
def test_analyze_takes_the_controller_of_the_file(af, tmp_path):
    # a DI file designed with slower desired dynamics (wd 25 rad/s, Ka 8 /s) than the airframe's
    # (wd 50 rad/s, Ka 16 /s) but recorded for the same airframe: `fcsitl analyze` must analyze
    # the file's controller, not rebuild the airframe's
    ax = af.axis("pitch")
    slow = dataclasses.replace(ax, di_wn=25.0, di_attitude_gain=8.0)
    path = tmp_path / "di_pitch_slow.json"
    schema.dump(design("di", "pitch", airframe=dataclasses.replace(af, axes={**af.axes, "pitch": slow})).doc, path)
    assert schema.load(path).doc["airframe"] == af.name
    # (--no-as-flown: the step figures compared here are the linear analysis's; the as-flown flights of
    # a DI file are test_cli_design.test_analyze_json's)
    r = subprocess.run(
        [sys.executable, "-m", "fcsitl", "analyze", str(path), "--json", "--no-robust", "--no-as-flown", "-q"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)["step"]
    airframe_design = analyze_di(ax, di_controller(ax))["step"]
    file_design = analyze_di(ax, di_controller(slow))["step"]
    # the file's controller settles about twice as slowly as the airframe's (0.19 s)
    assert file_design["settling_time_s"] > airframe_design["settling_time_s"] + 0.1
    assert got["settling_time_s"] == pytest.approx(file_design["settling_time_s"], rel=1e-6)
    assert got["overshoot_pct"] == pytest.approx(file_design["overshoot_pct"], rel=1e-6, abs=1e-9)
