"""The one exception type the CLI turns into a clear one-line error (and a non-zero exit)."""

from __future__ import annotations

__all__ = ["WorkbenchError"]


class WorkbenchError(Exception):
    """A user-facing error: bad input, a missing file, a mismatch. The message names the file and
    what is wrong; the CLI prints `error: <message>` and exits with status 2."""
