"""fcsitl.design.musyn.report: the D-K iteration's text (presentation only)."""

from fcsitl.design.musyn.report import format_iterations, format_polish, format_row

ROW = {
    "iteration": 2,
    "controller_order": 28,
    "dscale_order": 24,
    "gamma": 1.4421,
    "peak_mu": 1.3831,
    "peak_mu_mixed": 1.3801,
    "peak_frequency_rad_s": 8.1234,
}


def test_format_row_names_orders_gamma_and_peaks():
    line = format_row(ROW, "complex")
    assert line == (
        "D-K iteration 2: controller order 28, total D-scale order 24, gamma achieved 1.442, "
        "peak mu 1.383 (complex; mixed-µ peak 1.38 at 8.12 rad/s)"
    )


def test_format_iterations_is_the_thesis_table():
    text = format_iterations([ROW, {**ROW, "iteration": 3, "peak_mu": 1.0312}], "complex")
    lines = text.splitlines()
    assert lines[0].startswith("D-K iteration summary (mode=complex: real parameters treated as complex")
    assert lines[1].split() == ["Iteration", "#", "2", "3"]
    assert lines[-1].split()[-2:] == ["1.383", "1.031"]
    assert format_iterations([ROW]).splitlines()[0].startswith("Iteration #")  # no mode: no title


def test_format_polish_says_before_after_and_the_verdict():
    info = {
        "order": 6,
        "objective_start": 1.0416,
        "objective": 0.9697,
        "mixed_peak_before": None,
        "mixed_peak_before_lower": 1.2598,
        "mixed_peak_after": 0.98910,
        "accepted": True,
    }
    assert format_polish(info) == (
        "µ-K polish: order 6, sampled RP level 1.042 -> 0.9697; refined mixed-µ peak ≥ 1.26 (D-K grid) -> 0.9891"
        " (accepted)"
    )
    info.update(mixed_peak_before=0.97, mixed_peak_after=0.98, accepted=False)
    assert format_polish(info).endswith("refined mixed-µ peak 0.97 -> 0.98 (rejected)")
