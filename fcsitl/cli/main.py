"""``fcsitl`` entry point.

Each subcommand lives in its own module under :mod:`fcsitl.cli` and exposes ``SUMMARY`` (its
one-line help) and ``register(subparsers)``, which adds its parser and sets ``func`` (called
with the parsed args, returning an exit code). User mistakes raise
:class:`fcsitl.errors.FcsitlError` (or the firmware's
:class:`~firmware_model.coeffs.CoefficientFileError`) and are printed as one line, without a
traceback, with exit code 2 (every exit code: :data:`fcsitl.cli._common.EXIT_CODES`, in each
command's --help).

Start-up: the command modules import only the standard library and small constants at module
level; the work (python-control, scipy, matplotlib, the plant, the firmware link) is imported
by the command that needs it when it runs. :func:`main` builds the full parser of the one
command on the command line only; the others are listed by their ``SUMMARY``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Iterable

from ..errors import FcsitlError
from ._common import EXIT_CODES, EXIT_USAGE, add_exit_codes

#: subcommand modules, in --help order
COMMANDS = (
    "design",
    "analyze",
    "reproduce",
    "reduce",
    "identify",
    "sitl",
    "campaign",
    "tune",
    "plant",
    "export",
    "keygen",
)

EPILOG = """\
typical session:
  fcsitl design --method hinf --axis pitch -o hinf_pitch.json   # synthesize + discretize
  fcsitl analyze hinf_pitch.json --plots plots/                  # NP / RS / RP, steps
  fcsitl reproduce --out thesis/                                 # every thesis number
  fcsitl sitl                                                    # fly the defaults in SITL
  fcsitl campaign --flights 2000                                 # clear them over the uncertainty
Every command takes --json for scripts and --help for its options and examples.
"""


def command_modules():
    for name in COMMANDS:
        try:
            yield name, importlib.import_module(f"fcsitl.cli.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"fcsitl.cli.{name}":
                continue  # subcommand not built into this version
            raise


class _VersionAction(argparse.Action):
    """``--version``: what argparse's ``action="version"`` prints, with the version read when it is
    asked for (reading the installed package's metadata cost every command's start-up ~15 ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(
            option_strings, dest=dest, default=default, nargs=0, help=help or "show program's version number and exit"
        )

    def __call__(self, parser, namespace, values, option_string=None):
        from .. import __version__

        print(f"fcsitl {__version__}")
        parser.exit()


def build_parser(full: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The ``fcsitl`` parser.

    Parameters
    ----------
    full : names of the commands whose parsers are built completely (their ``register``);
        the others get a bare entry with their one-line ``SUMMARY``, enough for
        ``fcsitl --help``. Default: every command.
    """
    wanted = None if full is None else set(full)
    p = argparse.ArgumentParser(
        prog="fcsitl",
        description="Robust rate-controller design for the Joker 3 helicopter and software-in-the-loop flight.",
        epilog=f"{EPILOG}\n{EXIT_CODES}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action=_VersionAction)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, mod in command_modules():
        if wanted is None or name in wanted or not hasattr(mod, "SUMMARY"):
            mod.register(sub)  # (a module without SUMMARY is registered in full: correct, only slower)
            if name in sub.choices:
                add_exit_codes(sub.choices[name], getattr(mod, "EXIT_CODES", None))
        else:
            sub.add_parser(name, help=mod.SUMMARY)
    return p


def _command_in(argv: list[str]) -> str | None:
    """The subcommand named on the command line (the first word that is not an option)."""
    for a in argv:
        if not a.startswith("-"):
            return a if a in COMMANDS else None
        if a == "--":
            return None
    return None


def _user_error_types() -> tuple[type[BaseException], ...]:
    """Exceptions whose message is for the user. The firmware's file error counts only when its
    module was imported (nothing else can have raised it), so start-up never imports it."""
    types: list[type[BaseException]] = [FcsitlError]
    coeffs = sys.modules.get("firmware_model.coeffs")
    if coeffs is not None:
        types.append(coeffs.CoefficientFileError)
    return tuple(types)


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:  # ^C while the command's modules import: one line, no traceback
        print("fcsitl: interrupted", file=sys.stderr)
        return 130


def _main(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    cmd = _command_in(argv)
    parser = build_parser(full=[cmd] if cmd else [])
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("fcsitl: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if not isinstance(e, _user_error_types()):
            raise
        msg = " ".join(str(e).split("\n"))  # one line, whatever the message
        print(f"fcsitl {args.command}: error: {msg}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
