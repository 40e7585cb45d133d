"""What the scripts that read the studies' records (scripts/ablation.py, scripts/objective_study.py)
share: scripts import the package, never each other."""

from __future__ import annotations

import sys
from collections.abc import Callable

from workbench.errors import WorkbenchError

__all__ = ["exit_status"]


def exit_status(work: Callable[[], object]) -> int:
    """Run a script's `work` -> 0 when it returns; 2 when it raises WorkbenchError, whose one-line
    message goes to stderr as ``error: MESSAGE`` (as ``sfmwb`` reports a user's fault)."""
    try:
        work()
    except WorkbenchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0
