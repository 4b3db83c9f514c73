"""``fcsitl campaign``: clearance campaigns (thousands of flights, worst cases searched and replayed)."""

from __future__ import annotations

import argparse
import os
import sys
from datetime import UTC, datetime
from pathlib import Path

from ._common import EXIT_USAGE, INTERRUPTED_MEANING, USAGE_MEANING, warnings_as_lines

DESCRIPTION = """\
Fly every controller pair over the uncertain envelope: the box's vertices plus thousands of
Sobol / Latin-hypercube flights in the batch simulator (the same flights as the two-process
SITL, to 1e-9), check every requirement (overshoot, 2 % settling, disturbance recovery, peak
actuator, time in saturation, stability), search each requirement's worst case with
differential evolution, replay every worst case in the real SITL, and write summary.json,
the per-flight Parquet table and figures into --out. Results are written chunk by chunk:
Ctrl-C leaves a folder that --resume finishes. Schema of the campaign file: docs/campaign.md."""

EPILOG = """\
examples:
  fcsitl campaign                                   # shipped default: H-inf, LSDP, mu and DI pairs, 10 000 flights each
  fcsitl campaign clearance.toml --workers 2 --out runs/clearance
  fcsitl campaign clearance.toml --scheduler tcp://host:8786   # an existing Dask cluster
  fcsitl campaign --resume runs/clearance           # after a crash or Ctrl-C: finish, never redo a flight
  fcsitl campaign --controllers hinf_pitch.json,hinf_roll.json --flights 2000 --json"""


#: this command's exit codes (the end of its --help)
EXIT_CODES = {
    0: "the campaign ran (its verdicts are in summary.json)",
    1: "a run failure (a worker or the scheduler failed; every finished chunk is kept)",
    EXIT_USAGE: USAGE_MEANING + "; also --out on a finished campaign without --force (--resume finishes one)",
    130: INTERRUPTED_MEANING + ": every finished chunk is kept, --resume finishes",
}


#: one line for ``fcsitl --help``
SUMMARY = "clearance campaign: thousands of flights, worst cases searched and replayed in SITL"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "campaign",
        help=SUMMARY,
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", nargs="?", default=None, help="campaign TOML (default: the shipped default campaign)")
    p.add_argument("--out", default=None, metavar="DIR", help="campaign folder (default: runs/campaign-<time>-<name>)")
    p.add_argument("--force", action="store_true", help="replace the campaign in --out (refused otherwise, exit 2)")
    p.add_argument("--resume", default=None, metavar="DIR", help="finish the campaign in DIR (no file needed)")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="start a local Dask cluster of N workers")
    p.add_argument("--scheduler", default=None, metavar="ADDR", help="use the Dask scheduler at ADDR (tcp://host:port)")
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="with --scheduler: keep trying to reach it for S seconds before giving up (default 5)",
    )
    p.add_argument(
        "--controllers",
        default=None,
        metavar="F,F|M,M",
        help="override the pairs: two coefficient files (one pair) or method names (hinf,lsdp,mu,di)",
    )
    p.add_argument("--flights", type=int, default=None, metavar="N", help="sampled flights per pair (+ vertices)")
    p.add_argument("--chunk", type=int, default=None, metavar="N", help="flights per task (default 1000)")
    p.add_argument("--seed", type=int, default=None, help="campaign seed (sampling, noise, search)")
    p.add_argument("--sampling", choices=("sobol", "lhs"), default=None, help="quasi-random sampling of the box")
    p.add_argument("--no-search", action="store_true", help="skip the worst-case search")
    p.add_argument("--no-replay", action="store_true", help="skip the SITL replays of the worst cases")
    p.add_argument("--json", action="store_true", help="print summary.json on stdout")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def _overrides(spec, args, fail):
    from ..campaign.spec import METHODS

    if args.controllers:
        items = [s.strip() for s in args.controllers.split(",") if s.strip()]
        if not items:
            fail("--controllers: give two coefficient files or method names")
        for i in items:  # neither a method nor a file: say what is expected, and the nearest method
            if i not in METHODS and not Path(i).exists():  # the loader refuses the rest (not a regular file, ...)
                fail(
                    f"--controllers: {i!r} is neither a method name ({', '.join(METHODS)}) nor a file{_nearest(i, METHODS)}"
                )
        if all(i in METHODS for i in items):
            spec.controllers = {m: m for m in items}
        elif any(i in METHODS for i in items):
            fail("--controllers: give either method names or coefficient files, not a mix")
        else:
            spec.controllers = {"pair": [os.path.abspath(f) for f in items]}  # a symlink stays as named
    if args.flights is not None:
        if args.flights < 0:
            fail(f"--flights must be >= 0, got {args.flights}")
        spec.flights = args.flights
    if args.chunk is not None:
        if args.chunk < 1:
            fail(f"--chunk must be >= 1, got {args.chunk}")
        spec.chunk = args.chunk
    if args.seed is not None:
        if not 0 <= args.seed < 2**32:
            fail(f"--seed must be in [0, 2^32), got {args.seed}")
        spec.seed = args.seed
    if args.sampling:
        spec.sampling = args.sampling
    if args.no_search:
        spec.search = {**spec.search, "enabled": False}
    if args.no_replay:
        spec.replay = {**spec.replay, "enabled": False}
    return spec


