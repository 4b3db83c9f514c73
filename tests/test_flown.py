"""The flown plant as a design model (issue 20): the model, its refusals, the designs on it, as flown."""

import copy
import subprocess
import sys

import control as ct
import numpy as np
import pytest

from fcsitl.airframe import load_airframe, parse_airframe
from fcsitl.analysis.flown import sampled_loop_radius, sampled_response
from fcsitl.errors import AirframeError, DesignError
from fcsitl.models.flown import (
    MAX_PHASE_ERROR_DEG,
    actuator_ss,
    flown_generalized_plant,
    flown_plant,
    flown_spec,
    pade_phase_error_deg,
)
from fcsitl.models.generalized import IN_U, OUT_Y
from fcsitl.models.uncertain import nominal_plant

AF = load_airframe()


def _with(**airframe_keys):
    raw = copy.deepcopy(AF.raw)
    if "transport_delay_s" in airframe_keys and "transport_delay_range_s" not in airframe_keys:
        d = airframe_keys["transport_delay_s"]
        raw["airframe"]["transport_delay_range_s"] = [0.0, max(d, 0.005)] if d >= 0 else [0.0, 0.005]
    raw["airframe"].update(airframe_keys)
    return parse_airframe(raw, "test")


def test_shipped_flown_spec():
    s = flown_spec(AF, "pitch")
    assert s.servo == "first_order" and s.servo_wn_rad_s == 60.0
    assert s.transport_delay_s == 0.0 and s.computation_delay_s == 0.0
    assert s.delay_s == pytest.approx(0.5 / 400)  # the hold's half period alone
    assert AF.transport_delay_range_s == (0.0, 0.005)
    assert AF.axis("roll").servo_bandwidth_range == (40.0, 80.0)
    s2 = flown_spec(AF, "roll", servo="second_order")
    assert (s2.servo_wn_rad_s, s2.servo_zeta) == (38.2, 0.51)


def test_pade_covers_the_shipped_delay_range():
    # 5 ms transport + hold: order 2 is within the bound at Nyquist/4 of 400 Hz
    assert pade_phase_error_deg(0.005 + 0.00125, 2, np.pi * 100) < MAX_PHASE_ERROR_DEG
    # and the check is meaningful: an order-1 approximant of the same delay is not
    assert pade_phase_error_deg(0.005 + 0.00125, 1, np.pi * 100) > MAX_PHASE_ERROR_DEG


def test_delay_beyond_the_approximant_is_refused_naming_the_key():
    af = _with(transport_delay_s=0.02)
    with pytest.raises(DesignError, match=r"'airframe.transport_delay_s' = 0.02 s .*Padé"):
        flown_spec(af, "pitch")
    assert flown_spec(af, "pitch", pade_order=6).pade_order == 6  # a higher order covers it
    with pytest.raises(DesignError, match="--pade-order 9"):
        flown_spec(AF, "pitch", pade_order=9)


@pytest.mark.parametrize(
    "keys,needle",
    [
        ({"transport_delay_s": -0.001}, "airframe.transport_delay_s"),
        ({"transport_delay_range_s": [0.001, 0.005]}, "airframe.transport_delay_range_s"),
        ({"transport_delay_range_s": [0.0]}, "airframe.transport_delay_range_s"),
        ({"computation_delay_samples": 1.5}, "airframe.computation_delay_samples"),
    ],
)
def test_bad_delay_keys_refused(keys, needle):
    with pytest.raises(AirframeError, match=needle):
        _with(**keys)


def test_flown_generalized_plant_is_the_plant_behind_the_actuator():
    ax = AF.axis("pitch")
    s = flown_spec(_with(transport_delay_s=0.003), "pitch")
    P = flown_generalized_plant(ax, s)
    w = np.logspace(-1, 3, 50)
    got = P[OUT_Y, IN_U](1j * w)
    want = -(nominal_plant(ax) * actuator_ss(s))(1j * w)
    assert np.max(np.abs(got - want) / np.abs(want)) < 1e-9
    # the control weight sees the command itself, not the deflection
    assert np.allclose(P[4, IN_U](1j * w), ax.wu.tf()(1j * w))


