"""The generic job runner: a queue of named jobs run N at a time in threads, under a deadline.

A :class:`Job` is a name and a function of a :class:`JobContext`; what it does (start a training
process, evaluate a checkpoint, write a record) is the caller's. :func:`run_jobs` starts the jobs
in the order given, at most `parallel` at once, starts none after the deadline, and answers one
:class:`RunOutcome`: each job finished (its function's value), failed (its exception), stopped
(it raised :class:`Stopped`), or never started. A job that waits for a child process does so with
:meth:`JobContext.wait`, which terminates the child at the deadline, when the caller is
interrupted (Ctrl-C, SIGTERM) or, with ``on_failure="stop"``, when another job failed, and then
raises Stopped. A job that must add up its wall time over several calls (one that resumes) keeps
it in a :class:`WallClock` file, written while it runs so that even a kill -9 leaves it.

    outcome = run_jobs([Job("a", train_a), Job("b", train_b)], parallel=2, deadline=time.monotonic() + 600)
    outcome.raise_failures()          # WorkbenchError naming each failed job
    outcome.results["a"], outcome.stopped, outcome.not_started

`sfmwb study run` (workbench.study.run) is one caller; any other with jobs of its own (parallel
trainings under a time budget that stop together when one fails: ``on_failure="stop"``,
``raise_failures(named=False)``) uses it the same way.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

from workbench.errors import WorkbenchError

__all__ = ["Stopped", "Job", "JobContext", "JobEvent", "RunOutcome", "run_jobs", "WallClock", "say"]

_PRINT_LOCK = threading.Lock()


def say(text: str) -> None:
    """Print one whole line at a time from the runner's threads."""
    with _PRINT_LOCK:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()


class Stopped(Exception):
    """The job was stopped while it ran: its deadline came, or its run was cancelled."""


@dataclasses.dataclass(frozen=True)
class Job:
    """One unit of work: `run(ctx)` does it and returns its result (any value), raises Stopped
    when :meth:`JobContext.wait` or :meth:`JobContext.check` stopped it, or raises an error."""

    name: str
    run: Callable[[JobContext], Any]


@dataclasses.dataclass(frozen=True)
class JobEvent:
    """What :func:`run_jobs` tells its `on_event` listener: a job started, finished (`value`:
    its result), was stopped, or failed (`value`: the exception)."""

    name: str
    kind: Literal["start", "done", "stopped", "failed"]
    value: Any = None


