"""Every figure kind drawn on a small case and inspected as matplotlib objects (not pixels): a
title, x and y labels with units, and a legend entry for each bound, advisory bound and limit
drawn (fcsitl.figures.audit); the cases a reader could misread (advisory bounds, flights that
never settle, panels with nothing to draw, the µ peak) say so."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from fcsitl import figures as fs
from fcsitl.plant.core import COLUMNS, write_csv


@pytest.fixture
def drawn(monkeypatch):
    """Every figure saved during the test: (file name, audit problems, texts, the figure's artists)."""
    out: list[dict] = []
    real = fs.save

    def capture(fig, target, **kw):
        texts = [t.get_text() for a in fig.axes for t in a.texts]
        legends = [
            t.get_text() for leg in [*fig.legends, *(a.get_legend() for a in fig.axes)] if leg for t in leg.get_texts()
        ]
        sup = fig._suptitle.get_text() if fig._suptitle is not None else ""
        titles = [sup] + [a.get_title(loc=k) for a in fig.axes for k in ("center", "left", "right")]
        lines = {a: [(ln.get_gid(), ln.get_label(), ln) for ln in a.lines] for a in fig.axes}
        out.append(
            {
                "name": getattr(target, "name", str(target)).rsplit("/", 1)[-1],
                "problems": fs.audit(fig),
                "texts": texts,
                "legend": legends,
                "titles": titles,
                "lines": lines,
            }
        )
        return real(fig, target, **kw)

    monkeypatch.setattr(fs, "save", capture)
    return out


def _assert_clean(figs):
    assert figs, "no figure drawn"
    for f in figs:
        assert f["problems"] == [], (f["name"], f["problems"])


# ------------------------------------------------------------------ the SITL flight's figures

SITL_SUMMARY = {
    "scenario": {"name": "default", "source": "shipped:default", "mode": "rate", "servo": "first_order"},
    "controllers": {"pitch": {"file": "/x/hinf_pitch.json", "method": "hinf"}},
    "open_loop": ["roll"],
    "axes": {
        "pitch": {
            "saturation_s": 0.0,
            "slew_limited_s": 0.015,
            "step": {
                "kind": "step",
                "time_s": 0.5,
                "amplitude": 0.2,
                "window_s": [0.5, 3.0],
                "overshoot_pct": 21.7,
                "settling_time_s": 1.35,
                "settling_band": 0.02,
            },
            "disturbance": {"time_s": 5.0, "amplitude": 0.1, "recovery_s": 0.73, "recovery_band": 0.1},
        }
    },
    "requirements": {
        "checks": [
            {"name": "overshoot_pct", "enforced": False, "axes": {"pitch": {"bound": 20.0, "value": 21.7}}},
            {"name": "settling_time_s", "enforced": True, "axes": {"pitch": {"bound": 2.0, "value": 1.35}}},
            {"name": "recovery_s", "enforced": False, "axes": {"pitch": {"bound": 1.0, "value": 0.73}}},
            {"name": "peak_actuator", "enforced": False, "axes": {"pitch": {"bound": 0.9, "value": 0.7}}},
            {
                "name": "stability",
                "enforced": True,
                "axes": {
                    a: {"bound": 1.0, "value": 0.6, "passed": True, "attitude_bound_rad": 0.8}
                    for a in ("pitch", "roll")
                },
            },
        ]
    },
}


def _flight(n=3200):
    t = np.arange(n) / 400.0
    d = np.zeros((n, len(COLUMNS)))
    c = {k: i for i, k in enumerate(COLUMNS)}
    d[:, c["k"]], d[:, c["t_s"]] = np.arange(n), t
    d[:, c["sp_pitch"]] = np.where((t >= 0.5) & (t < 3.0), 0.2, 0.0)
    d[:, c["rate_pitch"]] = d[:, c["sp_pitch"]] * (1 + 0.4 * np.exp(-t))
    d[:, c["u_pitch"]] = np.clip(10 * d[:, c["sp_pitch"]], -1, 1)
    d[:, c["defl_pitch"]] = np.clip(np.cumsum(np.diff(d[:, c["u_pitch"]], prepend=0.0)), -1, 1)
    return d


@pytest.mark.slow
def test_sitl_figures_say_advisory_draw_every_bound_and_report_slew(drawn, tmp_path):
    from fcsitl.sitl.plots import plot_flight

    plot_flight(
        list(COLUMNS),
        _flight(),
        tmp_path,
        limits={"pitch": (-1.0, 1.0), "roll": (-1.0, 1.0)},
        summary=SITL_SUMMARY,
        slew={"pitch": 20.0, "roll": 20.0},
        title="SITL default",
    )
    _assert_clean(drawn)
    response, actuators = drawn
    # the advisory overshoot bound is drawn and labelled as advisory, the enforced settling one not
    assert "overshoot bound 20 % (advisory)" in response["legend"]
    assert "settling bound 2 s after the step" in response["legend"]
    assert "overshoot 21.7 % > 20 % (advisory)" in response["texts"]
    kinds = {lab: gid for lines in response["lines"].values() for gid, lab, _ in lines}
    assert (
        kinds["overshoot bound 20 % (advisory)"] == "advisory" and kinds["settling bound 2 s after the step"] == "bound"
    )
    # the settling and recovery markers have legend entries; the attitude bound is drawn on a passing flight
    assert {"settling time (measured)", "recovery time (measured)", "divergence bound ±46 deg"} <= set(
        response["legend"]
    )
    assert "body rate (incl. disturbance)" in response["legend"]
    # the lower panel is the deflection rate, and the slew-limited time is reported beside saturation
    assert any("deflection rate [normalized/s]" in a.get_ylabel() for a in actuators["lines"])
    assert "slew-limited 0.015 s" in actuators["texts"] and "deflection-limited 0.000 s" in actuators["texts"]
    assert "slew limit ±20 /s" in actuators["legend"]


def test_slew_limited_time_counts_the_periods_at_the_limit():
    from fcsitl.sitl.metrics import slew_limited_s

    dt = 0.0025
    defl = np.array([0.0, 0.05, 0.10, 0.12, 0.12])  # two periods at 20 /s, one at 8 /s
    assert slew_limited_s(defl, dt, 20.0) == pytest.approx(2 * dt)
    assert slew_limited_s(defl, dt, None) is None  # an ideal servo: not reported


# ------------------------------------------------------------------ the campaign's figures


def _campaign(tmp_path):
    from fcsitl.airframe import load_airframe
    from fcsitl.campaign.params import parse_parameters
    from fcsitl.requirements import parse_requirements

    af = load_airframe()
    params = parse_parameters({"delay_s": [0.0, 0.006], "gyro_noise_rad_s": [0.0, 0.004]}, af)
    reqs = parse_requirements({"overshoot_pct": 20.0, "settling_time_s": 1.5, "saturation_s": 0.1}, defaults=False)
    rng = np.random.default_rng(3)
    n = 60
    delay = rng.uniform(0, 0.006, n)
    tab = {"delay_s": delay, "gyro_noise_rad_s": rng.uniform(0, 0.004, n)}
    values = {
        "overshoot_pct": 10 + 3000 * delay,
        "settling_time_s": np.where(delay > 0.004, np.inf, 0.8 + 100 * delay),  # some never settle
        "saturation_s": np.zeros(n),  # every flight the same value: |rho| = 0
    }
    hists, stats = {}, {}
    for r in reqs:
        v = values[r.name]
        ok = v <= r.bound("pitch")
        tab[f"req.{r.name}.value"], tab[f"req.{r.name}.passed"] = v, ok
        fin = v[np.isfinite(v)]
        lo, hi = fin.min(), fin.max()
        if hi <= lo:
            lo, hi = lo - 0.5, hi + 0.5  # as report.scan_results widens a single value
        edges = np.linspace(lo, hi, 61)
        hists[r.name] = (edges, np.histogram(fin, edges)[0], int((~np.isfinite(v)).sum()))
        stats[r.name] = {"passed": int(ok.sum()), "flights": n, "pass_ci95": [0.1, 0.9]}
    # the worst overshoot flight as replayed
    rep = tmp_path / "replays" / "hinf" / "overshoot_pct"
    rep.mkdir(parents=True)
    write_csv(rep / "plant.csv", _flight())
    stats["overshoot_pct"]["worst_sampled"] = {
        "value": float(values["overshoot_pct"].max()),
        "axis": "pitch",
        "parameters": {"delay_s": 0.006, "gyro_noise_rad_s": 0.001},
    }
    stats["overshoot_pct"]["replay"] = {"folder": str(rep), "of": "sampled", "deviation": {"rate_rad_s": 0.0}}
    camp = SimpleNamespace(
        out=tmp_path,
        reqs=reqs,
        params=params,
        spec=SimpleNamespace(name="campaign", seed=1),
        scn=SimpleNamespace(name="default", mode="rate"),
        plan=SimpleNamespace(n=n),
    )
    return camp, {"hinf": (tab, hists)}, {"controllers": {"hinf": {"requirements": stats}}}


@pytest.mark.slow
def test_campaign_figures_show_never_empty_and_degenerate_panels(drawn, tmp_path):
    from fcsitl.campaign.figures import campaign_figures

    camp, tables, summary = _campaign(tmp_path)
    paths = campaign_figures(camp, tables, summary)
    names = [p.rsplit("/", 1)[-1] for p in paths]
    assert names[:3] == ["hist_overshoot_pct.png", "hist_settling_time_s.png", "hist_saturation_s.png"]
    assert {
        "scatter_hinf.png",
        "sensitivity_hinf.png",
        "sensitivity_hinf_settling_time_s.png",
        "worst_hinf.png",
    } <= set(names)
    _assert_clean(drawn)
    by = {f["name"]: f for f in drawn}
    # no "campaign campaign" title; a y label on the histograms
    assert all("campaign campaign" not in t for f in drawn for t in f["titles"])
    settle = by["hist_settling_time_s.png"]
    n_never = int(np.isinf(tables["hinf"][0]["req.settling_time_s.value"]).sum())
    assert n_never > 0 and any(f"{n_never} never" in t for t in settle["titles"])
    assert "settling_time_s bound 1.5 s" in settle["legend"]
    sat = by["hist_saturation_s.png"]
    assert any("every one of the 60 finite flights: 0 s" in t for t in sat["texts"])
    scatter = by["scatter_hinf.png"]
    assert any("|ρ| = 0" in t for t in scatter["texts"])  # saturation: no parameter correlates
    assert {"pass", "fail"} <= set(scatter["legend"])
    worst = by["worst_hinf.png"]
    head = [t for t in worst["titles"] if t.startswith("worst overshoot_pct")][0]
    assert "bound 20 %" in head and "delay_s 0.006 s" in head and f"{values_max(tables):.4g} %" in head


def values_max(tables):
    return float(tables["hinf"][0]["req.overshoot_pct.value"].max())


# ------------------------------------------------------------------ analyze / reproduce figures


@pytest.mark.slow
def test_analysis_figures_have_titles_units_and_bound_legends(drawn, tmp_path):
    from fcsitl.analysis import plots

    w = np.logspace(-1, 3, 50)
    plots.plot_sensitivity(
        {"curves": {"w": w, "S": w / (1 + w), "inv_wp": 1 + 0 * w}}, "hinf pitch: " + "x" * 120, tmp_path / "s.png"
    )
    t = np.linspace(0, 3, 100)
    fam = [
        {"wn_pct": a, "zeta_pct": b, "stable": True, "t": t, "y": 1 - np.exp(-t), "u": np.exp(-t)}
        for a, b in ((0, 0), (30, -25))
    ]
    plots.plot_step_family(
        {"curves": {"family": fam}}, "hinf pitch", tmp_path / "f.png", limits=(-1.0, 1.0), step_amplitude=0.2
    )
    plots.plot_disturbance(
        {"curves": {"t": t, "dist_y": 0.1 * np.exp(-t)}}, "hinf pitch: 0.1 disturbance step", tmp_path / "d.png"
    )
    di = {
        k: {
            "wn_pct": 30,
            "zeta_pct": -25,
            "curves": {"t": t, "attitude": 1 - np.exp(-t), "rate": np.exp(-t), "rate_des": np.exp(-t)},
        }
        for k in ("nominal", "perturbed")
    }
    plots.plot_di(di, "di pitch: attitude step", tmp_path / "di.png")
    af = {
        "curves": {
            "t": t,
            "setpoint": 0 * t + 0.2,
            "y": 0.2 * (1 - np.exp(-t)),
            "u": np.exp(-t),
            "deflection": np.exp(-t),
        },
        "plant": {"deflection_limits": [-1.0, 1.0]},
        "scenario": {"mode": "rate", "name": "default"},
        "metrics": {"overshoot_pct": 0.0, "settling_time_s": 2.0, "peak_actuator": 1.0},
    }
    plots.plot_as_flown({"as_flown": af}, "hinf pitch: as flown", tmp_path / "a.png")
    _assert_clean(drawn)
    assert len(drawn) == 5
    # a long title is wrapped, never wider than the figure
    assert "\n" in [x for x in drawn[0]["titles"] if x.startswith("hinf pitch")][0]
    assert "deflection limits [-1, 1]" in drawn[1]["legend"]


@pytest.mark.slow
def test_mu_curve_passes_through_its_marked_peak(drawn, tmp_path):
    from fcsitl.analysis.robust import plot_mu

    w = np.logspace(-1, 2, 30)
    up = 0.6 / (1 + 400 * (np.log10(w) - 0.60) ** 2)  # a sharp peak between two grid points
    peak_w = 10**0.60
    res = {
        "curves": {
            "omega": w,
            "rs_upper": up,
            "rs_lower": up * 0.99,
            "rp_upper": up,
            "rp_lower": up * 0.99,
            "np": up / 2,
        },
        "rs": {"upper": 0.6, "peak_frequency_rad_s": peak_w},
        "rp": {"upper": 0.6, "peak_frequency_rad_s": peak_w},
    }
    assert up.max() < 0.6 - 1e-3  # the grid misses the peak
    plot_mu(res, tmp_path / "mu.png", title="hinf pitch: µ")
    _assert_clean(drawn)
    for lines in drawn[0]["lines"].values():
        upper = [ln for _gid, lab, ln in lines if "upper" in lab][0]
        assert max(upper.get_ydata()) == pytest.approx(0.6)  # the curve reaches the marker


def test_audit_reports_what_a_figure_lacks():
    plt = fs.pyplot()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    fs.hline(ax, 0.5, "bound", "a bound")
    problems = fs.audit(fig)
    plt.close(fig)
    assert "no title" in problems
    assert any("no x label" in p for p in problems) and any("no y label" in p for p in problems)
    assert any("'a bound' has no legend entry" in p for p in problems)
    json.dumps(problems)


@pytest.mark.slow
def test_coupled_pair_figures_keep_every_disk_margin_curve_visible(drawn, tmp_path):
    from fcsitl.analysis.coupled.figures import write_figures

    w = np.logspace(-1, 3, 40)
    disk = {"omega": w, "pitch": 0.8 + 0 * w, "roll": 1.2 + 0 * w, "simultaneous": 0.8 + 0 * w}  # pitch = both
    t = np.linspace(0, 2, 50)
    rate = np.stack([1 - np.exp(-t), 0.1 * np.exp(-t)], axis=1)
    steps = {"coupled": {"t": t, "pitch": {"rate": rate}, "roll": {"rate": rate}}}
    res = {"curves": {"disk": disk, "mu": {"omega": w, "upper": 0.5 + 0 * w}, "steps": steps}, "mu": {"lower": 0.49}}
    made = write_figures(res, tmp_path, tag="hinf_pair")
    assert [p.rsplit("/", 1)[-1] for p in made] == [
        "hinf_pair_disk_margins.png",
        "hinf_pair_mu.png",
        "hinf_pair_steps_coupling.png",
    ]
    _assert_clean(drawn)
    (lines,) = [v for v in drawn[0]["lines"].values()]
    by = {lab: ln for _gid, lab, ln in lines}
    both, pitch = by["both (simultaneous)"], by["pitch"]
    # the pitch curve equals "both" here: drawn on top of it, thinner, in another colour
    assert pitch.get_zorder() > both.get_zorder() and pitch.get_linewidth() < both.get_linewidth()
    assert pitch.get_color() != both.get_color()


@pytest.mark.slow
def test_flown_plant_figures_in_the_style(drawn, tmp_path):
    from fcsitl.analysis import flown_plots

    w = np.logspace(-1, 3, 30)
    loop = {"mag": 10 / w, "phase_deg": -90 - 0 * w, "crossover_rad_s": 10.0, "phase_margin_deg": 90.0}
    flown_plots.plot_loop_design_vs_flown({"omega": w, "design": loop, "flown": loop}, "hinf pitch", tmp_path / "l.png")
    t = np.linspace(0, 2, 40)
    curves = {"t": t, "setpoint": 0.2 + 0 * t, "y": 0.2 * (1 - np.exp(-t)), "deflection": np.exp(-t)}
    af = {"curves": curves, "predicted": {"curves": curves}, "plant": {"deflection_limits": [-1.0, 1.0]}}
    flown_plots.plot_predicted_vs_flown(af, "hinf pitch: predicted vs flown", tmp_path / "p.png")
    _assert_clean(drawn)
    assert "deflection limits [-1, 1]" in drawn[1]["legend"]


def test_tune_convergence_figure_in_the_style(drawn, tmp_path):
    """fcsitl tune's convergence figure: title, unit-labelled axes, a legend entry per curve (one
    outer iteration of three evaluations, its campaign's pass fraction on the right axis)."""
    from fcsitl.tune.report import convergence_figure

    state = {
        "evaluations": [{"objective": v} for v in (9.0, 4.0, 5.5)],
        "iterations": [{"evaluations": 3, "campaign": {"pass_fraction": 0.25}}],
    }
    convergence_figure(state, tmp_path / "convergence.png")
    _assert_clean(drawn)
    (f,) = drawn
    assert any("convergence" in t for t in f["titles"])
    assert {"evaluation", "best on its model set"} <= set(f["legend"])
    assert (tmp_path / "convergence.png").stat().st_size > 1000
