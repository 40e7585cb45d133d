"""SIGTERM does what Ctrl-C does, through one mechanism (workbench.interrupts, installed by
`sfmwb`'s main): a training saves last.pt at the step it reached, a server stops, children end,
and the exit status says which signal it was (130 for SIGINT, 143 for SIGTERM)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from workbench import interrupts
from workbench.atomic import is_own_temporary

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------ the mechanism


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_both_signals_raise_interrupted(sig):
    with interrupts.handle_signals():
        with pytest.raises(interrupts.Interrupted) as e:
            os.kill(os.getpid(), sig)
            time.sleep(5)  # the handler raises at the next bytecode
    assert e.value.signum == sig and isinstance(e.value, KeyboardInterrupt)
    assert interrupts.exit_status(e.value) == 128 + sig
    assert signal.getsignal(signal.SIGTERM) is not interrupts._handler  # put back


def test_deferred_holds_the_signal_to_the_end_of_the_block():
    done = []
    with interrupts.handle_signals():
        with pytest.raises(interrupts.Interrupted):
            with interrupts.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
                done.append("the rest of the step")
        assert done == ["the rest of the step"]
        # a second signal within the block raises at once (a stuck step can still be stopped)
        with pytest.raises(interrupts.Interrupted):
            with interrupts.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
                done.append("never")
        assert done == ["the rest of the step"]


_HAND_OVER = """
import multiprocessing.connection as mpc, os, signal, sys, time, torch
from workbench import interrupts
real_client = mpc.Client
def client_then_interrupt(*args, **kwargs):  # the worker has accepted; the fd is not asked for yet
    conn = real_client(*args, **kwargs)
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.01)
    return conn
mpc.Client = client_then_interrupt
ds = torch.utils.data.TensorDataset(torch.arange(64.0).reshape(8, 8))
loader = torch.utils.data.DataLoader(ds, batch_size=2, num_workers=1)
it = iter(loader)  # held, so the worker lives on after the interrupt
got = []
try:
    with interrupts.handle_signals():
        for b in (interrupts.deferred_batches(it) if sys.argv[1] == "deferred" else it):
            got.append(b)
except interrupts.Interrupted:
    print("interrupted after", len(got), "batches", file=sys.stderr, flush=True)
    time.sleep(1.0)  # time for the worker's sharing thread to print what it has to say, whole
"""


@pytest.mark.parametrize("how", ["deferred", "plain"])
def test_an_interrupt_in_a_batch_hand_over_waits_for_the_batch(how):
    """A DataLoader worker hands a batch over through a socket (torch's fd sharing). A signal in
    the middle of it (here: right after the connection is made, the exact window of a CI
    failure) left the worker printing a traceback; held by deferred_batches it is raised once
    the batch is in. The plain loop shows that the test reaches that window."""
    proc = subprocess.run(
        [sys.executable, "-c", _HAND_OVER, how], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert "interrupted after 0 batches" in proc.stderr, proc.stderr
    if how == "deferred":
        assert "Traceback" not in proc.stderr, proc.stderr
    else:
        assert "Traceback" in proc.stderr and "resource_sharer" in proc.stderr, proc.stderr


def test_deferred_is_a_no_op_without_the_handlers():
    with pytest.raises(KeyboardInterrupt), interrupts.deferred():
        raise KeyboardInterrupt  # e.g. pytest's own handler: nothing is held


# ------------------------------------------------------------------------------ commands


def _start(argv: list, **popen) -> subprocess.Popen:
    popen = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, **popen}
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "workbench", *map(str, argv)], cwd=ROOT, env=env, text=True, **popen
    )


def _steps_logged(run: Path) -> int:
    try:
        lines = (run / "metrics.jsonl").read_text().splitlines()
    except OSError:
        return 0
    return sum(1 for ln in lines if ln.strip() and json.loads(ln).get("event") == "step")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_train_saves_last_pt_on_the_signal(sig, synth_root, tmp_path, tiny_train_argv, leftover_processes):
    """A training with no checkpoint due for 1000 steps, stopped after a few: last.pt holds the
    step reached, the DataLoader worker ends with it, nothing temporary is left, and the run
    resumes from there."""
    from workbench.training.checkpoint import load_checkpoint

    run = tmp_path / "run"
    argv = tiny_train_argv(synth_root, run, "--variant", "norm-only", "--no-channels-last")
    argv += ["--steps", "1000", "--checkpoint-every", "1000", "--val-every", "1000"]
    argv[argv.index("--workers") + 1] = "1"  # a DataLoader worker process
    proc = _start(argv)
    try:
        deadline = time.monotonic() + 180
        while _steps_logged(run) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == "interrupted", err
    step = load_checkpoint(run / "last.pt")["step"]
    assert step >= 2 and f"interrupted at step {step}: {run / 'last.pt'} saved" in err, err
    assert not [p for p in run.iterdir() if is_own_temporary(p.name)]
    deadline = time.monotonic() + 10
    while leftover_processes() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not leftover_processes()  # the DataLoader worker is gone too
    from workbench.cli import main

    argv[argv.index("--steps") + 1] = str(step + 1)
    assert main([*argv, "--resume"]) == 0
    assert load_checkpoint(run / "last.pt")["step"] == step + 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_app_stops_on_sigterm_as_on_ctrl_c(synth_root, tmp_path):
    """The server stops, the port is free again, exit 0 (as Ctrl-C: a server's normal end)."""
    port = _free_port()
    proc = _start(["app", "--data", synth_root, "--port", port], stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        line = ""
        while time.time() < deadline and "open http://" not in line:
            line = proc.stdout.readline()
            if not line:
                break
        assert f"http://127.0.0.1:{port}" in line, line
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))


def test_a_forked_child_gets_the_old_handlers_back():
    """A DataLoader worker (forked) ends on SIGTERM at once, as before, not by an exception in
    the middle of its work (whose traceback would follow the parent's 'interrupted')."""
    with interrupts.handle_signals():
        pid = os.fork()
        if pid == 0:  # the child
            ok = signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
            os._exit(0 if ok else 1)
        _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
