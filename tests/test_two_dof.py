"""The two-input (2-DOF) controller form ``[rate_cmd, rate]`` in every consumer (issue 20 §2).

The reference controller is one whose behaviour is known: the 2-DOF ``[K, −K]`` of a 1-DOF
``K`` (:func:`fcsitl.design.coefffile.as_two_dof`) computes ``K r − K y`` where the 1-DOF one
computes ``K (r − y)``: the same law, so the same flights, commands and analysis to rounding.
A genuinely 2-DOF controller (reference path ≠ feedback path) checks that the consumers really
use the reference column (its step differs; its feedback analysis does not).
"""

from __future__ import annotations

import json

import control as ct
import numpy as np
import pytest

from fcsitl.analysis.loops import feedback_part, rate_loop
from fcsitl.cli.main import main as fcsitl_main
from fcsitl.design.cache import default_coefficient_files
from fcsitl.design.coefffile import as_two_dof, continuous_controller
from fcsitl.errors import FcsitlError
from fcsitl.export import ExportError, export_c
from fcsitl.models.uncertain import nominal_plant
from firmware_model import coeffs as schema
from firmware_model.control.batch import BatchAxisController, BatchControlChain
from firmware_model.control.chain import MODE_ATTITUDE, MODE_RATE, AxisController, ControlChain
from firmware_model.testing import pi_doc


@pytest.fixture(scope="module")
def hinf(tmp_path_factory):
    """The shipped H-infinity pair (design cache) and its [K, -K] two-input form, as files."""
    d = tmp_path_factory.mktemp("two_dof")
    one = default_coefficient_files(d, method="hinf")
    two = {}
    for a, p in one.items():
        doc = as_two_dof(json.loads(p.read_text()))
        two[a] = schema.dump(doc, d / f"hinf2_{a}.json")
    return one, two


def test_the_schema_names_the_forms_and_classifies_files():
    c1 = schema.validate(pi_doc(), "pi.json")
    c2 = schema.validate(as_two_dof(pi_doc()), "pi2.json")
    assert c1.form == "rate_error" and c2.form == "two_dof"
    assert c2.input_names == ["rate_cmd", "rate"] == list(schema.FORMS["two_dof"])
    assert c2.B.shape == (1, 2) and c2.D.shape == (1, 2)
    np.testing.assert_array_equal(c2.B[:, 1], -c2.B[:, 0])
    np.testing.assert_array_equal(c2.L, c1.L)  # anti-windup gain: A and C only
    assert schema.form_of(["rate", "rate_cmd"]) is None  # the order is part of the form
    assert schema.require_form(c2, schema.RATE_FORMS, "x") == "two_dof"
    with pytest.raises(schema.CoefficientFileError) as e:
        schema.require_form(c2, ("rate_error",), "a one-input consumer")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("pi2.json: 'inputs' ['rate_cmd', 'rate'] (the two_dof form)")
    with pytest.raises(FcsitlError, match="only a one-input rate_error controller"):
        as_two_dof(as_two_dof(pi_doc()))


def _chain(doc, mode):
    c = schema.validate(doc, "c.json")
    ch = ControlChain({"pitch": AxisController(c), "roll": AxisController(c)}, 1 / 400)
    ch.gain[:] = 4.0
    ch.rate_limit[:] = 1.0
    return ch


def _batch_chain(doc, n):
    c = schema.validate(doc, "c.json")
    ch = BatchControlChain({"pitch": BatchAxisController(c, n), "roll": BatchAxisController(c, n)}, 1 / 400, n)
    ch.gain[:] = 4.0
    ch.rate_limit[:] = 1.0
    return ch


