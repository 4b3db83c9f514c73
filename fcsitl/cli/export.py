"""``fcsitl export``: coefficient files → C99 (header, reference implementation, self-test)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..export.errors import ExportError
from ..export.options import SS_FORMS, TOL_U
from ._common import EXIT_USAGE, INTERRUPTED_MEANING, USAGE_MEANING, print_json

HELP = f"""\
Export controllers for embedded targets: for every coefficient FILE, write NAME.h (macros,
coefficients as static const arrays, state type, prototypes), NAME.c (the reference
implementation: init/reset/output/update/step, static memory only) and NAME_selftest.c (replays
a stored input sequence through the controller, including a stretch in saturation, and compares
each output with the float64 Python runtime). One pair of files (plus self-test) per controller.

realizations:
  ss    state space in well-conditioned coordinates (--ss-form auto: balanced when the controller
        is minimal, else modal), anti-windup gain transformed by the same similarity: the
        runtime's law exactly. The code stores A - I (delta form) so that integral-action
        poles near z = 1 keep full float32 precision.
  sos   single-input controllers only: a DF2T biquad cascade in CMSIS-DSP
        arm_biquad_cascade_df2T_f32 layout {{b0, b1, b2, a1, a2}} (feedback added, scipy's a1, a2
        negated), usable by CMSIS unchanged; the anti-windup gain is carried into the cascade's
        state (pState) coordinates and applied by NAME_update. In float32 the direct-form
        a1, a2 cannot hold poles at 1 - 1e-5 (the shipped H-inf/LSDP integral action): expect
        a refusal there; use ss, or sos with --double (arm_biquad_cascade_df2T_f64).

guard rails (the export refuses, naming the file and the check):
  the rounded realization or its anti-windup loop is unstable; the rounded coefficients move
  the frequency response by more than 1e-3 (float32); the response deviates from the float64
  runtime on the test sequence by more than --tol (default {TOL_U["float32"]:g} x actuator span
  for float32, {TOL_U["float64"]:g} x span with --double); NAME is not a valid C identifier.

names:
  one FILE: --prefix NAME, or METHOD_AXIS from the file; several FILEs: PREFIX_METHOD_AXIS
  (METHOD_AXIS without --prefix).

examples:
  fcsitl export hinf_pitch.json --target c -o build/ --prefix hinf_pitch
  fcsitl export hinf_pitch.json hinf_roll.json -o build/ --prefix joker --realization sos
  fcsitl export *.json -o build/ --report --run-selftest      # float32 error table, compiled check
  fcsitl export mu_roll.json --report                          # dry run: measure, write nothing
