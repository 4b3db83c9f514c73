"""The SITL figures (fcsitl/sitl/plots.py): drawn from a run folder, titled, annotated, atomic."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fcsitl.plant import protocol
from fcsitl.plant.core import COLUMNS, write_csv
from fcsitl.sitl.plots import plot_flight, render_run_figures, title_of

SUMMARY = {
    "scenario": {"name": "default", "source": "shipped:default", "mode": "rate", "servo": "first_order"},
    "controllers": {"pitch": {"file": "/x/mu_pitch.json", "method": "mu"}},
    "open_loop": ["roll"],
    "actuator_limits": {a: {"min": -1.0, "max": 1.0, "rate_limit_per_s": 20.0} for a in ("pitch", "roll")},
    "axes": {
        "pitch": {
            "step": {
                "kind": "step",
                "time_s": 0.5,
                "amplitude": 0.2,
                "window_s": [0.5, 3.0],
                "overshoot_pct": 44.3,
                "settling_time_s": 1.32,
                "settling_band": 0.02,
            },
            "disturbance": {"time_s": 5.0, "amplitude": 0.1, "recovery_s": None, "recovery_band": 0.1},
        }
    },
    "requirements": {
        "checks": [
            {"name": "overshoot_pct", "axes": {"pitch": {"bound": 20.0, "value": 44.3, "passed": False}}},
            {"name": "recovery_s", "axes": {"pitch": {"bound": 1.0, "value": None, "passed": False}}},
        ]
    },
    "files": {},
}


def flight(n=3200):
    t = np.arange(n) / 400.0
    d = np.zeros((n, len(COLUMNS)))
    c = {k: i for i, k in enumerate(COLUMNS)}
    d[:, c["k"]], d[:, c["t_s"]] = np.arange(n), t
    d[:, c["sp_pitch"]] = np.where((t >= 0.5) & (t < 3.0), 0.2, 0.0)
    d[:, c["rate_pitch"]] = d[:, c["sp_pitch"]] * (1 + 0.4 * np.exp(-t))
    d[:, c["u_pitch"]] = np.clip(10 * d[:, c["sp_pitch"]], -1, 1)
    d[:, c["defl_pitch"]] = d[:, c["u_pitch"]]
    return d


def test_title_names_the_controller_files_and_the_scenario():
    assert title_of(SUMMARY) == "SITL default (shipped:default): pitch mu_pitch.json (mu), roll open loop"


@pytest.mark.slow
def test_a_run_folders_figures_are_drawn_and_added_to_its_summary(tmp_path):
    write_csv(tmp_path / protocol.PLANT_CSV, flight())
    (tmp_path / protocol.SUMMARY).write_text(json.dumps(SUMMARY))
    s = render_run_figures(tmp_path, dict(SUMMARY))
    assert s["figures"] == {"state": "done", "files": [protocol.RESPONSE_PNG, protocol.ACTUATORS_PNG]}
    assert json.loads((tmp_path / protocol.SUMMARY).read_text()) == s
    for name in (protocol.RESPONSE_PNG, protocol.ACTUATORS_PNG):
        b = (tmp_path / name).read_bytes()
        assert b[:8] == b"\x89PNG\r\n\x1a\n" and b.endswith(b"IEND\xaeB`\x82")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [protocol.PLANT_CSV, protocol.SUMMARY, protocol.RESPONSE_PNG, protocol.ACTUATORS_PNG]
    )  # no temporary file left


def test_a_figure_that_fails_never_touches_the_rest(tmp_path):
    (tmp_path / protocol.SUMMARY).write_text(json.dumps(SUMMARY))
    s = render_run_figures(tmp_path, dict(SUMMARY))  # no plant.csv
    assert s["figures"]["state"] == "failed" and s["figures"]["files"] == []
    assert json.loads((tmp_path / protocol.SUMMARY).read_text())["figures"]["state"] == "failed"


def test_the_annotations_are_drawn(tmp_path, monkeypatch):
    """The overshoot, settling and recovery texts with their bounds, and the slew limit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    texts: list[str] = []
    real_savefig = plt.Figure.savefig

    def capture(fig, *a, **k):
        for ax in fig.axes:
            texts.extend(t.get_text() for t in ax.texts)
            texts.extend(ax.get_legend_handles_labels()[1])
        return real_savefig(fig, *a, **k)

    monkeypatch.setattr(plt.Figure, "savefig", capture)
    # a diverged pitch axis too: the attitude bound it crossed is drawn (a flight's stability check)
    diverged = {"bound": 1.0, "value": 1.6, "passed": False, "attitude_bound_rad": 0.8}
    checks = [*SUMMARY["requirements"]["checks"], {"name": "stability", "axes": {"pitch": diverged}}]
    plot_flight(
        list(COLUMNS),
        flight(),
        tmp_path,
        limits={"pitch": (-1, 1), "roll": (-1, 1)},
        summary={**SUMMARY, "requirements": {"checks": checks}},
        slew={"pitch": 20.0, "roll": 20.0},
    )
    assert "overshoot 44.3 % > 20 %" in texts  # the bound missed (enforced: no advisory word)
    assert "settled 1.32 s" in texts  # (no settling requirement in this summary: no bound shown)
    assert "not recovered (<= 1 s)" in texts
    assert "overshoot bound 20 %" in texts and "slew limit ±20 /s" in texts
    assert "divergence bound ±46 deg" in texts  # 0.8 rad
