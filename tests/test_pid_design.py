"""``fcsitl design --method pid --style px4|ardupilot``: the stated tuning rule, the document, the CLI."""

from __future__ import annotations

import json

import control as ct
import numpy as np
import pytest

from fcsitl.airframe import load_airframe
from fcsitl.cli.main import main as fcsitl_main
from fcsitl.design.pid import MIN_GAIN_MARGIN, MIN_PHASE_MARGIN_DEG, inverse_tustin, margins, sampled_plant
from fcsitl.design.pipeline import design
from fcsitl.models.flown import flown_spec
from firmware_model import coeffs as schema
from firmware_model.control.pid import linearization
from firmware_model.lawspec import ARDUPILOT, DEFAULTS, PX4


@pytest.fixture(scope="module")
def af():
    return load_airframe()


@pytest.fixture(scope="module")
def tuned(af):
    """px4 on pitch and ardupilot on roll, both on the flown plant."""
    return {
        "px4": design("pid", "pitch", airframe=af, plant="flown", style="px4"),
        "ardupilot": design("pid", "roll", airframe=af, plant="flown", style="ardupilot"),
    }


def test_inverse_tustin_is_the_exact_inverse():
    rng = np.random.default_rng(2)
    A = np.diag([1.0, 0.3, 0.0]) + 0.05 * np.triu(rng.normal(size=(3, 3)), 1)
    B, C, D = rng.normal(size=(3, 2)), rng.normal(size=(1, 3)), rng.normal(size=(1, 2))
    Kc = inverse_tustin(A, B, C, D, 0.0025)
    Kd = ct.sample_system(Kc, 0.0025, method="tustin")
    z = np.exp(1j * np.linspace(0.01, 3.0, 40))
    for j in range(2):
        h1 = np.array([complex(ct.ss(A, B[:, j : j + 1], C, D[:, j : j + 1], 0.0025)(zk)) for zk in z])
        h2 = np.array([complex(ct.ss(Kd)[0, j](zk)) for zk in z])
        np.testing.assert_allclose(h2, h1, rtol=1e-9)


@pytest.mark.slow
def test_the_rules_hold_their_stated_margins(tuned, af):
    for style, out in tuned.items():
        kind = PX4 if style == "px4" else ARDUPILOT
        ax = af.axis(out.axis)
        Pd = sampled_plant(ax, 1 / 400, flown_spec(af, out.axis, rate_hz=400.0))
        gains = out.figures["gains"]
        gm, pm, stable = margins(kind, gains, Pd)
        assert stable and gm >= MIN_GAIN_MARGIN and pm >= MIN_PHASE_MARGIN_DEG
        assert pm < MIN_PHASE_MARGIN_DEG + 0.5  # the largest gain: the margin is reached, not left unused
        if kind == ARDUPILOT:
            assert gains["FF"] == pytest.approx(1.0 / ax.dc_gain) and gains["I"] == gains["FF"]
            assert gains["IMAX"] == DEFAULTS[kind]["IMAX"] and gains["ILMI"] == DEFAULTS[kind]["ILMI"]
        else:  # PX4's default ratios, the K multiplier tuned
            assert {k: gains[k] for k in ("P", "I", "D", "FF")} == {k: DEFAULTS[kind][k] for k in ("P", "I", "D", "FF")}
            assert gains["K"] > 1.0


@pytest.mark.slow
def test_the_document_runs_the_law_and_stores_its_linearization(tuned):
    for style, out in tuned.items():
        c = schema.validate(out.doc, f"pid_{style}.json")
        assert c.law is not None and c.law.type == (PX4 if style == "px4" else ARDUPILOT)
        assert c.form == "two_dof" and "anti_windup" not in out.doc and out.doc["sos"] is None
        A, B, C, D = linearization(c.law, c.dt)
        np.testing.assert_allclose(c.A, A, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c.D, D, rtol=0, atol=1e-12)
        assert out.doc["design"]["style"] == style and out.doc["provenance"]["design_inputs"]["plant"] == "flown"


@pytest.mark.slow
def test_design_cli_writes_a_pid_file(tmp_path, capsys):
    path = tmp_path / "p.json"
    argv = ["design", "--method", "pid", "--style", "ardupilot", "--axis", "pitch", "-o", str(path), "--json", "-q"]
    assert fcsitl_main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "pid" and out["step"]["overshoot_pct"] is not None
    assert any("--plant flown" in w for w in out["warnings"])  # tuned on the design plant: said so
    assert schema.load(path).law.type == ARDUPILOT


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--method", "hinf", "--axis", "pitch", "--style", "px4"], "--style applies to --method pid only"),
        (["--method", "pid", "--axis", "pitch", "--two-dof"], "do not apply to --method pid"),
    ],
)
def test_design_cli_refuses_pid_mistakes_in_one_line(argv, needle, tmp_path, capsys):
    code = fcsitl_main(["design", *argv, "-o", str(tmp_path / "x.json"), "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and needle in err and "Traceback" not in err
    assert not (tmp_path / "x.json").exists()
