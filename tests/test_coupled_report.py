"""The coupled-loop analysis's presentation (fcsitl/analysis/coupled/report.py) on a hand-made result.

The result dict below carries the numbers `fcsitl analyze --pair` printed for the shipped
H-infinity pair on 2026-12-25 (rounded where the text rounds them); the computation is tested in
test_coupled.py (slow), the figures in test_figures.py. Here only the text: what each line says
and where a missing or infinite number goes.
"""

from __future__ import annotations

import copy
import math

from fcsitl.analysis.coupled import comparison_markdown, format_report

DISK = {"alpha": 1.0164, "gain_margin": [0.3261, 3.0666], "phase_margin_deg": 53.878, "frequency_rad_s": 5.9094}
RES = {
    "controllers": {"roll": {"method": "hinf", "order": 4}, "pitch": {"method": "hinf", "order": 4}},
    "loop_rate_hz": 400.0,
    "mode": "rate",
    "plant": {
        "rotor": {"A_b": 0.0, "B_a": 0.0},
        "servo": "first_order",
        "gyro_latency_s": 0.0,
        "transport_delay_s": 0.0,
    },
    "stable": True,
    "spectral_radius": 0.9945141104487295,
    "marginal_poles_at_1": 0,
    "disk_margins": {
        "loop_at_a_time": {
            "pitch": DISK,
            "roll": {
                "alpha": 1.0685,
                "gain_margin": [0.3036, 3.2943],
                "phase_margin_deg": 56.228,
                "frequency_rad_s": 5.9652,
            },
        },
        "simultaneous": DISK,
    },
    "limits": {
        "coupling_scale": {"limit": 1.42935, "searched_to": 2.0, "A_b": -1.4375, "B_a": 1.4975},
        "servo": {
            "scale": 0.036718,
            "searched_to_scale": 0.03125,
            "bandwidth_rad_s": {"pitch": 2.2031, "roll": 2.2031},
        },
        "gyro_latency": {"latency_s": 0.16033, "gyro_samples": 320.67, "loop_periods": 64.133, "searched_to_s": 0.32},
    },
    "mu": {
        "upper": 1.70854,
        "peak_frequency_rad_s": 10.069,
        "lower": 1.5175,
        "margin": 0.58529,
        "margin_bounds": [0.58529, 0.65896],
        "blocks": [0] * 8,
    },
}


def test_the_report_says_each_result_on_its_line():
    lines = format_report(RES).splitlines()
    assert lines[0] == "coupled pair at 400 Hz (rate mode): pitch hinf (order 4), roll hinf (order 4)"
    assert lines[2] == "  MIMO stability stable (spectral radius 0.994514)"
    assert lines[3] == "  disk pitch     alpha 1.016: gain [0.3261, 3.067], phase ±53.9° at 5.909 rad/s"
    assert lines[5].startswith("  disk both      alpha 1.016")
    assert lines[6] == "  coupling limit 1.429 x typical (A_b -1.438, B_a 1.498)"
    assert lines[7] == "  servo limit    0.03672 x nominal (pitch 2.203 rad/s, roll 2.203 rad/s)"
    assert lines[8] == "  latency limit  160.3 ms (321 gyro samples, 64.1 loop periods)"
    assert lines[9] == (
        "  RS µ           upper 1.709 at 10.07 rad/s, lower 1.518 (8 real parameters; margin 0.5853, bounds [0.5853, 0.659])"
    )


def test_an_unstable_pair_stops_after_the_stability_line_and_missing_limits_say_so():
    bad = dict(RES, stable=False, spectral_radius=1.02)
    assert format_report(bad).splitlines()[-1] == "  MIMO stability UNSTABLE (spectral radius 1.020000)"
    none = copy.deepcopy(RES)
    none["limits"]["coupling_scale"]["limit"] = math.inf
    none["limits"]["gyro_latency"]["latency_s"] = math.inf
    none["limits"]["servo"]["scale"] = 0
    text = format_report(none)
    assert "coupling limit none found up to 2 x typical" in text
    assert "latency limit  none found up to 320 ms" in text
    assert "servo limit    none found down to 0.03125 x nominal" in text


def test_the_thesis_comparison_section_has_one_row_per_pair():
    md = comparison_markdown({"hinf": RES, "di": dict(RES, stable=False, spectral_radius=1.5)})
    rows = [ln for ln in md.splitlines() if ln.startswith(("| hinf pair", "| di pair"))]
    assert rows[0].startswith(
        "| hinf pair | yes | 1.016 | [0.326, 3.07] | ±53.9 | 1.429 | pitch 2.2, roll 2.2 | 160.3 |"
    )
    assert rows[1] == "| di pair | no (spectral radius 1.500000) | | | | | | |"
    assert md.startswith("## Beyond the design model: the coupled rotor plant\n")