#: what a campaign writes in its folder (``--force`` removes these, and nothing else, before a new one)
CAMPAIGN_ENTRIES = (
    "campaign.json",
    "plan.parquet",
    "summary.json",
    "results",
    "search",
    "replays",
    "figures",
    "controllers",
)


def clear_campaign(out: Path) -> None:
    """Remove the campaign in ``out`` (its own files and folders only) for ``--force``."""
    import shutil

    for name in CAMPAIGN_ENTRIES:
        p = out / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()


def _nearest(word: str, choices) -> str:
    """``'; did you mean hinf?'`` for the closest of ``choices`` (difflib), or nothing."""
    import difflib

    close = difflib.get_close_matches(word.lower(), list(choices), n=1, cutoff=0.5)
    return f"; did you mean {close[0]}?" if close else ""


class _Usage(Exception):
    pass


def run(args) -> int:
    from ..campaign.params import CampaignError

    def fail(msg):
        raise _Usage(msg)

    try:
        return _run(args, fail)
    except (_Usage, CampaignError) as e:
        print(f"fcsitl campaign: error: {e}", file=sys.stderr)
        return 2


def _run(args, fail) -> int:
    from ..campaign.engine import Campaign
    from ..campaign.spec import load_campaign, parse_campaign
    from ._common import print_json

    if args.workers is not None and args.workers < 1:
        fail(f"--workers must be >= 1, got {args.workers}")
    if args.workers and args.scheduler:
        fail("--workers and --scheduler exclude each other: start a local cluster or use an existing one")
    if not args.connect_timeout > 0:
        fail(f"--connect-timeout must be > 0 seconds, got {args.connect_timeout:g}")
    if args.resume:
        if args.file or args.controllers or args.flights is not None or args.chunk is not None or args.seed is not None:
            fail("--resume finishes the campaign as it was started: give no file and no overrides")
        if args.out and Path(args.out) != Path(args.resume):
            fail("--resume DIR is the campaign folder; --out is not needed")
        camp = Campaign(
            None,
            Path(args.resume),
            workers=args.workers,
            scheduler=args.scheduler,
            connect_timeout_s=args.connect_timeout,
            progress=not args.quiet,
            resume=True,
        )
    else:
        spec = load_campaign(args.file) if args.file else parse_campaign({}, "<default campaign>")
        spec = _overrides(spec, args, fail)
        if args.out:
            out = Path(args.out)
            if (out / "campaign.json").exists() and not args.force:
                if (out / "summary.json").exists():
                    fail(
                        f"--out {out}: a finished campaign is there (nothing left for --resume); choose another "
                        "folder, or --force to replace it"
                    )
                fail(
                    f"--out {out}: a campaign is already there; finish it with --resume {out} or choose another folder"
                )
            if (out / "campaign.json").exists():
                clear_campaign(out)
        else:
            stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
            out = Path("runs") / f"campaign-{stamp}-{spec.name}"
        camp = Campaign(
            spec,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            connect_timeout_s=args.connect_timeout,
            progress=not args.quiet,
        )
    try:
        with warnings_as_lines("campaign"):  # a design's or the batch's Python warnings: one line each, once
            summary = camp.run()
    except KeyboardInterrupt:
        print(
            f"fcsitl campaign: interrupted; every finished chunk is in {camp.out}; "
            f"'fcsitl campaign --resume {camp.out}' finishes it",
            file=sys.stderr,
        )
        return 130
    if args.json:
        print_json(summary)
    elif not args.quiet:
        _print_table(summary)
    return 0


def _print_table(summary: dict) -> None:
    who = "the campaign" if summary["name"] == "campaign" else f"campaign {summary['name']}"  # not "campaign campaign"
    print(f"{who}: {summary['flights_per_controller']} flights per pair -> {summary['out']}")
    for name, c in summary["controllers"].items():
        lo, hi = c["pass_ci95"]
        print(f"  {name}: {c['passed']}/{c['flights']} flights pass every requirement (95 % CI {lo:.4f}-{hi:.4f})")
        for r, st in c["requirements"].items():
            ws = st["worst_sampled"]
            srch = st.get("worst_searched")
            s_txt = f", searched {_val(srch['value'])}" if srch else ""
            dev = (st.get("replay") or {}).get("deviation") or {}
            r_txt = f", replay dev {dev.get('rate_rad_s')}" if dev else ""
            print(f"    {r:18s} pass {st['pass_fraction']:.4f}  worst sampled {_val(ws['value'])}{s_txt}{r_txt}")


def _val(v) -> str:
    """A worst value as printed: summary.json's null is a value that is not finite (never settles, diverged)."""
    return "not finite" if v is None else f"{v:.6g}"


__all__ = ["register", "run"]