def test_sampled_plant_is_exact_against_a_fine_simulation():
    # one 3.3 ms transport delay (1.32 periods) and a computation delay of one period
    af = _with(transport_delay_s=0.0033, computation_delay_samples=1)
    ax = af.axis("roll")
    s = flown_spec(af, "roll")
    n = 200
    u = np.sin(np.arange(n) * 0.07)
    # static "controller" u_k = r_k (no feedback): inputs [rate_cmd, rate], D = [1, 0]
    out = sampled_response(
        (np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), [[1.0, 0.0]]), ["rate_cmd", "rate"], ax, s, u
    )
    # reference: the continuous plant fed the held, delayed command on a 40x finer grid
    dt = 1 / 400
    tau = 0.0033 + dt
    G = ct.ss(nominal_plant(ax) * ct.tf([60.0], [1.0, 60.0]))
    tf_ = np.arange(n * 40) * dt / 40
    k = np.floor((tf_ - tau) / dt + 1e-9).astype(int)
    held = np.where(k >= 0, u[np.clip(k, 0, n - 1)], 0.0)
    y = ct.forced_response(G, tf_, held).outputs
    assert np.max(np.abs(out["y"] - y[::40])) < 2e-3 * np.max(np.abs(y))


def test_bad_plant_options_one_line():
    from fcsitl.design.pipeline import design

    with pytest.raises(DesignError, match="--two-dof needs --plant flown"):
        design("hinf", "pitch", two_dof=True)
    with pytest.raises(DesignError, match="--no-integral apply to --method di"):
        design("hinf", "pitch", plant="flown", integral=False)
    with pytest.raises(DesignError, match="--servo and --pade-order apply to --plant flown"):
        design("hinf", "pitch", servo="second_order")


def test_cli_refuses_a_delay_beyond_the_approximant(tmp_path):
    from fcsitl.airframe import airframe_text

    text = airframe_text()
    f = tmp_path / "slow.toml"
    text = text.replace("transport_delay_s = 0.0 ", "transport_delay_s = 0.03 ")
    f.write_text(text.replace("transport_delay_range_s = [0.0, 0.005]", "transport_delay_range_s = [0.0, 0.03]"))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "fcsitl",
            "design",
            "--method",
            "hinf",
            "--axis",
            "pitch",
            "--plant",
            "flown",
            "--airframe",
            str(f),
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "'airframe.transport_delay_s' = 0.03 s" in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_hinf_flown_holds_as_flown(axis):
    """H∞ on the flown plant, 2-DOF: the thesis scenario's specs as flown, and the exactly sampled
    linear model predicts the flight (overshoot within 5 points, peak deflection within 10 %)."""
    from fcsitl.asflown import as_flown
    from fcsitl.design.pipeline import design
    from fcsitl.scenario import load_scenario
    from firmware_model.coeffs import dumps, loads

    out = design("hinf", axis, plant="flown")
    c = loads(dumps(out.doc))
    assert c.input_names == ["rate_cmd", "rate"]
    spec = flown_spec(AF, axis)
    rho = sampled_loop_radius(ct.ss(c.A, c.B, c.C, c.D, c.dt), c.input_names, AF.axis(axis), spec)
    assert rho == pytest.approx(out.figures["discrete_loop_spectral_radius"]) and rho < 1
    scn = load_scenario("thesis")
    res = as_flown(axis, {axis: c}, AF, scn, ideal_servo_variant=False, linear_range_variant=False)
    m = res["metrics"]
    assert m["overshoot_pct"] <= 20 and m["settling_time_s"] <= 2 and m["recovery_s"] <= 1
    assert m["saturation_s"] == 0 and m["peak_actuator"] <= 0.9
    cur = res["curves"]
    t = cur["t"]
    d = np.where(t >= 5.0 - 1e-9, 0.1, 0.0)
    pred = sampled_response((c.A, c.B, c.C, c.D), c.input_names, AF.axis(axis), spec, cur["setpoint"], d)
    w = (t >= 0.5) & (t < 3.0)
    os_pred = 100 * max(0.0, pred["y"][w].max() / 0.2 - 1)
    assert abs(os_pred - m["overshoot_pct"]) <= 5
    peak = np.max(np.abs(cur["deflection"]))
    assert abs(np.max(np.abs(pred["deflection"])) - peak) <= 0.1 * peak


def test_flown_plant_nominal_dc_gain():
    ax = AF.axis("pitch")
    G = flown_plant(ax, flown_spec(AF, "pitch"))
    assert ct.dcgain(G) == pytest.approx(ax.dc_gain)


