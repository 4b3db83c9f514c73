"""Exit codes of ``fcsitl sitl`` (standard library only: ``--help`` prints them without
importing the run). :mod:`fcsitl.sitl.verdict` decides which one a run gets."""

from __future__ import annotations

EXIT_OK = 0
EXIT_RUN_FAILED = 1
EXIT_USAGE = 2
EXIT_REQUIREMENT = 3
EXIT_INTERFERENCE = 4
EXIT_INTERRUPTED = 130
#: exit code -> meaning (``fcsitl sitl --help`` and docs/sitl.md print this table)
EXIT_CODES = {
    EXIT_OK: "flown; every requirement passed, nothing interfered",
    EXIT_RUN_FAILED: "no complete flight: a process failed, died or did not answer, or a file could not be "
    "written (summary.json says why)",
    EXIT_USAGE: "a user mistake: a bad option or input file, or --out in use by another run or holding a finished one "
    "(without --force); refused in one "
    "line on stderr naming the option, file and key, before anything starts (no output folder made)",
    EXIT_REQUIREMENT: "flown, but a requirement failed (summary.json 'requirements.failed')",
    EXIT_INTERFERENCE: "flown, but something interfered: disarm, failsafe, foreign setpoints, parameters changed "
    "in flight or stale answers (summary.json 'interference')",
    EXIT_INTERRUPTED: "interrupted (SIGINT, SIGTERM): summary.json says what is complete",
}


def exit_code_table(width: int = 88) -> str:
    """The exit codes as text lines (for ``--help``), wrapped at ``width`` columns."""
    import textwrap

    return "\n".join(
        textwrap.fill(text, width, initial_indent=f"  {code:<5d}", subsequent_indent=" " * 7)
        for code, text in EXIT_CODES.items()
    )


__all__ = [
    "EXIT_CODES",
    "EXIT_INTERFERENCE",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_REQUIREMENT",
    "EXIT_RUN_FAILED",
    "EXIT_USAGE",
    "exit_code_table",
]
