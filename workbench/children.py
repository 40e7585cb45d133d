"""Child processes that end with their parent: a killed `sfmwb demo` or `sfmwb essential`
(even by kill -9, which runs no clean-up of ours) leaves no training or pool worker running.

Linux's PR_SET_PDEATHSIG asks the kernel to send the child a signal when its parent dies; it is
set in the child (Popen's preexec_fn, a pool's initializer). Elsewhere it is a no-op.
"""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """In a child process: receive `sig` when the parent dies (and exit now if it already has)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent or parent == 1:  # the parent died before prctl took effect
        os._exit(1)
