"""``fcsitl design``: synthesize, discretize and write one axis's coefficient file."""

from __future__ import annotations

import argparse
from pathlib import Path

from firmware_model.axes import AXES

from ..design.methods import METHODS, PID_STYLES
from ..errors import FcsitlError
from ._common import (
    EXIT_USAGE,
    INTERRUPTED_MEANING,
    USAGE_MEANING,
    add_airframe,
    collect_warnings,
    fmt,
    print_json,
    progress,
)

HELP = """\
Design a rate controller for one axis and write its coefficient file (JSON, schema in
docs/coefficient-file.md): the continuous controller, its Tustin discretization at the runtime
rate, an anti-windup observer gain, second-order sections and the design figures.

methods:
  hinf   H∞ mixed sensitivity S/KS; γ iteration from 10 down to 1 (tolerance 1e-3) as the
         thesis ran it, or --gamma G for the central controller at exactly G
  lsdp   Glover–McFarlane loop shaping with the airframe's W1/W2; γ = factor · γmin
  di     dynamic inversion with second-order desired dynamics and an attitude outer loop
  mu     µ-synthesis: three D-K iterations (complex µ in the D step, like dkit; --mu-mode
         mixed for mixed-µ D scalings), then a µ-K polish of a 6-state controller on the
         real-parameter robust-performance level: RP µ 0.986-0.989 pitch, 0.971-0.972 roll
         (thesis 0.975 / 0.966) in 2-3 s per axis. --thorough: eight D-K iterations with
         order candidates and a longer polish, 4-8x the time (0.975-0.976 / 0.968-0.969).
         --no-polish: D-K alone (the thorough iterations; stalls at RP µ 1.01 on pitch)

  pid    the PID rate law an autopilot flies, run by the firmware as its own law type (the
         file's 'law' section): --style px4 (PX4's RateControl: P, I on the error, D on the
         measured rate's filtered derivative, FF, the K multiplier, integrator limit and
         saturation-aware integration) or --style ardupilot (AC_HELI_PID: FF-dominant,
         target/error/derivative filters, IMAX, the ILMI leak, the limit flag). Gains tuned on
         the chosen plant sampled at the loop rate: px4 the largest K with GM >= 6 dB and
         PM >= 45 deg at PX4's default P:I:D; ardupilot FF first (1/g), then D, then P.
         docs/design.md, "PID baselines"

plants (--plant):
  design the thesis's rate model (default: every thesis number)
  flown  the plant the firmware drives: rate model × servo (--servo first_order|second_order,
         from the airframe) × Padé (--pade-order, default 2) of the transport delay
         (airframe.transport_delay_s), the computation delay and the hold's half period.
         H∞ and µ weigh the command with the airframe's wu_flown; H∞, LSDP and µ get the
         two-input form [rate_cmd, rate] with a reference model (--one-dof: off); DI gets an
         output-disturbance estimator (--no-integral: off). docs/design.md, "The flown plant"

examples:
  fcsitl design --method hinf --axis pitch -o hinf_pitch.json
  fcsitl design --method hinf --axis pitch --plant flown -o hinf_flown_pitch.json
  fcsitl design --method di --axis roll --plant flown --no-integral
  fcsitl design --method hinf --axis roll --gamma 1.2 --rate 1000
  fcsitl design --method lsdp --axis pitch --factor 1.05 --json
  fcsitl design --method mu --axis roll -o mu_roll.json
  fcsitl design --method mu --axis pitch --thorough --json
  fcsitl design --method pid --style px4 --axis pitch --plant flown -o pid_px4_pitch.json
  fcsitl design --method pid --style ardupilot --axis roll --plant flown
"""


#: this command's exit codes (the end of its --help)
EXIT_CODES = {
    0: "designed: the coefficient file written (or the report printed)",
    EXIT_USAGE: USAGE_MEANING
    + "; also a design the options make impossible (e.g. poles beyond Nyquist with --fast refuse)",
    130: INTERRUPTED_MEANING,
}


#: one line for ``fcsitl --help``
SUMMARY = "synthesize one axis's controller and write its coefficient file"


