"""``fcsitl sitl --help`` and ``fcsitl plant --help`` teach: examples, --json and every exit code."""

from __future__ import annotations

import pytest

from fcsitl.plant import protocol
from fcsitl.sitl.exitcodes import EXIT_CODES


def _help(command: str) -> str:
    from fcsitl.cli.main import build_parser

    sub = next(a for a in build_parser(full=[command])._actions if a.dest == "command").choices[command]
    return sub.format_help()


@pytest.mark.parametrize("command", ["sitl", "plant"])
def test_help_has_examples_and_json(command):
    text = _help(command)
    assert "examples:" in text and "--json" in text
    assert text.count("exit codes:") == 1  # one table (not the generic one appended as well)


def test_sitl_help_lists_every_exit_code_with_its_meaning():
    text = " ".join(_help("sitl").split())
    for code, meaning in EXIT_CODES.items():
        assert f"{code} {' '.join(meaning.split())}" in text, code


def test_plant_help_lists_every_exit_code():
    text = _help("plant")
    for code in (protocol.EXIT_OK, protocol.EXIT_USAGE, *protocol.EXIT_REASONS):
        assert f"\n  {code:<4d} " in text or f"\n  {code}    " in text, code


@pytest.mark.parametrize("command", ["sitl", "design", "analyze", "campaign", "reproduce"])
def test_progress_commands_take_q_for_quiet(command):
    """``-q`` is ``--quiet`` on every command that prints progress (sitl lacked the short form)."""
    from fcsitl.cli.main import build_parser

    extra = {"design": ["--method", "hinf", "--axis", "pitch"], "analyze": ["f.json"]}.get(command, [])
    args = build_parser(full=[command]).parse_args([command, *extra, "-q"])
    assert args.quiet is True
