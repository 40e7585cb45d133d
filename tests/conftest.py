"""Shared fixtures: small synthetic datasets (workbench.data.synth) and the real data samples.

- ``synth_root``: a sequence-folder dataset, 3 scenes x 12 frames at 64x208, 2 moving objects per
  scene, 1 val scene, seed 0 (built once per pytest run, a second or two). Treat it as read-only.
- ``make_synth(path=None, **fields)``: build another dataset; `fields` are SynthConfig fields
  over small defaults (2 scenes x 12 frames, 64x208, 2 moving, seed 0, folders). `path` None
  makes a fresh temporary folder. Returns the dataset root.
- ``shared_data``: ../shared/data beside the checkout (the real samples), skipped where absent.
- ``tiny_train_argv(data, out, *extra)``: `sfmwb train` arguments for a seconds-long run
  (32x96, batch 2, no DataLoader workers, no progress bar) followed by `extra`.
- ``module_tmp.mktemp(name)``: a folder for a module-scoped fixture, removed when the module ends
  (use it, not tmp_path_factory, for anything that writes checkpoints).
- ``leftover_processes()``: the processes this pytest run started that are still running
  (children, and any process started with this run's environment marker); the run
  fails if any is left when it ends (e.g. a Rerun server a test did not stop).
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import time
from pathlib import Path

import pytest

# Every process the suite starts inherits this marker (Popen passes os.environ on), so one that
# outlives its test (reparented to init) can still be found in /proc/PID/environ.
_MARK = f"SFMWB_TEST_SESSION={os.getpid()}-{time.time_ns()}"
os.environ["SFMWB_TEST_SESSION"] = _MARK.split("=", 1)[1]


# The per-machine caches (workbench.training.layout_choice) go to a folder of this pytest run, so the
# suite neither reads nor writes a user's ~/.cache/sfmwb.
if "SFMWB_CACHE_DIR" not in os.environ:
    import tempfile

    os.environ["SFMWB_CACHE_DIR"] = tempfile.mkdtemp(prefix="sfmwb-test-cache-")


# multiprocessing's helpers, which exit when this process does (they read a pipe from it)
_EXIT_WITH_US = ("multiprocessing.resource_tracker", "multiprocessing.forkserver")


def _leftover_processes() -> list[tuple[int, str]]:
    """(pid, command line) of live processes of this pytest run other than this one."""
    proc = Path("/proc")
    if not proc.is_dir():
        return []
    me, found = os.getpid(), []
    for d in proc.iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            status = (d / "status").read_text()
            if "\nState:\tZ" in status:  # a zombie holds nothing
                continue
            ppid = int(status.split("\nPPid:\t", 1)[1].split()[0])
            ours = ppid == me or _MARK.encode() in (d / "environ").read_bytes().split(b"\0")
            if ours:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
                if any(helper in cmd for helper in _EXIT_WITH_US):
                    continue
                found.append((int(d.name), cmd))
        except (OSError, IndexError, ValueError):
            continue
    return found


@pytest.fixture
def leftover_processes():
    return _leftover_processes


def pytest_sessionfinish(session, exitstatus):
    """Fail the pytest run if a process it started is still running (after a 5 s grace), and end it."""
    deadline = time.monotonic() + 5
    left = _leftover_processes()
    while left and time.monotonic() < deadline:
        time.sleep(0.2)
        left = _leftover_processes()
    if not left:
        return
    for pid, _ in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    lines = "\n".join(f"  {pid}: {cmd[:200]}" for pid, cmd in left)
    sys.stderr.write(f"\nerror: the pytest run left {len(left)} process(es) running (now killed):\n{lines}\n")
    session.exitstatus = pytest.ExitCode.TESTS_FAILED


class ModuleTmp:
    """``mktemp`` for module-scoped fixtures whose folders go when the module ends.

    A training writes a last.pt of ~400 MB and a best.pt of ~130 MB (full-size networks at any image
    size); kept until the pytest run ends, as tmp_path_factory's folders are, they filled a CI disk.
    """

    def __init__(self, factory: pytest.TempPathFactory):
        self._factory = factory
        self._made: list[Path] = []

    def mktemp(self, name: str) -> Path:
        path = self._factory.mktemp(name)
        self._made.append(path)
        return path

    def remove_all(self) -> None:
        for path in self._made:
            shutil.rmtree(path, ignore_errors=True)


@pytest.fixture(scope="module")
def module_tmp(tmp_path_factory):
    tmp = ModuleTmp(tmp_path_factory)
    yield tmp
    tmp.remove_all()


SMALL = dict(scenes=2, frames=12, height=64, width=208, moving=2, seed=0, layout="folders")


@pytest.fixture(scope="session")
def make_synth(tmp_path_factory):
    from workbench.data.synth import SynthConfig, generate

    def make(path: str | Path | None = None, **fields) -> Path:
        root = Path(path) if path is not None else tmp_path_factory.mktemp("synth")
        generate(root, SynthConfig(**{**SMALL, **fields}))
        return root

    return make


@pytest.fixture(scope="session")
def synth_root(make_synth, tmp_path_factory) -> Path:
    return make_synth(tmp_path_factory.mktemp("synth_root"), scenes=3, frames=12, val_scenes=1)


@pytest.fixture(scope="session")
def tiny_train_argv():
    def argv(data: str | Path, out: str | Path, *extra: str) -> list[str]:
        tiny = "--height 32 --width 96 --batch-size 2 --workers 0 --no-progress".split()
        return ["train", str(data), "--out", str(out), *tiny, *extra]

    return argv


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = Path(__file__).resolve().parents[2] / "shared" / "data"
    if not path.is_dir():
        pytest.skip(f"real data samples not present at {path}")
    return path
