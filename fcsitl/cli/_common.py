"""Helpers shared by the subcommands: JSON output, progress on stderr, airframe option."""

from __future__ import annotations

import json
import math
import sys

import numpy as np


def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return _clean(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, complex):
        return [x.real, x.imag]
    return x


def dumps(obj) -> str:
    """JSON text of ``obj`` (numpy converted; inf as the string "inf", NaN as null)."""
    return json.dumps(_clean(obj), indent=1, allow_nan=False)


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
