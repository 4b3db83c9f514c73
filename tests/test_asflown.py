""" "As flown" (issue 13 §2): fcsitl analyze's metrics on the plant the SITL flies, next to the linear ones."""

import json
import subprocess
import sys

import pytest
from sitl_helpers import sitl

import firmware_model.coeffs as schema
from fcsitl.asflown import REPORTED, as_flown, linear_columns
from fcsitl.design.cache import default_coefficient_files
from fcsitl.scenario import load_scenario


@pytest.fixture(scope="module")
def hinf_files(tmp_path_factory):
    return default_coefficient_files(tmp_path_factory.mktemp("hinf"), method="hinf")


@pytest.fixture(scope="module")
def hinf(hinf_files):
    return {a: schema.load(p) for a, p in hinf_files.items()}


@pytest.mark.slow
def test_as_flown_equals_a_sitl_flight(af, hinf, hinf_files, tmp_path):
    """The metrics are those of a real two-process fcsitl sitl flight of the same controllers."""
    coeffs = ",".join(str(hinf_files[a]) for a in ("pitch", "roll"))
    code, summary, err = sitl("--coeffs", coeffs, "--out", tmp_path / "run")  # (never runs/ in the checkout)
    assert code == 0, err
    scn = load_scenario("default")
    for axis in ("pitch", "roll"):
        # (only the as-flown metrics are compared: the ideal-servo and linear-range variants not flown)
        m = as_flown(axis, hinf, af, scn, ideal_servo_variant=False, linear_range_variant=False)["metrics"]
        s = summary["axes"][axis]
        flown = {
            "overshoot_pct": s["step"]["overshoot_pct"],
            "settling_time_s": s["step"]["settling_time_s"],
            "final_error": s["step"]["final_error"],
            "peak_deviation": s["disturbance"]["peak_deviation"],
            "recovery_s": s["disturbance"]["recovery_s"],
            "peak_actuator": s["peak_actuator"],
            "saturation_s": s["saturation_s"],
        }
        for k, v in flown.items():
            assert m[k] == pytest.approx(v, rel=1e-9, abs=1e-9), (axis, k)


@pytest.mark.slow
def test_ideal_servo_flight_is_close_to_the_linear_model_and_the_servo_explains_the_rest(af, hinf):
    """H∞ pitch: the linear analysis says 14.9 % overshoot, the SITL flies 21.7 % (issue 13). With an
    ideal servo the flight differs from the linear model only by the discrete controller and the
    hold: within 1 percentage point; the servo's lag and slew limit make the rest (> 5 points)."""
    from fcsitl.analysis.nominal import analyze_rate_controller
    from fcsitl.design.coefffile import continuous_controller

    scn = load_scenario("default")
    out = as_flown("pitch", hinf, af, scn)
    lin = linear_columns(analyze_rate_controller(af.axis("pitch"), continuous_controller(hinf["pitch"])), scn, "pitch")
    assert abs(out["ideal_servo"]["overshoot_pct"] - lin["overshoot_pct"]) < 1.0
    assert out["metrics"]["overshoot_pct"] - lin["overshoot_pct"] > 5.0
    # in its linear range (1 % amplitudes, ideal servo) the flown loop is the design model's, up to
    # the discretization: same overshoot within 1 point, the same peak command within 5 %
    small = out["linear_range"]
    assert small["amplitude_scale"] == 0.01 and small["saturation_s"] == 0.0
    assert abs(small["overshoot_pct"] - lin["overshoot_pct"]) < 1.0
    assert small["peak_actuator_at_full_amplitude"] == pytest.approx(lin["peak_actuator_at_full_amplitude"], rel=0.05)
    assert set(out["metrics"]) == set(REPORTED) and set(out["ideal_servo"]) == set(REPORTED)
    assert out["plant"]["servo"] == "first_order" and out["plant"]["slew_limit_per_s"] == af.axis("pitch").u_rate_limit
    assert out["scenario"]["step"]["amplitude"] == 0.2 and out["scenario"]["disturbance"]["amplitude"] == 0.1
    # the linear disturbance figures in the flight's definitions: the peak is the disturbance itself
    assert lin["peak_deviation"] == pytest.approx(0.1, rel=1e-6)
    assert 0 < lin["recovery_s"] < 5


def fcsitl(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "fcsitl", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.mark.slow
def test_analyze_shows_linear_and_as_flown_in_text_and_json(hinf_files, tmp_path):
    f = str(hinf_files["pitch"])
    r = fcsitl("analyze", f, "--no-robust", "--json", "-q", "--plots", str(tmp_path / "p"))
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    a = j["as_flown"]
    assert "curves" not in a
    for col in ("metrics", "ideal_servo", "linear_range", "linear"):
        assert a[col]["overshoot_pct"] is not None
    assert a["linear"]["overshoot_pct"] == pytest.approx(j["step"]["overshoot_pct"])
    assert a["other_axis"] == {"axis": "roll", "method": "hinf", "controller": "shipped default (design cache)"}
    assert any(p.endswith("hinf_pitch_as_flown.png") for p in j["plots"])
    t = fcsitl("analyze", f, "--no-robust", "-q")
    assert t.returncode == 0, t.stderr
    lines = t.stdout.splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.strip().startswith("as flown"))
    assert lines[head + 1].split() == ["linear", "linear", "range", "ideal", "servo", "as", "flown"]
    overshoot = next(ln for ln in lines[head:] if "overshoot %" in ln).split()[-4:]
    assert float(overshoot[3]) == pytest.approx(a["metrics"]["overshoot_pct"], rel=1e-2)
    assert float(overshoot[0]) == pytest.approx(j["step"]["overshoot_pct"], rel=1e-2)


@pytest.mark.slow
def test_as_flown_is_skipped_for_a_file_the_sitl_would_refuse(tmp_path):
    out = tmp_path / "h500.json"
    assert (
        fcsitl(
            "design", "--method", "hinf", "--axis", "pitch", "--rate", "500", "-o", str(out), "-q", "--no-analysis"
        ).returncode
        == 0
    )
    r = fcsitl("analyze", str(out), "--no-robust", "-q")
    assert r.returncode == 0, r.stderr
    assert "as flown       skipped:" in r.stdout and "500 Hz" in r.stdout


@pytest.mark.slow
def test_bad_scenario_is_a_one_line_error(hinf_files):
    r = fcsitl("analyze", str(hinf_files["pitch"]), "--no-robust", "--scenario", "nope.toml")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "nope.toml" in r.stderr
