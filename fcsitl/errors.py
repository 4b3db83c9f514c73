"""Exceptions that carry a message meant for the user (the CLI prints them without a traceback)."""


class FcsitlError(Exception):
    """A user-facing error: bad input, infeasible request. The message says what to fix."""


class AirframeError(FcsitlError):
    """The airframe file is malformed or physically impossible; the message names the key."""


class DesignError(FcsitlError):
    """A synthesis step cannot be carried out (infeasible gamma, bad weights, ...)."""