def register(sub) -> None:
    p = sub.add_parser(
        "design",
        help=SUMMARY,
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--method", choices=METHODS, required=True)
    p.add_argument("--axis", choices=AXES, required=True)
    p.add_argument("--style", choices=PID_STYLES, help="pid: whose rate law (default px4)")
    add_airframe(p)
    p.add_argument("--rate", type=float, metavar="HZ", help="runtime loop rate [Hz] (default: the airframe's, 400)")
    p.add_argument("--gamma", type=float, metavar="G", help="hinf: synthesize at this γ instead of iterating")
    p.add_argument("--factor", type=float, default=1.1, help="lsdp: γ = factor · γmin, > 1 (default 1.1, like ncfsyn)")
    p.add_argument("--prewarp", type=float, metavar="RAD_S", help="Tustin prewarp frequency [rad/s]")
    p.add_argument(
        "--fast",
        choices=("refuse", "keep", "residualize"),
        default=None,
        help="controller poles beyond the Nyquist frequency: refuse, keep (Tustin anyway) or "
        "residualize (default: refuse; for mu: keep, D-K controllers carry fast poles)",
    )
    p.add_argument("--order", type=int, metavar="N", help="reduce the controller to N states (balanced truncation)")
    p.add_argument(
        "--mu-mode",
        choices=("complex", "mixed"),
        default=None,
        help="mu: D step with real δ treated as complex (dkit) or mixed µ (D-G-K)",
    )
    p.add_argument("--max-iter", type=int, default=None, help="mu: maximum D-K iterations")
    p.add_argument(
        "--no-polish",
        action="store_true",
        help="mu: D-K iteration alone, without the final µ-K polish of a 6-state controller on the real-parameter RP level",
    )
    p.add_argument(
        "--thorough",
        action="store_true",
        help="mu: the longer search: 8 D-K iterations with order candidates, then a 25-round polish "
        "on 400 frequencies (4-8x the time; still order 6, judged by the same refined mixed-µ peak)",
    )
    p.add_argument(
        "--plant", choices=("design", "flown"), default="design", help="the plant designed on (default: design)"
    )
    p.add_argument(
        "--servo",
        choices=("first_order", "second_order"),
        default="first_order",
        help="flown: the servo model (first_order: axes.*.actuator; second_order: plant.servo.*)",
    )
    p.add_argument(
        "--pade-order", type=int, metavar="N", help="flown: order of the delay's Padé approximant (default 2)"
    )
    dof = p.add_mutually_exclusive_group()
    dof.add_argument(
        "--two-dof",
        dest="two_dof",
        action="store_true",
        default=None,
        help="hinf/lsdp/mu: the two-input form (default with --plant flown)",
    )
    dof.add_argument(
        "--one-dof", dest="two_dof", action="store_false", help="hinf/lsdp/mu: the one-input rate_error form"
    )
    integ = p.add_mutually_exclusive_group()
    integ.add_argument(
        "--integral",
        dest="integral",
        action="store_true",
        default=None,
        help="di: the output-disturbance estimator (default with --plant flown)",
    )
    integ.add_argument("--no-integral", dest="integral", action="store_false", help="di: the thesis's DI, no estimator")
    p.add_argument("-o", "--output", metavar="FILE", help="coefficient file to write (default: METHOD_AXIS.json)")
    p.add_argument("--no-analysis", action="store_true", help="skip the analysis of the designed loop")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr, and no γ-iteration table (hinf)")
    p.set_defaults(func=run)


def _without_gamma_steps(say):
    """``say`` without the γ iteration's per-step lines (the text output prints them as a table)."""

    def filtered(msg: str) -> None:
        if not msg.lstrip().startswith("γ = "):
            say(msg)

    return filtered


def _analysis(af, args, out, flown_spec, caught, say):
    """The analysis of the designed loop: on the flown plant for a flown rate design."""
    from ..analysis.summary import analyze_controller

    with collect_warnings(caught):
        if flown_spec is not None and args.method != "di":
            from ..analysis.flown import analyze_flown

            say(f"{args.axis}: nominal performance and transients on the flown plant")
            return analyze_flown(af.axis(args.axis), flown_spec, out.K, wu=out.details.get("wu"))
        return analyze_controller(af.axis(args.axis), out.K, args.method, robust=False, progress=say)


def run(args) -> int:
    import firmware_model.coeffs as schema

    say = progress(args.quiet)
    mu_options = {}
    if args.mu_mode:
        mu_options["mode"] = args.mu_mode
    if args.max_iter:
        mu_options["max_iter"] = args.max_iter
    if args.no_polish:
        mu_options["polish"] = False
    if args.method != "mu" and (mu_options or args.thorough):
        raise FcsitlError("--mu-mode, --max-iter, --no-polish and --thorough apply to --method mu only")
    if args.method != "hinf" and args.gamma is not None:
        raise FcsitlError("--gamma applies to --method hinf only")
    from ..airframe import load_airframe

    af = load_airframe(args.airframe)  # a bad --airframe is refused here too, before the heavy imports
    # python-control, slycot and the design code: after the option mistakes are refused
    from ..analysis.summary import json_summary
    from ..design.hinf import GammaTest, format_gamma_table
    from ..design.pipeline import design

    # the text output prints the γ iteration as one table at the end: no per-step progress lines then
    design_say = say if args.json or args.gamma is not None else _without_gamma_steps(say)
    with collect_warnings() as caught:
        out = design(
            args.method,
            args.axis,
            airframe=af,
            rate_hz=args.rate,
            gamma=args.gamma,
            factor=args.factor,
            prewarp_rad_s=args.prewarp,
            fast=args.fast,
            order=args.order,
            mu_options=mu_options or None,
            mu_thorough=args.thorough,
            progress=design_say,
            plant=args.plant,
            servo=args.servo,
            pade_order=args.pade_order,
            two_dof=args.two_dof,
            integral=args.integral,
            style=args.style,
        )
    tag = f"pid_{args.style or 'px4'}" if args.method == "pid" else args.method
    path = Path(args.output or f"{tag}_{args.axis}.json")
    schema.dump(out.doc, path)
    say(f"wrote {path} (order {out.K.nstates}, {out.doc['sample_rate_hz']:g} Hz, sha256 {out.doc['sha256'][:12]})")
    flown_spec = out.details.get("flown_spec")
    res = None if args.no_analysis else _analysis(af, args, out, flown_spec, caught, say)
    summary = (
        json_summary(args.method, args.axis, res, out.figures, str(path))
        if res
        else {
            "method": args.method,
            "axis": args.axis,
            "file": str(path),
            **{k: out.figures.get(k) for k in ("gamma", "emax", "order")},
        }
    )
    if flown_spec is not None:
        summary["plant"] = "flown"
        summary["flown"] = flown_spec.as_dict()
    if "reference" in out.details:
        summary["reference_model"] = out.details["reference"]
    if "gamma_iterations" in out.details:
        summary["gamma_iterations"] = out.details["gamma_iterations"]
    if "iterations" in out.details:
        summary["iterations"] = out.details["iterations"]
    summary["warnings"] = list(out.doc["provenance"]["warnings"])
    summary["warnings"] += [w for w in caught if w not in summary["warnings"]]
    if args.json:
        print_json(summary)
        return 0
    if "gamma_iterations" in out.details and args.gamma is None and not args.quiet:
        print(format_gamma_table([GammaTest(**t) for t in out.details["gamma_iterations"]]))
    print(f"{args.method} {args.axis}: order {out.K.nstates}, file {path}")
    for k in ("gamma", "gamma_opt", "emax", "gamma_min"):
        if k in out.figures:
            print(f"  {k:10s} {fmt(out.figures[k], '.6g')}")
    if res:
        if summary.get("np_peak") is not None:
            print(
                f"  NP peak    {fmt(summary['np_peak'], '.5g')} at {fmt(summary['np_peak_frequency_rad_s'], '.4g')} rad/s"
            )
        st = summary["step"]
        print(
            f"  step       overshoot {fmt(st['overshoot_pct'], '.3g')} %, settling (2 %) {fmt(st['settling_time_s'], '.3g')} s"
        )
    for w in summary["warnings"]:
        print(f"  warning: {w}")
    return 0
