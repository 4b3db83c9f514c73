"""The export's user-facing error."""

from __future__ import annotations

from ..errors import FcsitlError


class ExportError(FcsitlError):
    """A controller cannot be exported as asked; the message names the file and the check that failed."""
