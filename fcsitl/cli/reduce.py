"""``fcsitl reduce``: balanced-truncation order reduction of a coefficient file's controller."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import FcsitlError
from ._common import EXIT_USAGE, INTERRUPTED_MEANING, USAGE_MEANING, collect_warnings, print_json

HELP = """\
Reduce the continuous controller of a coefficient FILE to --order N states by balanced truncation
of its stable part (unstable or marginal poles, e.g. integral action, are kept exactly), then
recompute NP / RS / RP µ and the nominal rate-step metrics of the full and the reduced loop.

The reduction is refused (exit 2, no file written) when the reduced loop is unstable or N is
below the number of unstable/marginal poles. With -o OUT the reduced controller is discretized
at the file's sample rate and written as a new coefficient file (same axis, airframe, method;
the design section records the reduction and the µ figures).

A reduced controller that loses robust stability (RS µ >= 1 where the original had < 1: some
plant in the uncertainty set destabilizes it) is refused (exit 1, the numbers on stderr, no file
written) unless --allow-unstable, which writes it with a warning naming RS. One that loses robust
performance (RP µ >= 1 where the original had < 1) is reported with a warning on stderr (and
under "warnings" in --json); with --require-rp it is an error instead (exit 1, no file written). An --order at or above the file's order leaves the
controller unchanged, and the command says so.

examples:
  fcsitl reduce mu_pitch.json --order 8                # report only
  fcsitl reduce mu_pitch.json --order 8 -o mu8_pitch.json --require-rp
  fcsitl reduce hinf_roll.json --order 3 -o hinf3_roll.json --allow-unstable   # RS lost, written anyway
  fcsitl reduce mu_roll.json --order 6 --json
