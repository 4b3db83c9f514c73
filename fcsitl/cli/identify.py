"""``fcsitl identify``: a flight log with a frequency sweep -> an airframe file with honest uncertainty."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import FcsitlError
from ._common import print_json, progress

HELP = """\
Identify each swept axis's rate model K wn^2/(s^2 + 2 zeta wn s + wn^2) x servo x e^(-tau s)
from a flight LOG: the composite-window frequency response from the injected signal
(G = Gry/Gru, unbiased in closed loop), a CIFER-cost fit over the coherent band (coherence >=
0.6), multi-start, with Cramer-Rao bounds, insensitivities and correlations. With -o the result
is an airframe file in the schema design / sitl / campaign take (the base airframe's text with
the identified numbers, pm/pc/pk from the 95 % intervals and an [identification] table with
the provenance and the delay).

LOG: an fcsitl sitl run folder (its hil.tlog and plant.csv), a hil.tlog, a plant.csv (its
hil.tlog beside it), an ArduPilot DataFlash .bin (SIDS/SIDD/RATE) or a PX4 ULog .ulg. The
sweeps are found in the log (the SysID mode's channels / records); the longest sweep of each
axis is fitted, another sweep of the same axis (if any) is the held-out time-domain check.

Bad input (no sweep, too little coherence, a truncated or corrupt log, an unknown format) is
one line naming the file and what is missing, exit 2, nothing written. A fit outside CIFER's
guidelines (J > 100, a Cramer-Rao bound > 20 %, inseparable parameters) writes nothing either
unless --force, and then the file says so (identification.forced).

examples:
  fcsitl identify runs/sweep/                                  # report both axes
  fcsitl identify runs/sweep/hil.tlog --axis pitch -o myheli.toml --plots figs/
  fcsitl identify 00000042.BIN --airframe base.toml -o myheli.toml   # ArduPilot DataFlash
  fcsitl identify log.ulg --servo fit --json                   # PX4 ULog
"""

SUMMARY = "identify an airframe's rate dynamics from a sweep flight log (-> airframe file)"


def register(sub) -> None:
    p = sub.add_parser("identify", help=SUMMARY, description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="run folder, .tlog, plant.csv, DataFlash .bin or ULog .ulg")
    p.add_argument(
        "--axis",
        choices=("pitch", "roll", "both"),
        default="both",
        help="axes to identify (default both: every swept axis)",
    )
    p.add_argument("-o", "--output", metavar="TOML", help="write the identified airframe file")
    p.add_argument(
        "--airframe",
        metavar="A",
        default=None,
        help="base airframe: name or TOML (default joker3); its servo and weights",
    )
    p.add_argument(
        "--servo",
        choices=("auto", "first_order", "second_order", "ideal", "fit"),
        default="auto",
        help="servo in the model: the base airframe's first- or second-order servo, none, or a fitted "
        "first-order lag (auto: the run's scenario servo for a run folder, else first_order)",
    )
    p.add_argument("--plots", metavar="DIR", help="write bode_AXIS.png and timecheck_AXIS.png here")
    p.add_argument(
        "--force", action="store_true", help="write the airframe even outside the guidelines (marked forced)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def _servo(kind: str, af, axis: str, log: Path):
    from ..identify.fit import Servo

    if kind == "auto":
        kind = "first_order"
        summary = log / "summary.json" if log.is_dir() else None
        if summary is not None and summary.is_file():
            import json

            try:
                kind = json.loads(summary.read_text()).get("scenario", {}).get("servo", kind) or kind
            except (OSError, ValueError, AttributeError):
                pass
    a = af.axis(axis)
    if kind == "first_order":
        return Servo("first_order", bandwidth_rad_s=a.servo_bandwidth)
    if kind == "second_order":
        sv = af.plant.servo[axis]
        if sv.wn is None or sv.zeta is None:
            raise FcsitlError(
                f"{af.source}: no [plant.servo.{axis}] natural_frequency_rad_s / damping for a second-order servo"
            )
        return Servo("second_order", wn_rad_s=sv.wn, zeta=sv.zeta)
    return Servo(kind)


def identify(log: str, axes: tuple[str, ...], af, servo_kind: str, say) -> tuple[dict, list]:
    """Read, pick the segments, fit: ``({axis: AxisResult}, segments)``; IdentifyError on bad input."""
    from ..identify import pipeline, readers

    t0 = time.perf_counter()
    segs = readers.read(log)
    say(f"identify: {log}: {len(segs)} sweep(s) read in {time.perf_counter() - t0:.2f} s")
    results = {}
    for axis in axes:
        mine = [s for s in segs if s.axis == axis]
        if not mine:
            continue
        mine.sort(key=lambda s: -s.duration_s)
        seg = mine[0]
        t1 = time.perf_counter()
        try:
            res = pipeline.identify_segment(seg, _servo(servo_kind, af, axis, Path(log)))
        except ValueError as e:
            raise readers.IdentifyError(f"{log}: {axis} sweep {seg.index}: {e}") from None
        other = mine[1] if len(mine) > 1 else None
        res.check = pipeline.time_check(res.fit, other or seg, held_out=other is not None)
        f = res.fit
        say(
            f"identify: {axis}: sweep {seg.index} ({seg.duration_s:.1f} s, {seg.how}): J = {f.cost:.1f}, "
            f"{f.n_points} points {f.band_hz[0]:.2g}-{f.band_hz[1]:.2g} Hz, {time.perf_counter() - t1:.2f} s"
        )
        results[axis] = res
    if not results:
        found = ", ".join(sorted({s.axis for s in segs}))
        raise readers.IdentifyError(f"{log}: no sweep of {' or '.join(axes)} in this log (found: {found})")
    return results, segs


def run(args) -> int:
    from ..airframe import airframe_text as base_text
    from ..airframe import load_airframe
    from ..identify import airframe_out

    say = progress(args.quiet or args.json)
    af = load_airframe(args.airframe)
    axes = ("pitch", "roll") if args.axis == "both" else (args.axis,)
    if args.output and Path(args.output).exists() and Path(args.output).is_dir():
        raise FcsitlError(f"-o {args.output}: is a folder; give a file name")
    results, _segs = identify(args.log, axes, af, args.servo, say)
    problems = [f"{a}: {w}" for a, r in results.items() for w in r.fit.warnings]
    written = None
    if args.output:
        if problems and not args.force:
            raise FcsitlError(
                f"{args.log}: the fit is outside the guidelines, nothing written (--force writes it anyway): "
                + "; ".join(problems)
            )
        text = airframe_out.airframe_text(base_text(args.airframe), af.source, results, forced=problems)
        airframe_out.check_airframe(text, args.output)
        out = Path(args.output)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(out)
        written = str(out)
    figs = []
    if args.plots:
        from ..identify import figures

        d = Path(args.plots)
        d.mkdir(parents=True, exist_ok=True)
        for axis, res in results.items():
            figs.append(figures.bode(res, d / f"bode_{axis}.png"))
            if res.check is not None:
                figs.append(figures.time_check(res, d / f"timecheck_{axis}.png"))
    if args.json:
        print_json(
            {
                "log": args.log,
                "base_airframe": af.source,
                "axes": airframe_out.report(results),
                "acceptable": not problems,
                "warnings": problems,
                "output": written,
                "figures": figs,
            }
        )
        return 0
    _print(results, written, figs, problems)
    return 0


def _print(results: dict, written, figs, problems) -> None:
    out = sys.stdout
    for axis, res in results.items():
        f = res.fit
        out.write(f"{axis}: J = {f.cost:.1f} over {f.n_points} points, {f.band_hz[0]:.3g}-{f.band_hz[1]:.3g} Hz\n")
        out.write(f"  {'parameter':24s}{'value':>12s}{'95 % interval':>26s}{'CR %':>8s}{'insens %':>10s}\n")
        for name in f.names:
            lo, hi = f.ci95(name)
            out.write(
                f"  {name:24s}{f.value(name):12.5g}{f'[{lo:.5g}, {hi:.5g}]':>26s}{f.cr_pct(name):8.1f}{f.insens_pct(name):10.1f}\n"
            )
        if res.check is not None:
            kind = "held-out sweep" if res.check.held_out else "fitted sweep"
            out.write(f"  time-domain check ({kind}): TIC {res.check.tic:.3f}, R² {res.check.r2:.3f}\n")
    for p in problems:
        out.write(f"warning: {p}\n")
    for fpath in figs:
        out.write(f"figure {fpath}\n")
    if written:
        out.write(f"wrote {written}\n")
