"""workbench.study.runner, the generic job runner, with real threads and real child processes:
jobs run in parallel up to N and in the order given, a deadline stops the running ones and starts
no more, a failing job is reported (the others finish, or are stopped), a bug keeps its type, an
interrupt stops the children, and the wall clock a resumed job counts its parts with."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from workbench.errors import WorkbenchError
from workbench.study.runner import Job, JobContext, JobEvent, Stopped, WallClock, run_jobs

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]


class Meter:
    """How many jobs run at once, at most; in which order they started."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.now = 0
        self.most = 0
        self.started: list[str] = []

    def job(self, name: str, seconds: float = 0.3) -> Job:
        def run(ctx: JobContext) -> str:
            with self.lock:
                self.now += 1
                self.most = max(self.most, self.now)
                self.started.append(name)
            time.sleep(seconds)
            with self.lock:
                self.now -= 1
            return name.upper()

        return Job(name, run)


def _sleeper_job(name: str, procs: dict) -> Job:
    """A job that waits for a child process of 60 s through its context."""

    def run(ctx: JobContext) -> int:
        proc = subprocess.Popen(SLEEPER)
        procs[name] = proc
        return ctx.wait(proc, every_s=0.1, grace_s=10)

    return Job(name, run)


@pytest.mark.parametrize("parallel", [1, 2, 3])
def test_jobs_run_in_parallel_up_to_n_in_the_order_given(parallel):
    meter = Meter()
    names = ["a", "b", "c", "d", "e"]
    events: list[JobEvent] = []
    outcome = run_jobs([meter.job(n) for n in names], parallel, on_event=events.append)
    assert meter.most == parallel  # as many at once as allowed, never more
    # the first N at once (in any order among them), each later one as a place frees up
    assert set(meter.started[:parallel]) == set(names[:parallel]) and sorted(meter.started) == names
    if parallel == 1:
        assert meter.started == names
    assert outcome.results == {n: n.upper() for n in names}
    assert outcome.complete and not outcome.failures and not outcome.stopped and not outcome.not_started
    assert sorted((e.name, e.kind) for e in events) == sorted(
        [(n, "start") for n in names] + [(n, "done") for n in names]
    )
    outcome.raise_failures()  # nothing failed: nothing raised


def test_the_deadline_stops_the_running_jobs_and_starts_no_more():
    procs: dict[str, subprocess.Popen] = {}
    t0 = time.monotonic()
    jobs = [_sleeper_job(n, procs) for n in ("a", "b", "c")]
    outcome = run_jobs(jobs, 2, deadline=t0 + 1.5)
    elapsed = time.monotonic() - t0
    assert sorted(outcome.stopped) == ["a", "b"] and outcome.not_started == ("c",)
    assert not outcome.results and not outcome.failures and not outcome.complete
    assert sorted(procs) == ["a", "b"]  # c never ran
    assert all(p.returncode == -signal.SIGTERM for p in procs.values())  # terminated, not left running
    assert 1.4 <= elapsed < 20, elapsed
    # a deadline already passed starts nothing at all
    meter = Meter()
    outcome = run_jobs([meter.job("x")], 1, deadline=time.monotonic() - 1)
    assert outcome.not_started == ("x",) and meter.started == []


def test_a_failing_job_is_reported_the_running_one_finishes_and_no_other_starts():
    meter = Meter()

    def broken(ctx: JobContext):
        time.sleep(0.05)
        raise WorkbenchError("runs/bad.json: broken")

    jobs = [meter.job("slow", 0.6), Job("bad", broken), meter.job("later")]
    outcome = run_jobs(jobs, 2)  # on_failure="finish": the running job ends as it would
    assert outcome.results == {"slow": "SLOW"}
    assert list(outcome.failures) == ["bad"] and outcome.not_started == ("later",)
    assert meter.started == ["slow"]
    with pytest.raises(WorkbenchError, match=r"^bad: runs/bad.json: broken$"):
        outcome.raise_failures()
    with pytest.raises(WorkbenchError, match=r"^runs/bad.json: broken$"):
        outcome.raise_failures(named=False)  # the job's own message, which names the file


def test_on_failure_stop_terminates_the_running_jobs():
    procs: dict[str, subprocess.Popen] = {}

    def broken(ctx: JobContext):
        time.sleep(0.5)
        raise WorkbenchError("x: broken")

    t0 = time.monotonic()
    outcome = run_jobs([_sleeper_job("long", procs), Job("bad", broken)], 2, on_failure="stop")
    assert time.monotonic() - t0 < 20
    assert outcome.stopped == ("long",) and list(outcome.failures) == ["bad"]
    assert procs["long"].returncode == -signal.SIGTERM


