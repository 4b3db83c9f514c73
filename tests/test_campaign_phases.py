"""The campaign's phases after the flights: the searched worst cases flown again in one batch,
the SITL replays run concurrently, their figures only when the campaign draws figures."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_campaign import campaign_file, hinf  # noqa: F401 - fixture

from fcsitl.campaign.engine import Campaign
from fcsitl.campaign.report import fly_alone, fly_each
from fcsitl.campaign.spec import load_campaign
from fcsitl.requirements import scenario_windows


@pytest.mark.slow
def test_flights_flown_again_together_equal_each_flown_alone(tmp_path, hinf):  # noqa: F811
    """A flight's trajectory does not depend on the other flights of its batch: three worst-case
    candidates flown in one batch give each requirement's value bit for bit as flown alone."""
    spec = load_campaign(campaign_file(tmp_path, hinf))
    camp = Campaign(spec, tmp_path / "run", progress=False)
    camp.prepare()
    camp.write_state()
    ctx = camp.contexts["hinf"]
    windows = scenario_windows(camp.scn)
    V = camp.plan.values(0, 3)
    seeds = [int(s) for s in camp.plan.seeds[:3]]
    reqs = [r for r in camp.reqs if r.name in ("overshoot_pct", "settling_time_s", "stability")]
    together = fly_each(ctx, reqs, list(V), seeds, windows)
    for i, r in enumerate(reqs):
        e, rel = fly_alone(ctx, r, V[i], seeds[i], windows)
        assert together[i][1] == rel or (np.isinf(rel) and np.isinf(together[i][1]))
        np.testing.assert_array_equal(together[i][0]["value"], e["value"])


@pytest.mark.slow
def test_replays_run_concurrently_match_the_batch_and_draw_no_figures_when_off(tmp_path, hinf):  # noqa: F811
    """Search and replays on, figures off: every requirement's worst flight is replayed in the SITL
    (one replay per distinct flight), each replay is the batch's flight to the bit (deviation 0.0
    on the rates and the commands), and no replay draws its figures."""
    spec = load_campaign(campaign_file(tmp_path, hinf, flights=6, search=True, replay=True))
    out = tmp_path / "run"
    s = Campaign(spec, out, progress=False).run()
    reqs = s["controllers"]["hinf"]["requirements"]
    folders = set()
    for name, st in reqs.items():
        rp = st["replay"]
        assert rp["exit_code"] in (0, 3), (name, rp)  # flown to the end (3: a requirement failed)
        assert rp["deviation"]["rate_rad_s"] == 0.0 and rp["deviation"]["command"] == 0.0, (name, rp)
        assert rp["of"] in ("sampled", "searched")
        folders.add(rp["folder"])
    distinct = {
        (json.dumps(w["parameters"], sort_keys=True), w["seed"])
        for st in reqs.values()
        for w in [st["worst_searched"] if st["replay"]["of"] == "searched" else st["worst_sampled"]]
    }
    assert len(folders) == len(distinct)  # one replay per distinct flight
    replays = list((out / "replays" / "hinf").iterdir())
    assert len(replays) == len(distinct)
    assert not list((out / "replays").rglob("*.png"))  # [figures] enabled = false: none drawn
