"""A whole-number airframe key (the gyro latency in samples) is campaignable like any other."""

from __future__ import annotations

import numpy as np
import pytest
from test_campaign import campaign_file, table_dict

from fcsitl.airframe import load_airframe
from fcsitl.campaign.engine import Campaign
from fcsitl.campaign.params import CampaignError, parse_parameters, values_of
from fcsitl.campaign.spec import load_campaign
from fcsitl.design.cache import default_coefficient_files

KEY = "plant.sensor.latency_samples"


def test_whole_numbers_are_equally_likely_and_the_vertices_are_the_ends():
    u = np.linspace(0.0, 1.0, 3001)[:, None]
    U = np.hstack([u, u])
    V = values_of([0.0, 0.0], [2.0, 2.0], [True, False], U)
    np.testing.assert_array_equal(V[:, 1], u[:, 0] * 2.0)  # a continuous column is untouched
    assert set(V[:, 0]) == {0.0, 1.0, 2.0}
    assert V[0, 0] == 0.0 and V[-1, 0] == 2.0  # vertices: lo and hi
    counts = np.bincount(V[:, 0].astype(int))
    assert counts.min() >= 999 and counts.max() <= 1002  # a third each


def test_a_whole_number_key_parses_as_one_and_needs_a_whole_range():
    af = load_airframe()
    (p,) = parse_parameters({"airframe": {KEY: [0, 2]}}, af)
    assert p.integer and (p.lo, p.hi) == (0.0, 2.0)
    assert p.value(0.5) == 1.0 and p.value(1.0) == 2.0
    (q,) = parse_parameters({"airframe": {"axes.pitch.actuator.servo_bandwidth_rad_s": [20, 40]}}, af)
    assert not q.integer  # a float key stays continuous, even with a range of whole numbers
    with pytest.raises(CampaignError, match=r"plant\.sensor\.latency_samples.*whole number"):
        parse_parameters({"airframe": {KEY: [0, 1.5]}}, af)


@pytest.mark.slow
def test_a_campaign_flies_each_latency(tmp_path):
    hinf = default_coefficient_files(tmp_path / "coeffs", method="hinf")
    path = campaign_file(tmp_path, hinf, flights=10, chunk=8)
    text = path.read_text().replace("gyro_noise_rad_s = [0.0, 0.002]", f'airframe = {{ "{KEY}" = [0, 2] }}')
    path.write_text(text)
    out = tmp_path / "run"
    s = Campaign(load_campaign(path), out, progress=False).run()
    tab = table_dict(out)
    n = 2**4 + 10
    assert s["flights_per_controller"] == n and sorted(tab["flight"]) == list(range(n))
    lat = np.array(tab[f"airframe.{KEY}"], float)
    assert set(lat) == {0.0, 1.0, 2.0}  # whole numbers only, each of them flown
    # the latency is flown: flights that differ only by it (the vertices pair up) differ
    cols = [c for c in tab if c.startswith("req.") and c.endswith(".value")]
    assert cols
    other = ["delta.pitch.dm", "delta.pitch.dc", "delay_s"]
    assert all(c in tab for c in other), sorted(tab)
    key = {tuple(tab[c][i] for c in other): i for i in range(n) if lat[i] == 0.0 and i < 16}
    pairs = [(key[tuple(tab[c][i] for c in other)], i) for i in range(16) if lat[i] == 2.0]
    assert pairs
    assert any(any(tab[c][a] != tab[c][b] for c in cols) for a, b in pairs)