def test_di_no_integral_is_thethesis_di():
    from fcsitl.design.di import di_controller, thesis_di

    ax = AF.axis("pitch")
    a, b = di_controller(ax), thesis_di(ax)
    assert all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip((a.A, a.B, a.C, a.D), (b.A, b.B, b.C, b.D), strict=True)
    )


def test_di_estimator_removes_the_pole_at_zero():
    from fcsitl.design.di import di_controller
    from fcsitl.models.di import di_closed_loop

    for axis in ("pitch", "roll"):
        ax = AF.axis(axis)
        s = flown_spec(AF, axis)
        thesis = di_closed_loop(di_controller(ax), flown_plant(ax, s))
        assert np.max(np.linalg.eigvals(thesis.A).real) > -1e-9  # the thesis's pole at s = 0
        K = di_controller(ax, estimator=actuator_ss(s))
        assert np.max(np.linalg.eigvals(K.A).real) < 0  # a stable controller (the firmware runs no other)
        cl = di_closed_loop(K, flown_plant(ax, s))
        assert np.max(np.linalg.eigvals(cl.A).real) < -2.0  # slowest: the plant's own 2.2 / 4.5 1/s mode


@pytest.mark.slow
def test_di_flown_recovers_as_flown():
    """The default scenario's 0.1 rad/s output disturbance step, as flown: the thesis's DI never
    recovers, the flown DI (estimator on) within 1 s on both axes."""
    from fcsitl.asflown import as_flown
    from fcsitl.design.pipeline import design
    from fcsitl.scenario import load_scenario
    from firmware_model.coeffs import dumps, loads

    scn = load_scenario("default")
    flown = {a: loads(dumps(design("di", a, plant="flown").doc)) for a in ("pitch", "roll")}
    thesis = {a: loads(dumps(design("di", a).doc)) for a in ("pitch", "roll")}
    for a in ("pitch", "roll"):
        m = as_flown(a, flown, AF, scn, ideal_servo_variant=False, linear_range_variant=False)["metrics"]
        assert m["recovery_s"] <= 1.0 and m["peak_rate_rad_s"] < 0.5 and m["saturation_s"] == 0
        m0 = as_flown(a, thesis, AF, scn, ideal_servo_variant=False, linear_range_variant=False)["metrics"]
        assert m0["recovery_s"] == float("inf")


def test_delay_weight_covers_every_delay_in_the_range():
    from fcsitl.models.flown import delay_weight_gain

    th = 0.005
    k = delay_weight_gain(th)
    assert 1.15 < k < 1.25  # the first-order weight k θ s / (θ s / 2 + 1) needs k ≈ 1.22
    w = np.logspace(-1, 5, 3000)
    W = np.abs(k * th * 1j * w / (th / 2 * 1j * w + 1))
    for t in np.linspace(0, th, 21):
        assert np.all(np.abs(1 - np.exp(-1j * w * t)) <= W * (1 + 1e-9))


def test_uncertain_flown_plant_nominal_channels_and_blocks():
    from fcsitl.models.flown import flown_uncertain_plant, flown_uncertainty

    ax = AF.axis("pitch")
    s = flown_spec(AF, "pitch")
    unc = flown_uncertainty(AF, "pitch", s)
    assert unc.servo_p == pytest.approx(1 / 3) and unc.delay_max_s == 0.005  # 40-80 rad/s, 0-5 ms
    P = flown_uncertain_plant(ax, s, unc)
    assert (P.ninputs, P.noutputs) == (7, 8)
    P0 = flown_generalized_plant(ax, s)
    w = np.logspace(-1, 3, 30)
    assert np.max(np.abs(P[[5, 6, 7], [5, 6]](1j * w) - P0[[3, 4, 5], [3, 4]](1j * w))) < 1e-8
    # closing the servo block at δs = -1 gives the 40 rad/s servo (ws = 60 (1 - 1/3))
    Gs = P[[7, 3], [6, 3]].lft(ct.ss([], [], [], [[-1.0]]), nu=1, ny=1)  # u -> y with w_s = -z_s
    import dataclasses

    slow = flown_plant(ax, dataclasses.replace(s, servo_wn_rad_s=40.0))
    assert np.max(np.abs(Gs(1j * w).ravel() + slow(1j * w).ravel()) / np.abs(slow(1j * w).ravel())) < 1e-8


