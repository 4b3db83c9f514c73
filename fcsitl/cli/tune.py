"""``fcsitl tune``: tune a controller pair until the clearance campaign passes (docs/tune.md)."""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path

from ._common import EXIT_USAGE, INTERRUPTED_MEANING, USAGE_MEANING, warnings_as_lines

DESCRIPTION = """\
Tune a controller pair on the campaign's envelope and requirements (the systune / CONDUIT
pattern): minimise, over the tunables of the campaign file's [tune] table, the requirements'
violations on a model set of flights (the nominal and the box's vertices) plus hard-constraint
penalties (linear stability, deflection-limit hits) and a small actuator term (Nelder-Mead on
the unit box); then fly a campaign of the best pair, add its worst failing flights to the model
set and tune again, until a campaign finds no failing flight where the requirement is feasible
or --max-outer iterations. Writes tune.json (every evaluation and iteration), the tuned pair's
coefficient files, summary.json and convergence.png into --out. Schema: docs/tune.md."""

EPILOG = """\
examples:
  fcsitl tune                                         # the shipped default campaign, pid px4
  fcsitl tune campaign.toml --method pid --style ardupilot --out runs/tune-pid
  fcsitl tune campaign.toml --max-outer 2 --flights 200 --json
  fcsitl tune --resume runs/tune-pid                  # continue an interrupted run"""

EXIT_CODES = {
    0: "the tuning ran (its verdict is in summary.json)",
    1: "a run failure (a campaign failed; tune.json keeps every finished iteration)",
    EXIT_USAGE: USAGE_MEANING + "; also --out on a finished run (choose another folder or --resume)",
    130: INTERRUPTED_MEANING + ": tune.json keeps every finished iteration, --resume continues",
}

SUMMARY = "tune a controller pair until the clearance campaign passes (model set grown by its worst cases)"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "tune",
        help=SUMMARY,
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "file",
        nargs="?",
        default=None,
        help="campaign TOML with a [tune] table (default: the shipped default campaign)",
    )
    p.add_argument("--method", default=None, help="the method tuned: pid (hinf, lsdp, mu: no tunables in this version)")
    p.add_argument("--style", default=None, help="pid: px4 or ardupilot")
    p.add_argument("--out", default=None, metavar="DIR", help="run folder (default: runs/tune-<time>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR from its tune.json")
    p.add_argument(
        "--max-outer",
        type=int,
        default=None,
        metavar="N",
        help="outer iterations at most (default [tune] max_outer, 4)",
    )
    p.add_argument("--flights", type=int, default=None, metavar="N", help="sampled flights of each outer campaign")
    p.add_argument(
        "--evaluations", type=int, default=None, metavar="N", help="objective evaluations per outer iteration"
    )
    p.add_argument("--json", action="store_true", help="print summary.json on stdout")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


class _Usage(Exception):
    pass


def run(args) -> int:
    from ..campaign.params import CampaignError
    from ..tune.spec import TuneError

    try:
        return _run(args)
    except (_Usage, CampaignError, TuneError) as e:
        print(f"fcsitl tune: error: {e}", file=sys.stderr)
        return 2


def _run(args) -> int:
    from ..tune.loop import Tuner
    from ..tune.report import summary_text
    from ..tune.spec import load_tune
    from ._common import print_json

    if args.max_outer is not None and not 1 <= args.max_outer <= 100:
        raise _Usage(f"--max-outer must be in [1, 100], got {args.max_outer}")
    if args.resume:
        if args.file or args.method or args.style or args.flights is not None or args.evaluations is not None:
            raise _Usage("--resume continues the run as it was started: give no file and no overrides but --max-outer")
        if args.out and Path(args.out) != Path(args.resume):
            raise _Usage("--resume DIR is the run folder; --out is not needed")
        tuner = Tuner(None, None, Path(args.resume), progress=not args.quiet, resume=True)
    else:
        camp, tune = load_tune(args.file, args.method, args.style)
        for name in ("flights", "evaluations"):
            v = getattr(args, name)
            if v is not None:
                if v < (0 if name == "flights" else 1):
                    raise _Usage(f"--{name} must be >= {0 if name == 'flights' else 1}, got {v}")
                setattr(tune, name, v)
        if args.out:
            out = Path(args.out)
            if (out / "tune.json").exists():
                raise _Usage(
                    f"--out {out}: a tuning run is already there; continue it with --resume {out} or choose another folder"
                )
        else:
            out = Path("runs") / f"tune-{datetime.now(UTC).strftime('%Y%m%d-%H%M%S')}-{tune.method}"
        tuner = Tuner(camp, tune, out, progress=not args.quiet)
    try:
        with warnings_as_lines("tune"):
            summary = tuner.run(args.max_outer)
    except KeyboardInterrupt:
        print(f"fcsitl tune: interrupted; 'fcsitl tune --resume {tuner.out}' continues", file=sys.stderr)
        return 130
    if args.json:
        print_json(summary)
    elif not args.quiet:
        print(summary_text(summary))
    return 0


__all__ = ["register", "run"]