"""


#: this command's exit codes (the end of its --help)
EXIT_CODES = {
    0: "reduced: the figures reported (and the file written with -o)",
    1: "refused, nothing written: the reduced loop loses robust stability (RS µ >= 1 where the original had "
    "< 1) without --allow-unstable, or robust performance with --require-rp; the numbers are on stderr",
    EXIT_USAGE: USAGE_MEANING + "; also an unstable reduced loop or N below the unstable poles",
    130: INTERRUPTED_MEANING,
}


#: one line for ``fcsitl --help``
SUMMARY = "reduce a controller's order (balanced truncation) and re-check RS/RP µ and steps"


def register(sub) -> None:
    p = sub.add_parser(
        "reduce",
        help=SUMMARY,
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", metavar="FILE", help="coefficient file (fcsitl design output)")
    p.add_argument("--order", type=int, required=True, metavar="N", help="number of states of the reduced controller")
    p.add_argument("-o", "--output", metavar="OUT", help="write the reduced controller as a coefficient file")
    p.add_argument(
        "--require-rp",
        action="store_true",
        help="refuse (exit 1, nothing written) a reduced controller whose RP µ is not below 1",
    )
    p.add_argument(
        "--allow-unstable",
        action="store_true",
        help="write a reduced controller that is not robustly stable (RS µ >= 1) instead of refusing it "
        "(exit 1); it is reported with a warning",
    )
    p.add_argument("--airframe", metavar="A", default=None, help="airframe (default: the one the file names)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)


def reduce_file(path, order: int, airframe: str | None = None):
    """Core of the command: ``(coefficients, airframe, axis, K, K_r, report)``."""
    import firmware_model.coeffs as schema

    from ..design.reduce import reduce_controller, reduction_report
    from .analyze import airframe_of, controller_of

    c = schema.load(path)
    try:
        schema.require_form(c, schema.RATE_FORMS, "reduce (rate controllers only)")
        schema.refuse_law(c, "reduce")
    except schema.CoefficientFileError as e:
        raise FcsitlError(str(e)) from None
    af = airframe_of(c, airframe)
    axis = af.axis(c.axis)
    K = controller_of(c)
    Kr = reduce_controller(K, order, axis=axis)
    rep = reduction_report(axis, K, Kr)
    return c, af, axis, K, Kr, rep


def findings(file, order: int, rep: dict) -> tuple[list[str], list[str]]:
    """``(notes, warnings)`` about a reduction report: nothing to reduce; robust performance lost."""
    o, r = rep["original"], rep["reduced"]
    notes, warns = [], []
    if order >= o["order"]:
        notes.append(
            f"{file} has order {o['order']}: --order {order} leaves the controller unchanged (nothing to reduce)"
        )
    if rs_lost(rep):
        warns.append(
            f"the order-{r['order']} controller loses robust stability: RS µ {r['rs_mu']:.4f} >= 1 "
            f"(order {o['order']}: {o['rs_mu']:.4f})"
        )
    if not rep["rp_below_1"] and o["rp_mu"] < 1.0:
        warns.append(
            f"the order-{r['order']} controller loses robust performance: RP µ {r['rp_mu']:.4f} >= 1 "
            f"(order {o['order']}: {o['rp_mu']:.4f})"
        )
    return notes, warns


def rs_lost(rep: dict) -> bool:
    """True when the reduced loop is not robustly stable (RS µ >= 1) and the original was."""
    o, r = rep["original"], rep["reduced"]
    return "rs_mu" in r and r["rs_mu"] >= 1.0 and o.get("rs_mu", 0.0) < 1.0


def run(args) -> int:
    with collect_warnings() as raised:  # Python warnings of the design stack: one line each, below
        code, report = _run(args, raised)
    return code if report is None else report()


def _run(args, raised: list[str]):
    """``(exit code, None)`` when refused, else ``(0, a function printing the result)``."""
    c, af, axis, K, Kr, rep = reduce_file(args.file, args.order, args.airframe)
    notes, warns = findings(args.file, args.order, rep)
    r, o = rep["reduced"], rep["original"]
    if args.require_rp and not rep["rp_below_1"]:  # the check the user asked for failed: exit 1, not a mistake
        print(
            f"fcsitl reduce: error: --require-rp: the order-{r['order']} controller of {args.file} "
            f"has RP µ {r['rp_mu']:.4f} >= 1; no file written (choose a higher --order)",
            file=sys.stderr,
        )
        return 1, None
    if rs_lost(rep) and not args.allow_unstable:
        print(
            f"fcsitl reduce: error: the order-{r['order']} controller of {args.file} is not robustly stable: "
            f"RS µ {r['rs_mu']:.4f} >= 1 (order {o['order']}: {o['rs_mu']:.4f}), RP µ {r['rp_mu']:.4f} "
            f"(order {o['order']}: {o['rp_mu']:.4f}); no file written (choose a higher --order, or "
            "--allow-unstable to write it anyway)",
            file=sys.stderr,
        )
        return 1, None
    written = None
    if args.output:
        import firmware_model.coeffs as schema

        from ..design.pipeline import to_document

        design = dict(c.doc.get("design") or {})
        design["reduction"] = {
            "from_file": str(args.file),
            "from_sha256": c.sha256,
            "from_order": rep["original"]["order"],
            "order": rep["reduced"]["order"],
            "method": "balanced truncation of the stable part (unstable/marginal poles kept)",
            "np_peak": rep["reduced"]["np_peak"],
            "rs_mu": rep["reduced"]["rs_mu"],
            "rp_mu": rep["reduced"]["rp_mu"],
        }
        design.pop("order", None)
        design["order_synthesized"] = rep["original"]["order"]
        doc = to_document(
            c.method,
            axis,
            Kr,
            airframe=af,
            rate_hz=c.sample_rate_hz,
            prewarp_rad_s=(c.doc.get("discrete") or {}).get("prewarp_rad_s"),
            inputs=c.doc["inputs"],
            figures=design,
            design_inputs={"reduced_from": str(args.file), "order": args.order},
        ).doc
        written = str(schema.dump(doc, Path(args.output)))
    return 0, lambda: _report(args, axis, rep, notes, warns + [w for w in raised if w not in warns], written)


def _report(args, axis, rep: dict, notes: list[str], warns: list[str], written) -> int:
    """The notes and warnings on stderr (one line each), the result on stdout."""
    for n in notes:
        print(f"fcsitl reduce: note: {n}", file=sys.stderr)
    for w in warns:
        print(f"fcsitl reduce: warning: {w}", file=sys.stderr)
    if args.json:
        print_json(
            {
                "file": args.file,
                "axis": axis.name,
                "output": written,
                "unchanged": args.order >= rep["original"]["order"],
                "notes": notes,
                "warnings": warns,
                **rep,
            }
        )
        return 0
    o, r = rep["original"], rep["reduced"]
    out = sys.stdout
    out.write(f"{args.file}: {axis.name} controller, order {o['order']} -> {r['order']}\n")
    out.write(f"{'':14s}{'original':>12s}{'reduced':>12s}\n")
    for key, label in (("np_peak", "NP peak"), ("rs_mu", "RS µ"), ("rp_mu", "RP µ")):
        out.write(f"{label:14s}{o[key]:12.4f}{r[key]:12.4f}\n")
    for key, label in (("overshoot_pct", "overshoot %"), ("settling_time_s", "settling s")):
        out.write(f"{label:14s}{o['step'][key]:12.3f}{r['step'][key]:12.3f}\n")
    out.write("RP µ < 1: " + ("yes" if rep["rp_below_1"] else "NO") + "\n")
    if written:
        out.write(f"wrote {written}\n")
    return 0