@pytest.mark.slow
def test_analyze_flown_file_side_by_side(tmp_path):
    """``fcsitl analyze`` of a flown file: the flown plant, RS/RP µ with the servo and delay blocks,
    the sampled prediction beside the flight, the loop on both plants, the two figures."""
    import json

    f = tmp_path / "h.json"
    run = [sys.executable, "-m", "fcsitl"]
    assert (
        subprocess.run(
            [
                *run,
                "design",
                "--method",
                "hinf",
                "--axis",
                "roll",
                "--plant",
                "flown",
                "-o",
                str(f),
                "-q",
                "--no-analysis",
            ],
            timeout=300,
        ).returncode
        == 0
    )
    r = subprocess.run(
        [*run, "analyze", str(f), "--scenario", "thesis", "--json", "-q", "--plots", str(tmp_path / "p")],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["plant"] == "flown" and j["robust_flown"]["blocks"] == ["dm", "dc", "dk", "delta_servo", "delta_delay"]
    assert 0 < j["rs"]["upper"] < 1 and j["rp"]["upper"] >= j["rp"]["lower"] > 0
    pred, flown = j["as_flown"]["predicted"], j["as_flown"]["metrics"]
    assert abs(pred["overshoot_pct"] - flown["overshoot_pct"]) <= 5
    assert (
        abs(pred["peak_deflection_step"] - pred["peak_deflection_step_flown"])
        <= 0.1 * pred["peak_deflection_step_flown"]
    )
    b = j["bandwidth"]
    assert b["flown"]["phase_margin_deg"] < b["design"]["phase_margin_deg"]  # the servo and the delay cost phase
    assert {p.split("/")[-1] for p in j["plots"]} == {
        "hinf_roll_loop_design_vs_flown.png",
        "hinf_roll_predicted_vs_flown.png",
        "hinf_roll_as_flown.png",
    }


def test_reference_model_rule_is_the_fastest_within_the_margins():
    from fcsitl.design import twodof as td

    COMMAND_FRACTION, SLEW_FRACTION, WR_MIN, WR_MAX = td.COMMAND_FRACTION, td.SLEW_FRACTION, td.WR_MIN, td.WR_MAX
    choose_reference, reference_model, step_peaks, two_dof = (
        td.choose_reference,
        td.reference_model,
        td.step_peaks,
        td.two_dof,
    )

    ax = AF.axis("roll")
    s = flown_spec(AF, "roll")
    K = ct.ss(ct.tf([2.5, 10.0], [1.0, 0.0]))  # a lightly damped PI loop whose unit error commands 2.5: it kicks
    ref = choose_reference(ax, s, K)
    assert WR_MIN < ref.wr_rad_s < WR_MAX
    ok = ref.peak_command <= COMMAND_FRACTION and ref.peak_deflection_rate_per_s <= SLEW_FRACTION * ax.u_rate_limit
    assert ok
    faster = step_peaks(ax, s, two_dof(K, reference_model(ref.wr_rad_s * 1.05)), 0.2)
    assert (
        faster["peak_command"] > COMMAND_FRACTION
        or faster["peak_deflection_rate_per_s"] > SLEW_FRACTION * ax.u_rate_limit
    )
    # the two-input form is K on the error of the filtered command: [K F, -K]
    K2 = two_dof(K, reference_model(ref.wr_rad_s))
    w = np.logspace(-1, 2, 7)
    F = reference_model(ref.wr_rad_s)
    assert np.allclose(K2[0, 0](1j * w), (K * F)(1j * w)) and np.allclose(K2[0, 1](1j * w), -K(1j * w))


@pytest.mark.slow
def test_di_robust_stability_on_the_flown_plant():
    """RS µ of the DI loop with the servo and delay blocks: the flown DI (estimator) is robustly
    stable over them (µ < 1); the thesis's DI is not even nominally stable there (its pole at 0)."""
    from fcsitl.analysis.flown import di_flown_robust
    from fcsitl.design.di import di_controller
    from fcsitl.models.flown import flown_uncertainty

    ax = AF.axis("pitch")
    s = flown_spec(AF, "pitch")
    unc = flown_uncertainty(AF, "pitch", s)
    r = di_flown_robust(ax, s, unc, di_controller(ax, estimator=actuator_ss(s)))
    assert r["stable"] and 0.5 < r["rs"]["lower"] <= r["rs"]["upper"] < 1.0
    assert r["rs"]["gap"] < 1e-6
    assert not di_flown_robust(ax, s, unc, di_controller(ax))["stable"]