"""


#: this command's exit codes (the end of its --help)
EXIT_CODES = {
    0: "exported: the files written (listed on stderr) and, with --run-selftest, every self-test passed",
    1: "a C self-test failed (its line is printed; the files stay)",
    EXIT_USAGE: USAGE_MEANING,
    130: INTERRUPTED_MEANING,
}


#: one line for ``fcsitl --help``
SUMMARY = "export controllers as C99 (CMSIS-DSP compatible SOS or state space) with a self-test"


def register(sub) -> None:
    from ..export.build import CFLAGS

    p = sub.add_parser(
        "export",
        help=SUMMARY,
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="coefficient file(s) (fcsitl design output)")
    p.add_argument("--target", choices=("c",), default="c", help="output language (default: c, C99)")
    p.add_argument("-o", "--output", metavar="DIR", help="directory to write the files into (created)")
    p.add_argument("--prefix", metavar="NAME", help="C name (one FILE) or name prefix (several FILEs)")
    p.add_argument("--realization", choices=("ss", "sos"), default="ss", help="state space (default) or CMSIS-DSP SOS")
    p.add_argument(
        "--ss-form",
        choices=SS_FORMS,
        default="auto",
        help="state-space coordinates: auto (balanced, else modal), balanced, modal, or file (as written, "
        "not re-conditioned; for comparison)",
    )
    p.add_argument("--double", action="store_true", help="generate double instead of float (float32 by default)")
    p.add_argument(
        "--tol", type=float, metavar="U", help="max |u| error allowed against the float64 runtime, in actuator units"
    )
    p.add_argument(
        "--report", action="store_true", help="print the per-controller accuracy table (without -o: dry run)"
    )
    p.add_argument(
        "--run-selftest",
        action="store_true",
        help="compile the files with cc " + " ".join(CFLAGS) + " and run the self-tests",
    )
    p.add_argument("--cc", metavar="CC", help="C compiler for --run-selftest (default: $CC, cc, gcc, clang)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)


def _table(rows) -> str:
    head = (
        "name",
        "realization",
        "order",
        "inputs",
        "precision",
        "sat steps",
        "max|du|",
        "tol",
        "freq err",
        "C self-test",
    )
    lines = [head]
    for r in rows:
        st = r.get("selftest")
        lines.append(
            (
                r["name"],
                r["realization"],
                str(r["order"]),
                str(len(r["inputs"])),
                r["precision"],
                f"{r['selftest_saturated']}/{r['selftest_steps']}",
                f"{r['max_err_u']:.2e}",
                f"{r['tol_u']:.1e}",
                f"{r['freq_rel_err']:.1e}",
                "-" if st is None else f"{st['max_err_u']:.2e} {'PASS' if st['passed'] else 'FAIL'}",
            )
        )
    w = [max(len(row[i]) for row in lines) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w[i]) for i, c in enumerate(row)).rstrip() for row in lines)


def run(args) -> int:
    if args.output is None and not args.report:
        raise ExportError("give -o DIR to write the files (or --report for a dry run that writes nothing)")
    if args.run_selftest and args.output is None:
        raise ExportError("--run-selftest compiles the written files: give -o DIR")
    from ..export.build import compile_selftest, find_cc, run_selftest, write_files

    cc = None
    if args.run_selftest:
        cc = find_cc(args.cc)
        if cc is None:
            raise ExportError(
                f"no C compiler found ({args.cc or '$CC, cc, gcc, clang'}); install one or pass --cc, "
                "or drop --run-selftest"
            )
    import firmware_model.coeffs as schema

    from ..export.api import export_c

    coeffs = [schema.load(f) for f in args.files]
    exported = export_c(
        coeffs,
        prefix=args.prefix,
        realization=args.realization,
        ss_form=args.ss_form,
        precision="float64" if args.double else "float32",
        tol_u=args.tol,
    )
    rows, written, failed, binaries = [], [], [], []
    for e in exported:
        row = e.summary()
        row["selftest"] = None
        if args.output is not None:
            paths = write_files(e.files, args.output)
            written += [str(p) for p in paths]
            row["files"] = [str(p) for p in paths]
        if cc is not None:
            exe = compile_selftest(args.output, e.name, cc)
            binaries.append(str(exe))
            res = run_selftest(exe, e.name)
            row["selftest"] = res.as_dict()
            if not res.passed:
                failed.append(e.name)
        rows.append(row)
    summary = {
        "target": args.target,
        "outdir": args.output,
        "precision": "float64" if args.double else "float32",
        "files_written": written,
        "binaries_written": binaries,
        "controllers": rows,
        "selftest_failed": failed,
    }
    if args.json:
        print_json(summary)
    else:
        if args.report:
            print(_table(rows))
        for r in rows:
            if not args.report:
                print(f"{r['name']}: {r['realization']}, float error {r['max_err_u']:.2e} (limit {r['tol_u']:.1e})")
            if r["selftest"] is not None:
                print("  " + r["selftest"]["line"])
        if written:
            names = ", ".join(Path(w).name for w in written)
            print(f"wrote {len(written)} files to {args.output}: {names}", file=sys.stderr)
        if binaries:
            names = ", ".join(Path(b).name for b in binaries)
            print(f"compiled and left in {args.output}: {names} (the self-test binaries)", file=sys.stderr)
    if failed:
        print(f"fcsitl export: error: self-test failed for {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0
