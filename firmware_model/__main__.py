"""``python -m firmware_model``: run the autopilot runtime (see docs/firmware.md)."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Sequence
from types import FrameType
from typing import TextIO

from .control.chain import MODE_ATTITUDE, MODE_RATE
from .control.setpoint import SCENARIOS
from .link import contract
from .link.can_options import STATUS_TIMEOUT_S, add_cli_arguments, config_from_args, wants_can_options
from .rtsched import DEFAULT_PRIORITY

EXAMPLES = """\
examples:
  python -m firmware_model --coeffs hinf_pitch.json,hinf_roll.json --stats-file fw_stats.json
  python -m firmware_model --coeffs hinf_pitch.json,hinf_roll.json --realtime --rate 400 --arm
  python -m firmware_model --coeffs hinf_pitch.json --gcs 127.0.0.1:14551 --gcs-peer 127.0.0.1:14550
  python -m firmware_model --coeffs hinf_pitch.json,hinf_roll.json --actuator-bus can --can-log fw_can.asc
  fcsitl keygen fw.key && python -m firmware_model --coeffs hinf_pitch.json --signing-key fw.key
  python -m firmware_model --coeffs hinf_pitch.json --duration 5 --json > fw_stats.json
  python -m firmware_model --coeffs hinf_pitch.json,hinf_roll.json --dataflash flight.bin

On start it prints 'READY hil=HOST:PORT gcs=HOST:PORT mode=... rate_hz=...'; the final
statistics go to --stats-file as JSON, and with --json to stdout too (then the event log
goes to stderr unless --log names a file). With --signing-key both links take only signed
MAVLink 2 frames and sign what they send (docs/security.md); a link on a non-loopback
address needs a key.

exit codes:
  0    stopped cleanly (signal, --duration)
  1    internal error (traceback on stderr; the stats file is still written)
  2    a user mistake: a bad option, coefficient file or parameter file (unreadable, not a
       regular file, too large, not UTF-8, malformed, a wrong type, more states than the
       documented maximum, a step that would overrun the loop period), refused in one line
       on stderr naming the file and the key, before a socket is opened