class JobContext:
    """A running job's view of its run: the deadline (a ``time.monotonic()`` value, None: none)
    and whether it must stop now."""

    def __init__(self, name: str, deadline: float | None, cancel: threading.Event) -> None:
        self.name = name
        self.deadline = deadline
        self._cancel = cancel

    def should_stop(self) -> bool:
        """The deadline has come, or the run was cancelled (an interrupt, a failed job)."""
        return self._cancel.is_set() or (self.deadline is not None and time.monotonic() >= self.deadline)

    def check(self) -> None:
        """Raise Stopped if the job should stop: call it between the steps of a job."""
        if self.should_stop():
            raise Stopped(self.name)

    def wait(
        self,
        proc: subprocess.Popen,
        poll: Callable[[], None] | None = None,
        every_s: float = 1.0,
        grace_s: float = 60.0,
    ) -> int:
        """Wait for `proc`, calling `poll()` every `every_s` seconds and once after it ended ->
        its exit status. When the job should stop (:meth:`should_stop`): terminate it (SIGTERM:
        an `sfmwb train` saves last.pt), kill it after `grace_s`, and raise Stopped."""
        while proc.poll() is None:
            if self.should_stop():
                proc.terminate()
                try:
                    proc.wait(timeout=grace_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
                raise Stopped(self.name)
            if poll is not None:
                poll()
            self._cancel.wait(every_s)
        if poll is not None:
            poll()
        return proc.returncode


@dataclasses.dataclass(frozen=True)
class RunOutcome:
    """What became of each job of a :func:`run_jobs` call (names in the order of the events)."""

    results: dict[str, Any]
    """The finished jobs' results, by name, in the order they finished."""
    failures: dict[str, BaseException]
    """The failed jobs' exceptions, by name."""
    stopped: tuple[str, ...]
    """Started and stopped (the deadline, or a cancellation)."""
    not_started: tuple[str, ...]
    """Still waiting when the run ended (the deadline came, or a job failed)."""

    @property
    def complete(self) -> bool:
        """Every job finished."""
        return not (self.failures or self.stopped or self.not_started)

    def raise_failures(self, named: bool = True) -> None:
        """Nothing when no job failed; else the first failure that is not a WorkbenchError (a
        bug keeps its traceback), or one WorkbenchError: every failed job's name and message
        (`named`), or the first failure as it was raised (a caller whose jobs' messages already
        name what failed)."""
        for e in self.failures.values():
            if not isinstance(e, WorkbenchError):
                raise e
        if self.failures and not named:
            raise next(iter(self.failures.values()))
        if self.failures:
            raise WorkbenchError("; ".join(f"{name}: {e}" for name, e in self.failures.items()))


def run_jobs(
    jobs: Sequence[Job],
    parallel: int,
    deadline: float | None = None,
    *,
    on_failure: Literal["finish", "stop"] = "finish",
    on_event: Callable[[JobEvent], None] | None = None,
) -> RunOutcome:
    """Run `jobs` in their order, at most `parallel` at a time, each in a thread of its own.

    No job starts after `deadline` (a ``time.monotonic()`` value; None: no deadline), and the
    running ones see it in :meth:`JobContext.wait`. Once a job fails no other starts; the
    running ones finish (``on_failure="finish"``) or are stopped (``"stop"``). `on_event` hears
    each start, end, stop and failure, from the job's thread. An interrupt of the caller (Ctrl-C,
    SIGTERM: KeyboardInterrupt in the main thread) stops every running job, waits for them, and
    is raised again. -> :class:`RunOutcome`."""
    if parallel < 1:
        raise ValueError(f"parallel must be >= 1, got {parallel}")
    names = [job.name for job in jobs]
    if len(set(names)) != len(names):
        raise ValueError(f"job names must be unique, got {names}")
    queue = list(jobs)
    lock = threading.Lock()
    cancel = threading.Event()
    results: dict[str, Any] = {}
    failures: dict[str, BaseException] = {}
    stopped: list[str] = []

    def tell(event: JobEvent) -> None:
        if on_event is None:
            return
        try:
            on_event(event)
        except Exception as e:  # noqa: BLE001 (a listener's fault must not end the worker)
            say(
                f"[runner] the progress listener failed on {event.name} {event.kind}: {type(e).__name__}: {e}"
            )

    def worker() -> None:
        while True:
            with lock:
                late = deadline is not None and time.monotonic() >= deadline
                if not queue or failures or cancel.is_set() or late:
                    return
                job = queue.pop(0)
            ctx = JobContext(job.name, deadline, cancel)
            tell(JobEvent(job.name, "start"))
            try:
                value = job.run(ctx)
            except Stopped:
                with lock:
                    stopped.append(job.name)
                tell(JobEvent(job.name, "stopped"))
                continue
            except Exception as e:  # noqa: BLE001 (every failure is reported in the outcome)
                with lock:
                    failures[job.name] = e
                    if on_failure == "stop":
                        cancel.set()
                tell(JobEvent(job.name, "failed", e))
                return
            with lock:
                results[job.name] = value
            tell(JobEvent(job.name, "done", value))

    # Each thread sets its own event when it ends; the main thread waits on those, not on
    # Thread.join: Python 3.11's join, interrupted by Ctrl-C, can mark a running thread as
    # ended (bpo-45274), and the runner would return while a child still runs.
    count = max(1, min(parallel, len(jobs)))
    ended = [threading.Event() for _ in range(count)]

    def thread_main(done: threading.Event) -> None:
        try:
            worker()
        finally:
            done.set()

    threads = [threading.Thread(target=thread_main, args=(done,), daemon=True) for done in ended]
    try:
        for t in threads:
            t.start()  # inside the try: an interrupt while they start stops the ones started
        for done in ended:
            while not done.wait(timeout=0.2):  # timed: the main thread takes Ctrl-C / SIGTERM at once
                pass
    except KeyboardInterrupt:
        cancel.set()  # every JobContext.wait terminates its process and raises Stopped
        for t, done in zip(threads, ended, strict=True):
            if t.ident is not None:  # it started, so it sets its event
                done.wait()
        raise
    finished = {*results, *failures, *stopped}
    return RunOutcome(
        results=results,
        failures=failures,
        stopped=tuple(stopped),
        not_started=tuple(n for n in names if n not in finished),
    )


class WallClock:
    """A job's wall time over the calls that ran its parts, kept in the file `path`
    (``{"wall_s": seconds}``, written atomically): the time of the parts before (read at
    construction when `resume`, else 0) plus the time since construction. :meth:`poll` writes it
    at most every `every_s` seconds (pass it to :meth:`JobContext.wait`), so a runner killed
    mid-run (Ctrl-C, SIGTERM, a lost machine) leaves the time of the part it ran, to within
    `every_s`, for the resumed run."""

    def __init__(self, path: str | Path, resume: bool, every_s: float = 30.0) -> None:
        self.path = Path(path)
        self.every_s = every_s
        self.before = self._read() if resume else 0.0
        self.t0 = time.monotonic()
        self._last = float("-inf")

    def _read(self) -> float:
        if not self.path.is_file():
            return 0.0
        try:
            return float(json.loads(self.path.read_text())["wall_s"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise WorkbenchError(
                f"{self.path}: not a wall-time file ({e}); remove it to count from 0"
            ) from None

    def total(self) -> float:
        """Seconds over every part, this one up to now."""
        return self.before + time.monotonic() - self.t0

    def save(self) -> None:
        from workbench.atomic import atomic_write_json

        atomic_write_json(self.path, {"wall_s": self.total()})

    def poll(self) -> None:
        now = time.monotonic()
        if now - self._last >= self.every_s:
            self.save()
            self._last = now
