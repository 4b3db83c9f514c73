"""Helpers shared by the subcommands: JSON output, progress on stderr, airframe option.

Nothing here imports numpy or the design stack: every command module imports this one, and
``fcsitl --help`` must start instantly.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

#: the key under which :func:`dumps` lists the values JSON cannot hold (written as null)
NON_FINITE_KEY = "non_finite"
NON_FINITE_NOTE = (
    "JSON has no infinity or NaN: these values are written as null; 'inf' means never (a settling or "
    "recovery time that never came within the record) or unbounded (an unstable loop's norm)"
)

#: the exit codes of all ``fcsitl`` commands together (``fcsitl --help``; each command's --help
#: lists its own: the ``EXIT_CODES`` of its module, :func:`add_exit_codes`)
EXIT_CODES = """\
exit codes:
  0    done (sitl: the flight ran and every check passed)
  1    the command ran but its result failed (a SITL run without a complete flight, a C
       self-test failed); the reason is on stderr and, for sitl, in summary.json
  2    a user mistake: a bad option or a bad input file (unreadable, not a regular file, too
       large, not UTF-8, malformed, a wrong type or value), refused in one line on stderr naming
       the file and the key, before any output is written
  3, 4 sitl only: flown, but a requirement failed (3) or something interfered (4)
       (fcsitl sitl --help, docs/sitl.md)
  130  interrupted (Ctrl-C or SIGTERM)"""

#: exit code of a user mistake (one line on stderr, nothing written)
EXIT_USAGE = 2


#: the meaning of code 2 and 130, the same for every command
USAGE_MEANING = (
    "a user mistake: a bad option or a bad input file (unreadable, not a regular file, too large, not "
    "UTF-8, malformed, a wrong type or value), refused in one line on stderr naming the file and the key, "
    "before any output is written"
)
INTERRUPTED_MEANING = "interrupted (Ctrl-C or SIGTERM)"


def exit_codes_block(codes: dict[int, str], width: int = 88) -> str:
    """``exit codes:`` and one wrapped line per code (a command's own codes, for its --help)."""
    import textwrap

    lines = ["exit codes:"]
    for code, text in codes.items():
        lines.append(textwrap.fill(text, width, initial_indent=f"  {code:<5d}", subsequent_indent=" " * 7))
    return "\n".join(lines)


def add_exit_codes(parser, codes: dict[int, str] | None = None) -> None:
    """End a command parser's epilog with its own exit codes (``codes``: the command module's
    ``EXIT_CODES``; without them the codes every command shares: 0, 2, 130), unless the epilog
    already lists them."""
    ep = parser.epilog or ""
    if "exit codes" in ep:
        return
    table = codes or {0: "done", EXIT_USAGE: USAGE_MEANING, 130: INTERRUPTED_MEANING}
    block = exit_codes_block(table)
    parser.epilog = f"{ep}\n\n{block}" if ep else block


def _clean(x, path: str, found: dict[str, str]):
    if isinstance(x, dict):
        return {str(k): _clean(v, f"{path}.{k}" if path else str(k), found) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v, f"{path}[{i}]", found) for i, v in enumerate(x)]
    if hasattr(x, "tolist") and not isinstance(x, (str, bytes)):  # numpy arrays and scalars
        return _clean(x.tolist(), path, found)
    if isinstance(x, float) and not math.isfinite(x):
        found[path] = "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
        return None
    if isinstance(x, complex):
        return [_clean(x.real, f"{path}.real", found), _clean(x.imag, f"{path}.imag", found)]
    return x


def jsonable(obj) -> tuple[object, dict[str, str]]:
    """``(clean, non_finite)``: ``obj`` with numpy converted and every inf/NaN replaced by None.

    ``non_finite`` maps the path of each replaced value (``step.settling_time_s``,
    ``family[2].peak``) to ``"inf"``, ``"-inf"`` or ``"nan"``.
    """
    found: dict[str, str] = {}
    return _clean(obj, "", found), found


def dumps(obj) -> str:
    """Strict JSON text of ``obj`` (numpy converted, inf and NaN as null).

    When ``obj`` is a dict and some values were not finite, the object gets a ``non_finite``
    entry: ``{"note": ..., "values": {path: "inf" | "-inf" | "nan"}}``, so a reader can tell a
    settling time that never came (inf) from one that is missing.
    """
    clean, found = jsonable(obj)
    if found and isinstance(clean, dict):
        clean[NON_FINITE_KEY] = {"note": NON_FINITE_NOTE, "values": found}
    return json.dumps(clean, indent=1, allow_nan=False)


def print_json(obj) -> None:
    sys.stdout.write(dumps(obj) + "\n")
    sys.stdout.flush()


def progress(quiet: bool = False):
    """A progress callback writing to stderr (silent when ``quiet``)."""
    if quiet:
        return lambda s: None

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    return say


def add_airframe(p) -> None:
    p.add_argument(
        "--airframe",
        metavar="A",
        default=None,
        help="shipped airframe name or TOML file (default: joker3; see fcsitl/data/joker3.toml)",
    )


def fmt(x, spec=".4g") -> str:
    if x is None:
        return "—"
    if isinstance(x, float) and math.isinf(x):
        return "∞"
    try:
        return format(x, spec)
    except (TypeError, ValueError):
        return str(x)


@contextmanager
def collect_warnings(into: list[str] | None = None) -> Iterator[list[str]]:
    """Collect the Python warnings raised inside the block as plain messages (no source path).

    The commands report them as one ``warning:`` line each (or under ``warnings`` in --json)
    instead of Python's ``file:line: UserWarning: ...`` on stderr. Repeated messages are kept once.
    """
    found = [] if into is None else into
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield found
    for w in caught:
        msg = str(w.message)
        if msg not in found:
            found.append(msg)


@contextmanager
def warnings_as_lines(command: str, stream=None) -> Iterator[list[str]]:
    """Inside the block, each Python warning is printed at once as one line in the command's voice
    (``fcsitl campaign: warning: <message>``: no source path, no category), each message once; the
    messages are also collected in the list yielded (e.g. for --json)."""
    seen: list[str] = []

    def show(message, category, filename, lineno, file=None, line=None):
        msg = " ".join(str(message).split())
        if msg not in seen:
            seen.append(msg)
            print(f"fcsitl {command}: warning: {msg}", file=stream or sys.stderr, flush=True)

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        yield seen
