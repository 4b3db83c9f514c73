"""Cross-checks of a campaign: with µ (robstab margin vs the first unstable flight along its
direction) and with the SITL (every worst case replayed, its deviation from the batch reported)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_campaign import campaign_file, hinf  # noqa: F401 - fixture

from fcsitl.airframe import load_airframe
from fcsitl.campaign.crosscheck import mu_crosscheck
from fcsitl.campaign.engine import Campaign
from fcsitl.campaign.spec import load_campaign
from firmware_model import coeffs as schema


@pytest.mark.slow
def test_first_unstable_flight_agrees_with_the_robstab_margin(hinf):  # noqa: F811
    """H-inf pitch: robstab margin k = 1/max mu = 1.342 along delta* (continuous loop); the campaign's
    bisection flies the sampled loop (400 Hz) and must agree to 1 % (measured: 0.9927 k, the
    zero-order hold's phase lag at the 9 rad/s crossing)."""
    r = mu_crosscheck(schema.load(hinf["pitch"]), load_airframe())
    assert r["campaign_boundary"] is not None, r
    assert r["robstab_margin"] == pytest.approx(1.342, abs=2e-3)  # docs/mu.md: pitch RS margin of the H-inf design
    assert abs(r["ratio"] - 1.0) <= 0.01, r
    lo, hi = r["bracket"]
    assert hi - lo < 1e-4 * r["robstab_margin"]  # the bisection's resolution is far below the tolerance
    # the exactly discretized loop's spectral radius crosses 1 where the flights go unstable
    # (docs/campaign.md: 0.99266 k); the two brackets agree to 1e-3 k
    assert r["linear_ratio"] == pytest.approx(0.99266, abs=1e-3)
    assert abs(r["linear_boundary"] - r["campaign_boundary"]) <= 1e-3 * r["robstab_margin"]
    # the direction is the destabilizing delta of robstab, normalized to the margin
    np.testing.assert_allclose(np.array(r["direction"]) * r["robstab_margin"], r["worst_delta"], rtol=1e-12)


@pytest.mark.slow
def test_campaign_replays_its_worst_cases_and_reports_the_deviation(tmp_path, hinf):  # noqa: F811
    f = campaign_file(
        tmp_path,
        hinf,
        "[requirements]\ndefaults = false\novershoot_pct = 20.0\nstability = { rate_rad_s = 2.0, attitude_rad = 0.8 }",
        flights=24,
        chunk=40,
        replay=True,
        figures=True,
    )
    out = tmp_path / "run"
    s = Campaign(load_campaign(f), out, progress=False).run()
    c = s["controllers"]["hinf"]
    assert set(c["requirements"]) == {"overshoot_pct", "stability"}
    for name, st in c["requirements"].items():
        rp = st["replay"]
        assert rp["exit_code"] == 0, rp
        assert Path(rp["folder"], "hil.tlog").exists() and Path(rp["folder"], "summary.json").exists()
        assert rp["deviation"]["rate_rad_s"] <= 1e-9, (name, rp)
        assert rp["deviation"]["command"] <= 1e-9, (name, rp)
    assert c["replay_deviation_max"]["rate_rad_s"] <= 1e-9
    assert any(p.endswith("worst_hinf.png") for p in s["figures"])