"""

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2


def _addr(default_port: int) -> Callable[[str], tuple[str, int]]:
    def parse(text: str) -> tuple[str, int]:
        try:
            return contract.parse_address(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    parse.__name__ = "HOST:PORT"
    return parse


def build_parser(can_options: bool = True) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m firmware_model",
        description="Fixed-rate autopilot runtime: loads coefficient files, speaks MAVLink (docs/firmware.md).",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--coeffs",
        action="append",
        required=True,
        metavar="FILE[,FILE]",
        help="coefficient file(s); comma-separated or repeated; each names its axis",
    )
    m = p.add_mutually_exclusive_group()
    m.add_argument(
        "--lockstep",
        dest="lockstep",
        action="store_true",
        default=True,
        help="plant owns time: one HIL_ACTUATOR_CONTROLS per HIL_SENSOR (default)",
    )
    m.add_argument(
        "--realtime", dest="lockstep", action="store_false", help="firmware owns time: monotonic deadline scheduler"
    )
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help="loop rate [Hz] (default: the files' sample_rate_hz; must match them)",
    )
    p.add_argument(
        "--hil",
        type=_addr(contract.HIL_PORT),
        default=(contract.HOST, contract.HIL_PORT),
        metavar="HOST:PORT",
        help=f"plant link bind address (default {contract.HOST}:{contract.HIL_PORT})",
    )
    p.add_argument(
        "--gcs",
        type=_addr(contract.GCS_PORT),
        default=(contract.HOST, contract.GCS_PORT),
        metavar="HOST:PORT",
        help=f"GCS link bind address (default {contract.HOST}:{contract.GCS_PORT})",
    )
    p.add_argument(
        "--gcs-peer",
        type=_addr(contract.GCS_PORT),
        action="append",
        default=[],
        metavar="HOST:PORT",
        help="push telemetry to this address too (repeatable)",
    )
    p.add_argument(
        "--hil-peer",
        type=_addr(contract.HIL_PORT),
        default=None,
        metavar="HOST:PORT",
        help="the plant's address: only it is heard on the plant link "
        "(default: the sender of the first accepted HIL_SENSOR, then fixed)",
    )
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing key (32 bytes, mode 0600; fcsitl keygen): refuse unsigned, wrongly signed "
        "and replayed frames on both links, sign everything sent",
    )
    p.add_argument(
        "--allow-unsigned-readonly",
        action="store_true",
        help="with --signing-key: still accept unsigned HEARTBEAT, PARAM_REQUEST_LIST/READ and FTP on the GCS "
        "link (read-only; commands, PARAM_SET and setpoints always need a signature)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="real time: run the loop under SCHED_FIFO at priority N (1..99; default 10, guarded by "
        "RLIMIT_RTTIME; 0: normal scheduling); refused by the system -> normal scheduling, logged",
    )
    p.add_argument("--params", default=None, metavar="FILE", help="parameter file (JSON) to load and store")
    p.add_argument("--mode", choices=("rate", "attitude"), default="attitude", help="initial FLT_MODE")
    p.add_argument("--scenario", choices=SCENARIOS, default="hold", help="built-in setpoint")
    p.add_argument("--arm", action="store_true", help="arm as soon as the plant link is healthy")
    p.add_argument("--no-anti-windup", action="store_true", help="ignore the files' anti_windup.L (for tests)")
    p.add_argument("--stats-file", default=None, metavar="PATH", help="write final statistics (JSON) on exit")
    p.add_argument(
        "--log", default=None, metavar="PATH|-", help="event log file; - is stdout (default stdout; stderr with --json)"
    )
    p.add_argument("--json", action="store_true", help="print the final statistics as JSON on stdout at exit")
    p.add_argument(
        "--dataflash",
        default=None,
        metavar="FILE",
        help="write an ArduPilot DataFlash log (.bin: PARM, MSG, ATT, RATE, PIDR/PIDP each cycle; "
        "written as FILE.tmp, renamed at exit)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop cleanly after this many wall-clock seconds",
    )
    if not can_options:
        return p
    add_cli_arguments(p)
    p.add_argument(
        "--can-drop-every",
        type=int,
        default=0,
        metavar="K",
        help="fault injection: drop every K-th CAN frame the firmware sends (K >= 3; default 0: never)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(wants_can_options(argv)).parse_args(argv)
    from .runtime import Config, Firmware, FirmwareError

    files = [f for item in args.coeffs for f in item.split(",") if f.strip()]
    can_cfg = None
    try:
        can_cfg = config_from_args(args)
    except ValueError as e:
        print(f"firmware_model: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    key = None
    if args.rt_priority is not None and not 0 <= args.rt_priority <= 99:
        print(f"firmware_model: error: --rt-priority must be 0..99, got {args.rt_priority}", file=sys.stderr)
        return EXIT_USAGE
    if args.allow_unsigned_readonly and args.signing_key is None:
        print("firmware_model: error: --allow-unsigned-readonly needs --signing-key FILE", file=sys.stderr)
        return EXIT_USAGE
    if args.signing_key is not None:
        from .link.signing import load_key

        try:
            key = load_key(args.signing_key)
        except FirmwareError as e:
            print(f"firmware_model: error: {e}", file=sys.stderr)
            return EXIT_USAGE
    out: TextIO
    if args.log is None:
        out = sys.stderr if args.json else sys.stdout
    elif args.log == "-":
        out = sys.stdout
    else:
        try:
            out = open(args.log, "a", buffering=1)
        except OSError as e:
            print(f"firmware_model: error: cannot open log file {args.log}: {e.strerror}", file=sys.stderr)
            return EXIT_USAGE

    def log(line: str) -> None:
        try:
            out.write(line + "\n")
            out.flush()
        except (OSError, ValueError):
            pass

    cfg = Config(
        coeff_files=[f.strip() for f in files],
        lockstep=args.lockstep,
        rate_hz=args.rate,
        hil=args.hil,
        gcs=args.gcs,
        gcs_peers=list(args.gcs_peer),
        params_file=args.params,
        mode=MODE_RATE if args.mode == "rate" else MODE_ATTITUDE,
        scenario=args.scenario,
        auto_arm=args.arm,
        stats_file=args.stats_file,
        duration_s=args.duration,
        anti_windup=not args.no_anti_windup,
        can_bus=can_cfg,
        can_log=args.can_log if can_cfg is not None else None,
        can_status_timeout_s=args.can_status_timeout if can_cfg is not None else STATUS_TIMEOUT_S,
        can_drop_every=args.can_drop_every if can_cfg is not None else 0,
        signing_key=key,
        allow_unsigned_readonly=args.allow_unsigned_readonly,
        hil_peer=args.hil_peer,
        dataflash=args.dataflash,
        rt_priority=DEFAULT_PRIORITY if args.rt_priority is None else args.rt_priority,
    )
    fw: Firmware | None = None
    stop_early: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if fw is None:
            stop_early.append(signum)
        else:
            fw.request_stop("signal")

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        fw = Firmware(cfg, log=log)
        fw.open()
    except FirmwareError as e:
        print(f"firmware_model: error: {e}", file=sys.stderr)
        if fw is not None:
            fw.close()
        return EXIT_USAGE
    if stop_early:
        fw.request_stop("signal")
    h, g = fw.hil_address, fw.gcs_address
    print(
        f"READY hil={h[0]}:{h[1]} gcs={g[0]}:{g[1]} mode={'lockstep' if cfg.lockstep else 'realtime'} "
        f"rate_hz={fw.rate_hz:g}",
        flush=True,
    )
    code = EXIT_OK
    try:
        fw.run()
    except Exception as e:  # noqa: BLE001 - report, still write stats and close
        fw.stop_reason = "error"
        print(f"firmware_model: internal error: {type(e).__name__}: {e}", file=sys.stderr)
        code = EXIT_INTERNAL
        import traceback

        traceback.print_exc()
    finally:
        fw.log(
            "stop",
            reason=fw.stop_reason,
            cycles=fw.counters.cycles,
            overruns=fw.counters.overruns,
            failsafes=fw.link.failsafes,
            comm_errors=fw.comm_errors(),
        )
        if cfg.stats_file:
            try:
                fw.write_stats(cfg.stats_file)
            except OSError as e:
                print(f"firmware_model: error: cannot write stats file {cfg.stats_file}: {e.strerror}", file=sys.stderr)
                code = code or EXIT_INTERNAL
        fw.close()
        if args.json:
            import json

            print(json.dumps(fw.stats(), indent=1), flush=True)
        if out not in (sys.stdout, sys.stderr):
            out.close()
    return code


if __name__ == "__main__":
    sys.exit(main())