def test_a_bug_in_a_job_keeps_its_type():
    def bug(ctx: JobContext):
        return {}["missing"]

    outcome = run_jobs([Job("b", bug), Meter().job("w")], 1)
    assert isinstance(outcome.failures["b"], KeyError) and outcome.not_started == ("w",)
    with pytest.raises(KeyError):
        outcome.raise_failures()  # not folded into a WorkbenchError: its traceback stays


def test_check_raises_stopped_at_the_deadline():
    ctx = JobContext("j", time.monotonic() - 0.1, threading.Event())
    assert ctx.should_stop()
    with pytest.raises(Stopped):
        ctx.check()
    JobContext("j", None, threading.Event()).check()  # no deadline, not cancelled: goes on


def test_an_interrupt_stops_the_children_and_is_raised_again():
    """Ctrl-C (or SIGTERM under sfmwb's handlers) in the main thread: every job's child is
    terminated, the threads end, and the interrupt goes on to the caller."""
    procs: dict[str, subprocess.Popen] = {}
    give_up = threading.Event()

    def interrupt_once_both_run() -> None:
        # Not a fixed delay: on a loaded machine the jobs may not have started their children yet.
        while len(procs) < 2 and not give_up.wait(0.05):
            pass
        if not give_up.is_set():
            time.sleep(0.3)  # both in JobContext.wait
            os.kill(os.getpid(), signal.SIGINT)

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    interrupter = threading.Thread(target=interrupt_once_both_run, daemon=True)
    try:
        interrupter.start()
        t0 = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            run_jobs([_sleeper_job("a", procs), _sleeper_job("b", procs)], 2)
        assert time.monotonic() - t0 < 30
    finally:
        give_up.set()
        interrupter.join()
        signal.signal(signal.SIGINT, old)
        for p in procs.values():
            if p.poll() is None:
                p.kill()
    assert sorted(procs) == ["a", "b"]
    assert all(p.returncode == -signal.SIGTERM for p in procs.values())


def test_job_names_must_be_unique_and_parallel_positive():
    with pytest.raises(ValueError, match="unique"):
        run_jobs([Job("a", lambda ctx: 1), Job("a", lambda ctx: 2)], 1)
    with pytest.raises(ValueError, match="parallel"):
        run_jobs([Job("a", lambda ctx: 1)], 0)


def test_the_wall_clock_is_on_disk_while_the_child_runs_and_adds_up_the_parts(tmp_path):
    """A runner killed mid-run (SIGKILL, a lost machine: no `finally` runs) leaves the wall time of
    the part it ran in the file, so the resumed job's total counts both parts."""
    timing = tmp_path / "wall.json"
    timing.write_text(json.dumps({"wall_s": 100.0}))  # the part before
    clock = WallClock(timing, resume=True, every_s=0.2)
    assert clock.before == 100.0
    proc = subprocess.Popen(SLEEPER)
    cancel = threading.Event()
    ctx = JobContext("j", None, cancel)
    ended: list[BaseException] = []

    def wait() -> None:
        try:
            ctx.wait(proc, clock.poll, every_s=0.05, grace_s=10)
        except Stopped as e:
            ended.append(e)

    waiter = threading.Thread(target=wait)
    t0 = time.monotonic()
    waiter.start()
    try:
        during = 0.0
        while time.monotonic() - t0 < 30 and during < 100.5:  # a later write than the first
            time.sleep(0.05)
            during = json.loads(timing.read_text())["wall_s"]
        assert proc.poll() is None and 100.5 <= during <= 100.0 + (time.monotonic() - t0) + 0.1, during
    finally:
        cancel.set()  # the wait terminates the child and raises Stopped
        waiter.join(timeout=30)
    assert proc.returncode == -signal.SIGTERM and len(ended) == 1
    clock.save()
    assert json.loads(timing.read_text())["wall_s"] == pytest.approx(clock.total(), abs=0.5)
    assert WallClock(timing, resume=False).before == 0.0  # a fresh start counts from 0
    timing.write_text("{not json")
    with pytest.raises(WorkbenchError, match=r"wall.json: not a wall-time file"):
        WallClock(timing, resume=True)
