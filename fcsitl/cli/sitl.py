"""``fcsitl sitl``: fly coefficient files in software-in-the-loop (firmware + plant over MAVLink)."""

from __future__ import annotations

import argparse
import json
import sys

from firmware_model.link import can_options

from ..sitl.exitcodes import EXIT_INTERFERENCE, EXIT_INTERRUPTED, EXIT_REQUIREMENT, exit_code_table

DESCRIPTION = """\
Start the firmware runtime and the plant simulator as two processes (lockstep by default), arm
over the GCS link, fly the scenario, disarm and stop both, then judge the flight: the
scenario's requirements (overshoot, 2 % settling, disturbance recovery, peak actuator, time in
saturation, divergence) and anything that interfered (a disarm, a failsafe, setpoints or
parameter changes from elsewhere, stale answers). With no arguments: the shipped default
H-infinity pitch and roll controllers fly the default scenario (the thesis's rate-step and
disturbance tests; divergence enforced, the thesis's transient specs reported as advisory;
--scenario thesis enforces them). Writes hil.tlog + gcs.tlog,
plant.csv, response.png, actuators.png and summary.json into --out (default: a new folder
under runs/); docs/sitl.md."""

EXAMPLES = """\
examples:
  fcsitl sitl                                          # the shipped H-infinity pair, default scenario
  fcsitl sitl --scenario thesis                        # ... judged by the thesis's transient specs
  fcsitl sitl --coeffs mu_pitch.json,mu_roll.json --scenario perturbed --out runs/mu
  fcsitl sitl --coeffs hinf_pitch.json --open-loop roll   # roll without a controller, on purpose
  fcsitl sitl --scenario my.toml --seed 3 --loss 5        # with [requirements] in my.toml
  fcsitl sitl --json --quiet | jq .requirements.failed  # the verdict for a script
  fcsitl sitl --gcs udp:127.0.0.1:14550                # watch live in QGroundControl / MAVProxy

exit codes:
{codes}
"""


