"""SIGTERM ends a command as Ctrl-C does: one exception, :class:`Interrupted`, for both.

`sfmwb` (``workbench.cli.main``) calls :func:`handle_signals` once: from then on SIGINT and
SIGTERM raise :class:`Interrupted` (a KeyboardInterrupt, so every ``except KeyboardInterrupt``
and ``finally`` of the commands runs for both) in the main thread, where Python runs signal
handlers. What each command does then is its own: a training saves last.pt, the servers stop,
an atomic write removes its temporary. The exit status is 128 + the signal's number (130 for
Ctrl-C, 143 for SIGTERM), as a shell reports a process that the signal ended.

A few steps must not be cut in two (a training step changes the weights, Adam's state and the
step counter together; a folder swap renames twice): :func:`deferred` holds a signal that
arrives inside it until the block ends, and a second signal within the block raises at once
(a stuck step can still be stopped). A forked child (a DataLoader worker) gets the handlers from
before back, so it still ends at once on SIGTERM while its parent cleans up. A kill -9 runs none
of this: there the atomic writes' temporary names (``workbench.atomic``) keep readers from seeing
half-written files.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

__all__ = ["Interrupted", "handle_signals", "deferred", "deferred_batches", "exit_status"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) or SIGTERM; `signum` says which."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def exit_status(e: BaseException) -> int:
    """128 + the signal number of an interrupt (a plain KeyboardInterrupt counts as SIGINT)."""
    return 128 + int(getattr(e, "signum", signal.SIGINT))


# Deferral state: touched only in the main thread (the handler runs there, and deferred() is a
# no-op elsewhere), so it needs no lock.
_depth = 0
_pending: int | None = None
_previous: dict[int, object] = {}  # the handlers handle_signals replaced


def _restore_in_child() -> None:
    """After a fork (a DataLoader worker, a fork-started pool): the handlers from before
    handle_signals, so that a child ends on SIGTERM as it always did (at once, no traceback from
    an exception raised in the middle of its work); its parent does the clean-up."""
    global _depth, _pending
    _depth, _pending = 0, None
    for s, h in _previous.items():
        if signal.getsignal(s) is _handler:
            signal.signal(s, h)


os.register_at_fork(after_in_child=_restore_in_child)


def _handler(signum, frame) -> None:
    global _pending
    if _depth > 0 and _pending is None:
        _pending = signum  # raised when the deferred block ends
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def handle_signals() -> Iterator[None]:
    """For the block: SIGINT and SIGTERM raise Interrupted in the main thread (SIGINT too where a
    shell started the command in the background with it ignored). The previous handlers come
    back afterwards (main() also runs in-process, in tests). Outside the main thread: a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _handler) for s in SIGNALS}
    _previous.update(old)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _previous.clear()


@contextlib.contextmanager
def deferred(enabled: bool = True) -> Iterator[None]:
    """Hold an interrupt that arrives in the block until it ends, then raise it; a second one
    raises at once. A no-op when not `enabled`, outside the main thread, or where
    :func:`handle_signals` is not in force (a plain KeyboardInterrupt raises at once)."""
    global _depth, _pending
    ours = any(signal.getsignal(s) is _handler for s in SIGNALS)
    if not enabled or not ours or threading.current_thread() is not threading.main_thread():
        yield
        return
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0 and _pending is not None:
            signum, _pending = _pending, None
            raise Interrupted(signum)


def deferred_batches(loader: Iterable[T]) -> Iterator[T]:
    """`loader`'s items, each fetched inside :func:`deferred`. A DataLoader worker hands a batch
    over through a socket (torch's file-descriptor sharing): an interrupt raised in the middle of
    that hand-over leaves the worker's sharing thread printing a traceback. Held to the fetch's
    end, the interrupt is raised between two batches instead."""
    batches = iter(loader)
    while True:
        with deferred():
            try:
                item = next(batches)
            except StopIteration:
                return
        yield item
