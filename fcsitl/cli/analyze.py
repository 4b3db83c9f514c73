"""``fcsitl analyze``: nominal performance, transients and (µ) robustness of a coefficient file.

Registering the command imports nothing heavy (``fcsitl --help`` stays instant); :func:`run`
imports the analysis (python-control, slycot) and :func:`write_plots` matplotlib.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from ..defaults import TYPICAL_COUPLING_KEY
from ..errors import FcsitlError
from ._common import EXIT_USAGE, INTERRUPTED_MEANING, USAGE_MEANING, add_airframe, fmt, print_json, progress

if TYPE_CHECKING:
    import control as ct

    import firmware_model.coeffs as schema

    from ..airframe import Airframe
    from ..scenario import Scenario

HELP = """\
Analyze the controller in a coefficient file against its airframe: nominal performance
‖[Wp S; Wu K S]‖∞, step response (overshoot, 2 % settling, rise), the thesis's perturbed family
(wn ±30 %, ζ ±25 %), rejection of a 0.1 disturbance step, and, for rate controllers, robust
stability and robust performance µ bounds (RS, RP) with the peak refined between grid points
and the robust-stability margin with its destabilizing (δm, δc, δk).

"As flown": the same step and disturbance metrics on the plant the SITL flies (the file's
discrete controller in the firmware's chain; servo lag, slew and deflection limits, delay and
sample-and-hold of the plant simulator), from one flight of --scenario (default: the one
`fcsitl sitl` flies) in the batch simulator, which equals a two-process SITL flight to 1e-9. The
other axis flies the shipped controller of the same method (H-infinity for µ files), designed
once and cached. The flight is repeated with an ideal servo to show how much of the difference
the servo makes. Definitions: fcsitl/requirements.py (the SITL verdict's); --no-as-flown skips it.

The airframe is the one recorded in the file unless --airframe is given.

With --pair PITCH.json,ROLL.json the two axes are analysed as one 2x2 MIMO loop on the
airframe's rotor-fuselage model with its servos and gyro path, exactly discretized at the loop
rate (docs/plant.md): MIMO stability, loop-at-a-time and simultaneous disk margins, the largest
rotor coupling, the smallest servo bandwidth and the largest gyro latency the pair tolerates,
and the µ of the coupled loop.

examples:
  fcsitl analyze hinf_pitch.json
  fcsitl analyze hinf_pitch.json --plots plots/ --json
  fcsitl analyze mu_pitch.json --no-robust --scenario my_scenario.toml
  fcsitl analyze --pair hinf_pitch.json,hinf_roll.json --plots plots/
  fcsitl analyze --pair hinf_pitch.json,hinf_roll.json --coupling-scale 1.0 --json
"""


#: this command's exit codes (the end of its --help)
EXIT_CODES = {
    0: "analysed: the report printed (and the figures written with --plots)",
    EXIT_USAGE: USAGE_MEANING,
    130: INTERRUPTED_MEANING,
}


#: one line for ``fcsitl --help``
SUMMARY = "NP / RS / RP and step metrics of a coefficient file"


def register(sub) -> None:
    p = sub.add_parser(
        "analyze",
        help=SUMMARY,
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", metavar="FILE", nargs="?", help="coefficient file written by fcsitl design")
    add_airframe(p)
    g = p.add_argument_group("coupled pair (docs/plant.md)")
    g.add_argument("--pair", metavar="PITCH,ROLL", help="two coefficient files, one per axis: analyse the 2x2 loop")
    g.add_argument("--coupling-scale", type=float, metavar="S", help="fly A_b, B_a = S x the typical coupling")
    g.add_argument(
        "--servo",
        choices=("first_order", "second_order", "ideal"),
        help="servo model (default: first_order, as a scenario's)",
    )
    g.add_argument(
        "--latency-samples",
        type=float,
        metavar="N",
        help="gyro latency [gyro samples], up to 100 ms (default: the airframe's)",
    )
    g.add_argument(
        "--delay-ms",
        type=float,
        default=0.0,
        metavar="MS",
        help="transport delay of the command, 0..100 [ms] (default 0)",
    )
    g.add_argument("--mode", choices=("rate", "attitude"), default="rate", help="loop analysed (default: rate)")
    p.add_argument("--plots", metavar="DIR", help="write PNG figures into DIR")
    p.add_argument("--no-robust", action="store_true", help="skip the µ analysis")
    p.add_argument(
        "--scenario",
        default="default",
        metavar="FILE",
        help="scenario of the as-flown flight (default: shipped default, as fcsitl sitl)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the as-flown flight's noise draws (default 0)")
    p.add_argument("--no-as-flown", action="store_true", help="skip the as-flown flight")
    p.add_argument(
        "--plant",
        choices=("design", "flown"),
        default=None,
        help="analyze on the thesis's design plant or on the flown plant (servo, delays, hold; RS/RP µ "
        "with the servo-bandwidth and delay blocks, and the sampled prediction beside the flight); "
        "default: the plant the file was designed on",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def controller_of(c: schema.Coefficients) -> ct.StateSpace:
    """The continuous controller of a coefficient file (:func:`fcsitl.design.coefffile.continuous_controller`)."""
    from ..design.coefffile import continuous_controller

    return continuous_controller(c)


def airframe_of(c: schema.Coefficients, override: str | None) -> Airframe:
    """The airframe ``c`` was designed for (``override``: a shipped name or TOML file instead)."""
    from ..airframe import load_airframe

    if override:
        return load_airframe(override)
    src = (c.doc.get("provenance") or {}).get("airframe_source") or c.doc["airframe"]
    if not isinstance(src, str):
        raise FcsitlError(f"{c.source}: 'provenance.airframe_source' must be a string; pass --airframe")
    try:
        return load_airframe(src.removeprefix("shipped:"))
    except FcsitlError as e:
        raise FcsitlError(f"{e}; pass --airframe to say which airframe {c.source} was designed for") from None


def write_plots(
    res: dict, method: str, axis: str, outdir: Path, source: str | None = None, limits: tuple | None = None
) -> list[str]:
    """The analysis figures of one controller into ``outdir``.

    ``source`` names the controller in every title (the coefficient file, or what designed it);
    ``limits`` are the axis's deflection limits, drawn on the actuator plots.
    """
    from ..analysis import plots

    outdir.mkdir(parents=True, exist_ok=True)
    made = []
    tag = f"{method}_{axis}"
    who = f"{method} {axis} ({source})" if source else f"{method} {axis}"
    if res["kind"] == "di":
        made.append(plots.plot_di(res, f"{who}: attitude step", outdir / f"{tag}_step.png"))
    elif res.get("plant") == "flown":
        from ..analysis import flown_plots

        made.append(
            flown_plots.plot_loop_design_vs_flown(
                res["loops"],
                f"{who}: loop on the design and the flown plant",
                outdir / f"{tag}_loop_design_vs_flown.png",
            )
        )
        if "predicted" in (res.get("as_flown") or {}):
            made.append(
                flown_plots.plot_predicted_vs_flown(
                    res["as_flown"], f"{who}: predicted and as flown", outdir / f"{tag}_predicted_vs_flown.png"
                )
            )
    else:
        made.append(plots.plot_sensitivity(res, f"{who}: sensitivity vs 1/Wp", outdir / f"{tag}_sensitivity.png"))
        flown = res.get("as_flown") or {}
        step = (flown.get("scenario") or {}).get("step")
        amp = abs(step["amplitude"]) if step and flown["scenario"]["mode"] == "rate" else 1.0
        made.append(
            plots.plot_step_family(
                res, f"{who}: rate step", outdir / f"{tag}_step_family.png", limits=limits, step_amplitude=amp
            )
        )
        made.append(plots.plot_disturbance(res, f"{who}: 0.1 disturbance step", outdir / f"{tag}_disturbance.png"))
        if "robust" in res:
            try:
                from ..analysis.robust import plot_mu
            except ImportError:  # a build without the µ tools: no µ figure
                pass
            else:
                made.append(plot_mu(res["robust"], outdir / f"{tag}_mu.png", title=f"{who}: µ bounds"))
    if "metrics" in res.get("as_flown", {}):
        made.append(plots.plot_as_flown(res, f"{who}: as flown", outdir / f"{tag}_as_flown.png"))
    return [str(p) for p in made]


def flown_spec_of(c: schema.Coefficients, af: Airframe, plant: str | None):
    """The flown plant to analyze ``c`` on (None: the design plant): ``--plant``, else the file's
    own (``provenance.design_inputs.plant``, its servo and Padé order), with the airframe's numbers."""
    di = (c.doc.get("provenance") or {}).get("design_inputs") or {}
    plant = plant or (di.get("plant") if di.get("plant") in ("design", "flown") else "design")
    if plant != "flown":
        return None
    from ..models.flown import DEFAULT_PADE_ORDER, flown_spec

    raw = di.get("flown")
    fl: dict = raw if isinstance(raw, dict) else {}
    servo = fl.get("servo", "first_order")
    order = fl.get("pade_order", DEFAULT_PADE_ORDER)
    return flown_spec(af, c.axis, servo=servo, pade_order=order, rate_hz=c.sample_rate_hz)


def analyze_file(c: schema.Coefficients, af: Airframe, spec, K, *, robust: bool, say) -> dict:
    """The analysis of ``c``: on the flown plant (``spec``) or the design plant; a flown DI file
    adds its RS µ with the servo and delay blocks."""
    from ..analysis.summary import analyze_controller

    axis = af.axis(c.axis)
    if spec is not None and c.method != "di" and c.input_names in (["rate_error"], ["rate_cmd", "rate"]):
        return analyze_on_flown(c, af, spec, K, robust=robust, say=say)
    res = analyze_controller(axis, K, c.method, robust=robust, progress=say)
    if spec is not None and res.get("kind") == "di" and robust:
        from ..analysis.flown import di_flown_robust
        from ..models.flown import flown_uncertainty

        unc = flown_uncertainty(af, c.axis, spec)
        say(f"{c.axis}: DI robust stability on the flown plant, blocks δm, δc, δk, {', '.join(unc.names)}")
        res["robust_flown"] = di_flown_robust(axis, spec, unc, K)
    return res


def analyze_on_flown(c: schema.Coefficients, af: Airframe, spec, K, *, robust: bool, say) -> dict:
    """A rate controller on the flown plant: :func:`fcsitl.analysis.flown.analyze_flown`, and RS/RP µ
    with the servo-bandwidth and delay blocks (:func:`fcsitl.analysis.flown.flown_robust`)."""
    from ..analysis.flown import analyze_flown, flown_robust, loop_frequency_responses
    from ..models.flown import flown_uncertainty

    ax = af.axis(c.axis)
    wu = ax.wu_flown if ax.wu_flown is not None else ax.wu
    say(f"{c.axis}: nominal performance and transients on the flown plant")
    res = analyze_flown(ax, spec, K, wu=wu)
    res["predicted"] = True
    fr = loop_frequency_responses(ax, spec, K)
    res["loops"] = fr
    res["bandwidth"] = {n: {k: fr[n][k] for k in ("crossover_rad_s", "phase_margin_deg")} for n in ("design", "flown")}
    if robust:
        unc = flown_uncertainty(af, c.axis, spec)
        say(f"{c.axis}: µ on the flown plant, blocks δm, δc, δk, {', '.join(unc.names)} and performance")
        rob = flown_robust(ax, spec, unc, K, wu=wu)
        res["robust_flown"] = rob
        for key in ("rs", "rp"):
            if key in rob:
                res[key] = rob[key]
    return res


def companion_method(method: str) -> str:
    """The method of the controller the other axis flies in the as-flown flight."""
    from ..design.methods import SHIPPED_METHODS

    return method if method in SHIPPED_METHODS else "hinf"


def as_flown_of(c: schema.Coefficients, af: Airframe, scn: Scenario, seed: int, res: dict, say) -> dict:
    """The as-flown flight of ``c`` (see HELP): the other axis's shipped controller from the cache."""
    import tempfile

    import firmware_model.coeffs as schema

    from ..asflown import as_flown, linear_columns
    from ..design.cache import default_coefficient_files

    if not schema.rates_match(c.sample_rate_hz, af.loop_rate_hz):
        return {
            "skipped": f"{c.source} is designed for {c.sample_rate_hz:g} Hz but the airframe's loop rate is "
            f"{af.loop_rate_hz:g} Hz: the SITL would refuse to fly it"
        }
    other = next(a for a in af.axes if a != c.axis)
    method = companion_method(c.method)
    with tempfile.TemporaryDirectory(prefix="fcsitl-asflown-") as d:
        files = default_coefficient_files(d, airframe=af, method=method, progress=say)
        companion = schema.load(files[other])
    say(f"{c.axis}: as-flown flight of scenario {scn.name!r} (batch simulator), and with an ideal servo")
    out = as_flown(c.axis, {c.axis: c, other: companion}, af, scn, seed=seed)
    out["other_axis"] = {"axis": other, "method": method, "controller": "shipped default (design cache)"}
    if res.get("kind") == "rate":
        out["linear"] = linear_columns(res, scn, c.axis)
    return out


#: largest transport delay and gyro latency --pair analyses [s]: each loop period of delay adds
#: two states to the discretized loop (400 Hz: 100 ms = 80 states); beyond, the bisections crawl
MAX_PAIR_DELAY_S = 0.1


def check_pair_options(args) -> None:
    """--coupling-scale, --latency-samples and --delay-ms: finite, and the delays within range."""
    import math

    for opt, v in (
        ("--coupling-scale", args.coupling_scale),
        ("--latency-samples", args.latency_samples),
        ("--delay-ms", args.delay_ms),
    ):
        if v is not None and not math.isfinite(v):
            raise FcsitlError(f"{opt} must be a finite number, got {v}")
    if args.latency_samples is not None and args.latency_samples < 0:
        raise FcsitlError(f"--latency-samples must be >= 0 gyro samples, got {args.latency_samples:g}")
    if not 0.0 <= args.delay_ms <= MAX_PAIR_DELAY_S * 1e3:
        raise FcsitlError(f"--delay-ms must be in [0, {MAX_PAIR_DELAY_S * 1e3:g}] ms, got {args.delay_ms:g}")


def run_pair(args) -> int:
    import firmware_model.coeffs as schema

    files = [f for f in args.pair.split(",") if f]
    if len(files) != 2:
        raise FcsitlError(f"--pair takes two coefficient files separated by a comma, got {args.pair!r}")
    check_pair_options(args)
    loaded = [schema.load(f) for f in files]
    af = airframe_of(loaded[0], args.airframe)
    if args.coupling_scale is not None and not any(af.plant.rotor.typical_coupling.values()):
        raise FcsitlError(
            f"--coupling-scale scales the typical coupling '{TYPICAL_COUPLING_KEY}' (A_b, B_a), which "
            f"{af.source or af.name} does not give (or gives as zero): there is nothing to scale"
        )
    sens = af.plant.sensor
    n_lat = sens.latency_samples if args.latency_samples is None else args.latency_samples
    if n_lat / sens.sample_rate_hz > MAX_PAIR_DELAY_S:
        which = (
            "--latency-samples" if args.latency_samples is not None else f"{af.source}: 'plant.sensor.latency_samples'"
        )
        raise FcsitlError(
            f"{which} = {n_lat:g} gyro samples at {sens.sample_rate_hz:g} Hz is {n_lat / sens.sample_rate_hz * 1e3:g} ms: "
            f"--pair analyses gyro latencies up to {MAX_PAIR_DELAY_S * 1e3:g} ms"
        )
    from ..analysis import coupled  # python-control and the µ code: after the user's mistakes are refused

    res = coupled.analyze_pair(
        af,
        loaded,
        coupling_scale=args.coupling_scale,
        servo=args.servo,
        latency_samples=args.latency_samples,
        delay_s=args.delay_ms * 1e-3,
        mode=args.mode,
        mu=not args.no_robust,
        steps=bool(args.plots),
        progress=progress(args.quiet),
    )
    if args.plots:
        res["plots"] = coupled.write_figures(res, args.plots, tag="_".join(f"{c.method}" for c in loaded[:1]) + "_pair")
    if args.json:
        print_json({k: v for k, v in res.items() if k != "curves"})
    else:
        print(coupled.format_report(res))
    return 0


def run(args) -> int:
    if args.pair:
        if args.file:
            raise FcsitlError("give either FILE or --pair PITCH,ROLL, not both")
        return run_pair(args)
    if not args.file:
        raise FcsitlError("give a coefficient FILE or --pair PITCH.json,ROLL.json")
    import firmware_model.coeffs as schema

    say = progress(args.quiet)
    c = schema.load(args.file)
    af = airframe_of(c, args.airframe)
    axis = af.axis(c.axis)
    scn = None
    if not args.no_as_flown:
        from firmware_model.link.contract import MAX_RATE_RAD_S

        from ..scenario import check_gyro_range, load_scenario

        scn = load_scenario(args.scenario)  # a bad --scenario fails before the analysis runs
        check_gyro_range(scn, MAX_RATE_RAD_S)  # noise the firmware's gyro validation would reject
    from ..analysis.summary import json_summary  # python-control: after the refusals

    K = controller_of(c)
    spec = flown_spec_of(c, af, args.plant)
    res = analyze_file(c, af, spec, K, robust=not args.no_robust, say=say)
    if scn is not None:
        res["as_flown"] = as_flown_of(c, af, scn, args.seed, res, say)
        if spec is not None and "predicted" in res and "curves" in res["as_flown"]:
            from ..analysis.flown import predict_flight

            res["as_flown"]["predicted"] = predict_flight(c, axis, spec, scn, res["as_flown"]["curves"])
    summary = json_summary(c.method, c.axis, res, c.doc.get("design"), args.file)
    if "as_flown" in res:
        from ..analysis.nominal import strip_curves

        summary["as_flown"] = strip_curves(res["as_flown"])
    if "robust_flown" in res:
        from ..analysis.nominal import strip_curves

        summary["plant"] = "flown"
        summary["flown"] = res.get("flown") or (spec.as_dict() if spec is not None else None)
        summary["robust_flown"] = strip_curves(res["robust_flown"])
    if "bandwidth" in res:
        summary["bandwidth"] = res["bandwidth"]
    if args.plots:
        limits = (axis.u_min, axis.u_max)
        summary["plots"] = write_plots(res, c.method, c.axis, Path(args.plots), source=args.file, limits=limits)
        say(f"wrote {len(summary['plots'])} figure(s) into {args.plots}")
    if args.json:
        print_json(summary)
        return 0
    print(f"{c.method} {c.axis} ({args.file}): order {c.order}, {c.sample_rate_hz:g} Hz")
    if summary.get("np_peak") is not None:
        print(
            f"  NP peak        {fmt(summary['np_peak'], '.5g')} at {fmt(summary['np_peak_frequency_rad_s'], '.4g')} rad/s"
        )
    st = summary["step"]
    print(
        f"  step           overshoot {fmt(st['overshoot_pct'], '.3g')} %, settling (2 %) {fmt(st['settling_time_s'], '.3g')} s, rise {fmt(st['rise_time_s'], '.3g')} s"
    )
    if "family" in summary:
        f = summary["family"]
        print(
            f"  family         all stable: {f['all_stable']}, worst overshoot {fmt(f['worst_overshoot_pct'], '.3g')} %, worst settling {fmt(f['worst_settling_time_s'], '.3g')} s"
        )
    if "disturbance" in summary:
        d = summary["disturbance"]
        print(f"  disturbance    0.1 step recovered (2 %) in {fmt(d['recovery_time_s'], '.3g')} s")
    if "perturbed" in summary:
        p = summary["perturbed"]
        print(
            f"  perturbed      wn {p['wn_pct']:+.0f} %, ζ {p['zeta_pct']:+.0f} %: overshoot {fmt(p['attitude']['overshoot_pct'], '.3g')} %, settling {fmt(p['attitude']['settling_time_s'], '.3g')} s, rate error {fmt(p['rate_tracking_error_max'], '.3g')} rad/s per rad"
        )
    for key, name in (("rs", "RS µ"), ("rp", "RP µ")):
        if key in summary:
            r = summary[key]
            print(
                f"  {name:14s} upper {fmt(r.get('upper'), '.4g')}, lower {fmt(r.get('lower'), '.4g')} at {fmt(r.get('peak_frequency_rad_s'), '.5g')} rad/s"
            )
            if key == "rs" and "margin" in r:
                print(f"  RS margin      {fmt(r['margin'], '.4g')} (worst δ = {r.get('worst_delta')})")
            note = (r.get("bounds_check") or {}).get("note")
            if note:
                print(f"  bounds check   {note}")
    print_flown(summary, c.method)
    if "as_flown" in summary:
        print_as_flown(summary["as_flown"])
    return 0


def print_flown(summary: dict, method: str) -> None:
    """The flown plant's lines of the text output: the loop on both plants, µ with the flown blocks."""
    if "bandwidth" in summary:
        b = summary["bandwidth"]
        print(
            f"  loop           crossover {fmt(b['design']['crossover_rad_s'], '.4g')} rad/s, phase margin "
            f"{fmt(b['design']['phase_margin_deg'], '.3g')}° on the design plant; {fmt(b['flown']['crossover_rad_s'], '.4g')} "
            f"rad/s, {fmt(b['flown']['phase_margin_deg'], '.3g')}° on the flown plant"
        )
    if "robust_flown" in summary:
        rf = summary["robust_flown"]
        if method == "di":
            rs = rf.get("rs") or {}
            print(
                f"  RS µ flown     upper {fmt(rs.get('upper'), '.4g')}, lower {fmt(rs.get('lower'), '.4g')} at "
                f"{fmt(rs.get('peak_frequency_rad_s'), '.5g')} rad/s"
                + ("" if rf.get("stable") else " (the loop is not nominally stable on the flown plant)")
            )
        print(
            f"  µ blocks       {', '.join(rf['blocks'])} (flown plant{'' if method == 'di' else '; performance block for RP'})"
        )


def print_as_flown(af: dict) -> None:
    """The as-flown block of the text output: linear model, ideal servo and flown plant side by side."""
    if "skipped" in af:
        print(f"  as flown       skipped: {af['skipped']}")
        return
    pl, sc, m = af["plant"], af["scenario"], af["metrics"]
    servo = (
        "ideal servo"
        if pl["servo"] == "ideal"
        else f"servo {fmt(pl['servo_bandwidth_rad_s'], '.3g')} rad/s, slew {fmt(pl['slew_limit_per_s'], '.3g')} /s"
    )
    lo, hi = pl["deflection_limits"]
    step = sc.get("step")
    dist = sc.get("disturbance")
    what = []
    if step:
        what.append(f"{step['amplitude']:g} step at {step['time_s']:g} s")
    if dist:
        what.append(f"{dist['amplitude']:g} disturbance at {dist['time_s']:g} s")
    print(
        f"  as flown       scenario {sc['name']!r} ({', '.join(what) or 'no step'}); {servo}, limits [{lo:g}, {hi:g}], "
        f"delay {pl['delay_s']:g} s, {pl['loop_rate_hz']:g} Hz"
    )
    lin = af.get("linear") or {}
    small = af.get("linear_range") or {}
    ideal = af.get("ideal_servo") or {}
    pred = af.get("predicted") or {}
    if pred:
        m = {
            **m,
            "peak_deflection": pred.get("peak_deflection_flown"),
            "peak_deflection_step": pred.get("peak_deflection_step_flown"),
        }
    cols = [("linear", lin), ("linear range", small), ("ideal servo", ideal), ("predicted", pred), ("as flown", m)]
    cols = [(n, d) for n, d in cols if d]
    print("  " + " " * 22 + "".join(f"{n:>14s}" for n, _ in cols))
    rows = (
        ("overshoot_pct", "overshoot %", ".3g"),
        ("settling_time_s", "settling (2 %) s", ".3g"),
        ("peak_deviation", "dist. peak", ".3g"),
        ("recovery_s", "recovery (10 %) s", ".3g"),
        ("peak_actuator", "peak command", ".3g"),
        ("saturation_s", "saturated s", ".3g"),
        *(
            (("peak_deflection_step", "step peak deflection", ".3g"), ("peak_deflection", "peak deflection", ".3g"))
            if pred
            else ()
        ),
    )
    for key, label, spec in rows:
        vals = []
        for name, d in cols:
            if key == "peak_actuator" and name in ("linear", "linear range"):
                v = d.get("peak_actuator_at_full_amplitude")  # the command the loop asks for
            elif key in ("peak_deviation", "saturation_s") and name == "linear range":
                v = None  # measured at 1 % amplitude: not comparable
            else:
                v = d.get(key)
            vals.append(f"{fmt(v, spec):>14s}")
        print(f"    {label:20s}{''.join(vals)}")
    st = af.get("stability")
    if st:
        verdict = "stable" if st["passed"] else "FAILS (" + ", ".join(st["reasons"]) + ")"
        print(
            f"    stability           {verdict}: flown loop's spectral radius {fmt(st['spectral_radius'], '.6f')} "
            f"(growth {fmt(st['linear_growth_rate_1_s'], '.3g')} 1/s), measured growth {fmt(st['growth_rate_1_s'], '.3g')} 1/s"
        )
    print(
        "    (linear: the design model"
        + (" (the file's: the flown plant with the Padé delay)" if pred else "")
        + "; linear range: the flown loop with an ideal servo and every event at "
        f"{fmt(small.get('amplitude_scale'), 'g')} of its size, its peak command scaled back; ideal servo: "
        "no servo lag or slew limit"
        + (
            "; predicted: the flown plant sampled exactly, linear, the scenario's steps and disturbance steps"
            if pred
            else ""
        )
        + ")"
    )