@pytest.mark.parametrize("mode", [MODE_RATE, MODE_ATTITUDE])
def test_firmware_chain_and_batch_law_fly_the_two_dof_form_as_the_one_dof(mode):
    """A saturating PI with anti-windup, driven hard: same commands from [K] and [K, -K]."""
    one, two = pi_doc(kp=2.0, ki=40.0, u_max=0.3), as_two_dof(pi_doc(kp=2.0, ki=40.0, u_max=0.3))
    rng = np.random.default_rng(3)
    n = 700
    rate = rng.normal(0, 0.3, (n, 2))
    att = np.cumsum(rate, axis=0) / 400
    sp = np.where((np.arange(n) // 300 % 2)[:, None] == 1, 0.5, -0.2) * np.ones((n, 2))
    a, b = _chain(one, mode), _chain(two, mode)
    N = 3
    bb = _batch_chain(two, N)
    sat = 0
    for k in range(n):
        ua = a.step(mode, sp[k], sp[k], rate[k], att[k]).copy()
        ub = b.step(mode, sp[k], sp[k], rate[k], att[k]).copy()
        uc = bb.step(
            mode,
            np.tile(sp[k][:, None], (1, N)),
            np.tile(sp[k][:, None], (1, N)),
            np.tile(rate[k][:, None], (1, N)),
            np.tile(att[k][:, None], (1, N)),
        )
        np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-12)
        np.testing.assert_allclose(uc, ub[:, None] * np.ones((1, N)), rtol=0, atol=1e-12)
        sat += int(np.sum(np.abs(ua) >= 0.3))
    assert sat > n // 10  # the anti-windup path was exercised


@pytest.mark.slow
def test_campaign_batch_flights_of_the_two_dof_form_equal_the_one_dof(hinf):
    """The batch law (the campaign's) flies the default scenario identically from either form."""
    from fcsitl.airframe import load_airframe
    from fcsitl.campaign.flights import FlightBuilder
    from fcsitl.campaign.params import parse_parameters
    from fcsitl.campaign.sim import fly
    from fcsitl.plant.core import COLUMNS
    from fcsitl.scenario import load_scenario

    af = load_airframe()
    one, two = hinf
    params = parse_parameters({"delta": {"scale": 1.3}, "gyro_noise_rad_s": [0.0, 0.004]}, af)
    fb = FlightBuilder(af, load_scenario("default"), params, 400.0)
    V = np.array(
        [[p.value(x) for p, x in zip(params, row, strict=True)] for row in [[0.1] * len(params), [0.9] * len(params)]]
    )
    runs = [
        fly({a: schema.load(f) for a, f in files.items()}, fb.batch(V, [1, 2]), 400.0, record=[0, 1])
        for files in (one, two)
    ]
    for i in range(2):
        np.testing.assert_allclose(runs[1].records[i], runs[0].records[i], rtol=0, atol=1e-9)
    assert np.max(np.abs(runs[0].records[0][:, COLUMNS.index("u_pitch")])) > 0.01
    for a in runs[0].metrics:
        for k, v in runs[0].metrics[a].items():
            np.testing.assert_allclose(runs[1].metrics[a][k], v, rtol=1e-9, atol=1e-9, err_msg=f"{a} {k}")


def test_feedback_part_and_two_dof_loop():
    K = ct.ss([[-2.0]], [[1.0]], [[3.0]], [[0.5]])
    K2 = ct.ss(K.A, np.hstack([K.B, -K.B]), K.C, np.hstack([K.D, -K.D]))
    Kfb = feedback_part(K2)
    for X, Y in ((Kfb.A, K.A), (Kfb.B, K.B), (Kfb.C, K.C), (Kfb.D, K.D)):
        np.testing.assert_array_equal(X, Y)
    G = ct.ss([[-1.0, 1.0], [-20.0, -3.0]], [[0.0], [5.0]], [[1.0, 0.0]], [[0.0]])
    w = np.logspace(-2, 3, 50)
    h1, h2 = (np.asarray(rate_loop(G, k)(1j * w)) for k in (K, K2))
    np.testing.assert_allclose(h2, h1, rtol=1e-12, atol=1e-14)
    # a true 2-DOF law: feedforward of the command only; d -> y unchanged, r -> y changed
    K3 = ct.ss(K.A, np.hstack([0.0 * K.B, -K.B]), K.C, np.hstack([[[1.0]], -K.D]))
    h3 = np.asarray(rate_loop(G, K3)(1j * w))
    np.testing.assert_allclose(h3[1, 1], h1[1, 1], rtol=1e-12)  # u from d: feedback only
    np.testing.assert_allclose(h3[0, 1], h1[0, 1], rtol=1e-12)  # S
    assert np.max(np.abs(h3[0, 0] - h1[0, 0])) > 0.1


@pytest.mark.slow
def test_analyze_takes_the_two_dof_form(hinf, capsys):
    """analyze: identical figures for [K, -K] and K (NP, RS, RP, steps), naming nothing refused."""
    one, two = hinf
    out = {}
    for tag, files in (("one", one), ("two", two)):
        capsys.readouterr()
        assert fcsitl_main(["analyze", str(files["pitch"]), "--no-as-flown", "--json", "-q"]) == 0
        out[tag] = json.loads(capsys.readouterr().out)
    a, b = out["one"], out["two"]
    assert b["rp"]["upper"] == pytest.approx(a["rp"]["upper"], rel=1e-9)
    assert b["rs"]["upper"] == pytest.approx(a["rs"]["upper"], rel=1e-9)
    assert b["np_peak"] == pytest.approx(a["np_peak"], rel=1e-9)
    for k in ("overshoot_pct", "settling_time_s", "rise_time_s"):
        assert b["step"][k] == pytest.approx(a["step"][k], rel=1e-6, abs=1e-9)


@pytest.mark.slow
def test_reduce_takes_the_two_dof_form(hinf, tmp_path, capsys):
    one, two = hinf
    res = {}
    for tag, files in (("one", one), ("two", two)):
        capsys.readouterr()
        out = tmp_path / f"r_{tag}.json"
        # order 3 loses robust stability (RS µ 3.9 for either form): written anyway, to compare
        argv = ["reduce", str(files["roll"]), "--order", "3", "-o", str(out), "--json", "--allow-unstable"]
        assert fcsitl_main(argv) == 0
        res[tag] = json.loads(capsys.readouterr().out)
    assert res["two"]["reduced"]["rp_mu"] == pytest.approx(res["one"]["reduced"]["rp_mu"], rel=1e-6)
    assert res["two"]["reduced"]["step"]["overshoot_pct"] == pytest.approx(
        res["one"]["reduced"]["step"]["overshoot_pct"], rel=1e-6, abs=1e-9
    )
    r2 = schema.load(tmp_path / "r_two.json")
    assert r2.form == "two_dof" and r2.order == 3


def test_c_export_takes_the_two_dof_form_and_sos_refuses_it(hinf):
    one, two = hinf
    c1, c2 = schema.load(one["pitch"]), schema.load(two["pitch"])
    (e,) = export_c([c2], prefix="hinf2_pitch")
    assert e.accuracy.max_err_u <= e.accuracy.tol_u and e.sequence.saturated > 0
    h = e.files["hinf2_pitch.h"]
    assert "#define HINF2_PITCH_IN_RATE_CMD 0" in h and "#define HINF2_PITCH_IN_RATE 1" in h
    with pytest.raises(ExportError) as err:
        export_c([c2], realization="sos")
    assert "'inputs'" in str(err.value) and str(two["pitch"]) in str(err.value) and "\n" not in str(err.value)
    # the continuous controller the analysis reads is the 2-input one
    assert continuous_controller(c2).ninputs == 2 and continuous_controller(c1).ninputs == 1


@pytest.mark.slow
def test_c_export_selftest_of_the_two_dof_form(hinf, tmp_path):
    from fcsitl.export.build import compile_selftest, find_cc, run_selftest, write_files

    cc = find_cc()
    if cc is None:
        pytest.skip("no C compiler found: cannot build the generated C")
    _, two = hinf
    for precision in ("float32", "float64"):
        (e,) = export_c([schema.load(two["pitch"])], prefix="hinf2_pitch", precision=precision)
        d = tmp_path / precision
        write_files(e.files, d)
        res = run_selftest(compile_selftest(d, e.name, cc), e.name)
        assert res.passed, res.line
        assert res.max_err_u <= e.accuracy.tol_u


def test_nominal_step_of_two_dof_equals_one_dof(hinf):
    """The linear rate step of the analysis (nominal plant) from either form."""
    one, two = hinf
    K1 = continuous_controller(schema.load(one["pitch"]))
    K2 = continuous_controller(schema.load(two["pitch"]))
    from fcsitl.airframe import load_airframe

    G = nominal_plant(load_airframe().axis("pitch"))
    t = np.linspace(0, 2, 801)
    y1 = ct.step_response(rate_loop(G, K1)[0, 0], t).outputs
    y2 = ct.step_response(rate_loop(G, K2)[0, 0], t).outputs
    np.testing.assert_allclose(y2, y1, rtol=0, atol=1e-9)