#: one line for ``fcsitl --help``
SUMMARY = "fly controllers in SITL: firmware + plant simulator over MAVLink"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sitl",
        help=SUMMARY,
        description=DESCRIPTION,
        epilog=EXAMPLES.format(codes=exit_code_table()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--coeffs",
        default=None,
        metavar="FILE,FILE",
        help="coefficient files (one per axis; default: design/load the shipped H-infinity pair)",
    )
    p.add_argument(
        "--open-loop",
        default=None,
        metavar="AXIS[,AXIS]",
        help="fly these axes without a controller on purpose (an axis without a coefficient file is refused "
        "otherwise); no requirement judges them",
    )
    p.add_argument("--scenario", default="default", metavar="FILE", help="scenario TOML (default: shipped default)")
    p.add_argument("--seed", type=int, default=0, help="seed of noise, turbulence and loss draws (default 0)")
    p.add_argument("--airframe", default=None, metavar="PATH", help="airframe TOML (default: shipped joker3)")
    p.add_argument("--loss", type=float, default=0.0, metavar="PCT", help="inject packet loss on the plant link [%%]")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default: runs/<time>-<scenario>)")
    p.add_argument("--force", action="store_true", help="replace the finished run in --out (refused otherwise, exit 2)")
    p.add_argument("--realtime", action="store_true", help="run in real time instead of lockstep")
    p.add_argument(
        "--no-dataflash",
        dest="dataflash",
        action="store_false",
        help="no flight.bin (the firmware's ArduPilot DataFlash log, written by default)",
    )
    p.add_argument(
        "--gcs",
        default=None,
        metavar="udp:HOST:PORT",
        help="also send telemetry to this ground station (QGroundControl, MAVProxy)",
    )
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing key (fcsitl keygen) for the firmware, the plant and this GCS link (docs/security.md)",
    )
    p.add_argument(
        "--timeout-ms",
        type=float,
        default=None,
        help="plant's lockstep answer time-out before a re-send, fixed [ms] (default: adapted to the "
        "measured round trip, at most 100 ms, doubled after each re-send)",
    )
    p.add_argument(
        "--figures",
        choices=("background", "wait", "none"),
        default="background",
        help="response.png and actuators.png after summary.json and the verdict: rendered by a detached "
        "process that adds them to summary.json when complete (default), before exiting (wait), or not",
    )
    g = p.add_argument_group("CAN actuator bus (docs/can.md)")
    g.add_argument(
        "--actuator-bus",
        choices=can_options.ACTUATOR_BUSES,
        default="mavlink",
        help="actuator commands over MAVLink HIL_ACTUATOR_CONTROLS (default) or DroneCAN "
        "ArrayCommand/Status (MAVLink still carries sensors and lockstep timing)",
    )
    g.add_argument(
        "--can-bus",
        default=None,
        metavar="SPEC",
        help="CAN bus for both processes (default: udp_multicast on a free port of this run, "
        "loopback only); e.g. socketcan:vcan0",
    )
    g.add_argument(
        "--can-log-format",
        choices=can_options.LOG_FORMATS,
        default="asc",
        help="frame logs firmware_can.FMT and plant_can.FMT in --out (default asc)",
    )
    g.add_argument(
        "--can-drop-every",
        type=int,
        default=0,
        metavar="K",
        help=f"fault injection: the firmware drops every K-th ArrayCommand frame (K >= {can_options.MIN_DROP_EVERY})",
    )
    g.add_argument(
        "--can-drop-status-every",
        type=int,
        default=0,
        metavar="K",
        help=f"fault injection: the plant drops every K-th servo Status frame (K >= {can_options.MIN_DROP_EVERY})",
    )
    g.add_argument(
        "--can-status-off-after",
        type=int,
        default=None,
        metavar="CYCLE",
        help="fault injection: the plant sends no servo Status from this cycle on (firmware failsafe)",
    )
    g.add_argument(
        "--can-wait-ms",
        type=float,
        default=None,
        metavar="MS",
        help="plant's wall-clock wait for the cycle's ArrayCommand after the MAVLink answer (default 5)",
    )
    g.add_argument(
        "--can-status-timeout",
        type=float,
        default=None,
        metavar="S",
        help="firmware: servo Status silence [s] that raises the failsafe (default 0.1)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--json", action="store_true", help="print summary.json on stdout (the verdict included)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..sitl.signals import stop_signals

    with stop_signals() as sig:  # before the heavy imports: a ^C in them waits, then stops the run in order
        with sig.deferred():
            from ..sitl.run import SitlOptions, run_sitl
        return _run(args, SitlOptions, run_sitl)


def _run(args, SitlOptions, run_sitl) -> int:

    coeffs = [c for c in args.coeffs.split(",") if c] if args.coeffs else None
    opts = SitlOptions(
        coeffs=coeffs,
        open_loop=[a.strip() for a in args.open_loop.split(",") if a.strip()] if args.open_loop else [],
        scenario=args.scenario,
        seed=args.seed,
        airframe=args.airframe,
        loss_pct=args.loss,
        out=args.out,
        force=args.force,
        realtime=args.realtime,
        dataflash=args.dataflash,
        gcs=args.gcs,
        progress=not args.quiet,
        timeout_ms=args.timeout_ms,
        figures=args.figures,
        signing_key=args.signing_key,
        actuator_bus=args.actuator_bus,
        can_bus=args.can_bus,
        can_log_format=args.can_log_format,
        can_drop_every=args.can_drop_every,
        can_drop_status_every=args.can_drop_status_every,
        can_wait_ms=args.can_wait_ms,
        can_status_timeout_s=args.can_status_timeout,
        can_status_off_after=args.can_status_off_after,
    )
    code, summary = run_sitl(opts)
    if args.json:
        print(json.dumps(summary, indent=1))
    if code != 0:  # one line: the error names every problem ("requirement failed: ...", "interference: ...")
        prefix = "" if code in (EXIT_REQUIREMENT, EXIT_INTERFERENCE, EXIT_INTERRUPTED) else "error: "
        print(f"fcsitl sitl: {prefix}{summary.get('error')}", file=sys.stderr)
    return code
