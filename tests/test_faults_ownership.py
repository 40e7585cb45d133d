"""Fault cases of ownership, each as a user would meet it: nothing the
user owns is destroyed, one writer per output, no silently wrong input, a line instead of a
traceback or a hang, no orphans, and a refusal of an unsafe checkpoint that says why.

Every case asserts the exit code, the one-line message (naming the file or the option) and what
is, or is not, left on disk. Real files, real processes and signals, sockets on 127.0.0.1 only.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from support.cli_faults import cli, error_line, fails

from workbench.cli import main

SFMWB = [sys.executable, "-m", "workbench"]


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def data(make_synth, module_tmp) -> Path:
    """Two scenes of 6 frames at 32x96 (one train, one val). Read-only."""
    return make_synth(module_tmp.mktemp("own") / "data", scenes=2, frames=6, height=32, width=96, moving=1)


def _train(data, out, tiny_train_argv, *extra):
    return tiny_train_argv(data, out, "--variant", "norm-only", "--val-every", "100", *extra)


# --------------------------------------------------------------------------------------------
# nothing the user owns is destroyed
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("theirs", [("best.pt", "config.json"), ("metrics.jsonl",), ("config.json",)])
def test_train_refuses_a_folder_with_another_runs_outputs(capsys, data, tmp_path, tiny_train_argv, theirs):
    out = tmp_path / "run"
    out.mkdir()
    for name in theirs:
        (out / name).write_bytes(b"another run's " + name.encode())
    before = _snapshot(out)
    fails(
        capsys,
        *_train(data, out, tiny_train_argv, "--steps", "1"),
        needles=[out, theirs[0], "nothing was written"],
    )
    assert _snapshot(out) == before


def test_train_leaves_no_folder_behind_when_it_refuses(capsys, data, tmp_path, tiny_train_argv):
    out = tmp_path / "new-run"
    fails(
        capsys,
        *_train(data, out, tiny_train_argv, "--resume"),
        needles=[out / "last.pt", "nothing to resume"],
    )
    assert not out.exists()


def test_train_out_pointing_at_a_file(capsys, data, tmp_path, tiny_train_argv):
    out = tmp_path / "a-file"
    out.write_bytes(b"mine")
    fails(
        capsys,
        *_train(data, out, tiny_train_argv, "--steps", "1"),
        needles=[out, "argument --out", "is a file; must be a folder"],
    )
    assert out.read_bytes() == b"mine"


def test_train_on_a_read_only_folder_is_one_line(capsys, data, tmp_path, tiny_train_argv):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        fails(capsys, *_train(data, out / "run", tiny_train_argv, "--steps", "1"), needles=[out])
    finally:
        out.chmod(0o755)


def test_stale_cleanup_never_touches_a_users_tmp_files(capsys, data, tmp_path):
    """A refused synth (non-empty folder) used to delete `.x.y.tmp` files of the user first."""
    out = tmp_path / "world"
    out.mkdir()
    mine = [out / ".notes.1.draft.tmp", out / ".a.b.tmp", out / f".synth.{os.getpid() + 10**6}.k9x2q7wz.keep"]
    for p in mine:
        p.write_bytes(b"mine")
    (out / "README").write_text("mine")
    fails(capsys, "synth", out, "--scenes", "1", "--frames", "3", "--height", "32", "--width", "96",
          needles=[out, "not empty"])  # fmt: skip
    assert all(p.read_bytes() == b"mine" for p in mine)


def test_demo_refuses_a_run_folder_holding_the_users_files(capsys, tmp_path):
    out = tmp_path / "demo"
    run_dir = out / "runs" / "ours"
    run_dir.mkdir(parents=True)
    (run_dir / "my-notes.txt").write_text("mine")
    (run_dir / "last.pt").write_bytes(b"x")  # not a resume: the demo would start afresh
    from workbench.demo import SCHEDULES, TrainRun, train_runs
    from workbench.errors import WorkbenchError

    cfg = SCHEDULES["quick"]
    with pytest.raises(WorkbenchError, match=r"my-notes\.txt.*nothing was changed") as e:
        train_runs(cfg, tmp_path / "data", [TrainRun(name="ours", variant="ours", run_dir=run_dir, seed=0)])
    assert str(run_dir) in str(e.value)
    assert (run_dir / "my-notes.txt").read_text() == "mine" and (run_dir / "last.pt").read_bytes() == b"x"


# --------------------------------------------------------------------------------------------
# one writer per output
# --------------------------------------------------------------------------------------------


def _hold_lock(folder: Path, lock_name: str | None):
    """A separate process holding `folder`'s lock until killed; -> Popen."""
    code = (
        "import sys, time; from workbench.locks import output_lock\n"
        f"with output_lock({str(folder)!r}, 'sfmwb test', lock_name={lock_name!r}):\n"
        "    print('held', flush=True); time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_train_into_the_same_run_is_refused(capsys, data, tmp_path, tiny_train_argv):
    out = tmp_path / "run"
    holder = _hold_lock(out, None)
    try:
        fails(
            capsys,
            *_train(data, out, tiny_train_argv, "--steps", "1"),
            needles=[out, "another sfmwb train is writing here"],
        )
        assert list(out.iterdir()) == []  # nothing of a run written, and no lock file either
    finally:
        holder.kill()
        holder.wait()
    # the kernel released the killed holder's lock: the next writer gets it
    from workbench.locks import output_lock

    with output_lock(out, "sfmwb train"):
        pass


@pytest.mark.parametrize("command", ["essential", "flow"])
def test_a_second_cache_writer_on_one_dataset_is_refused(capsys, data, tmp_path, command):
    import shutil

    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    before = _snapshot(copy)
    holder = _hold_lock(copy, f".sfmwb-{command}.lock")
    try:
        fails(capsys, command, copy, "--no-progress", needles=[copy, "another", "is writing here"])
        after = _snapshot(copy)
        after.pop(f".sfmwb-{command}.lock", None)
        before.pop(f".sfmwb-{command}.lock", None)
        assert after == before  # no cache written
    finally:
        holder.kill()
        holder.wait()


def test_the_five_point_and_flow_caches_may_be_written_side_by_side(data, tmp_path):
    """Different caches, different locks: holding the flow lock does not stop essential."""
    import shutil

    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    holder = _hold_lock(copy, ".sfmwb-flow.lock")
    try:
        assert main(["essential", str(copy), "--no-progress", "--workers", "1"]) == 0
        assert list(copy.rglob("essential_*.npz"))
    finally:
        holder.kill()
        holder.wait()


# --------------------------------------------------------------------------------------------
# silently wrong
# --------------------------------------------------------------------------------------------


def test_resume_from_another_working_directory_finds_the_same_data(
    data, tmp_path, tiny_train_argv, monkeypatch
):
    """config.json used to store DATA as typed (relative), so a resume from elsewhere compared it
    against another folder."""
    import json
    import shutil

    base = tmp_path / "work"
    (base / "sub").mkdir(parents=True)
    shutil.copytree(data, base / "data")
    monkeypatch.chdir(base)
    assert main(_train("data", "run", tiny_train_argv, "--steps", "1")) == 0
    stored = json.loads((base / "run" / "config.json").read_text())["data"]
    assert Path(stored).is_absolute() and Path(stored) == (base / "data").resolve()
    monkeypatch.chdir(base / "sub")
    assert main(_train("../data", "../run", tiny_train_argv, "--steps", "2", "--resume")) == 0


def test_resume_from_elsewhere_with_a_same_named_other_dataset_is_refused(
    capsys, data, tmp_path, tiny_train_argv, monkeypatch
):
    import shutil

    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        shutil.copytree(data, tmp_path / d / "data")
    monkeypatch.chdir(tmp_path / "a")
    assert main(_train("data", tmp_path / "run", tiny_train_argv, "--steps", "1")) == 0
    capsys.readouterr()
    monkeypatch.chdir(tmp_path / "b")  # `data` here is another dataset of the same name
    fails(capsys, *_train("data", tmp_path / "run", tiny_train_argv, "--steps", "2", "--resume"),
          needles=["trained on", str(tmp_path / "a" / "data")])  # fmt: skip


# --------------------------------------------------------------------------------------------
# a line instead of a traceback: every numeric option checked at parse time, naming it
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "option, needle",
    [
        (["--lr", "-1"], "argument --lr: must be a finite number > 0, got '-1'"),
        (["--lr", "0"], "argument --lr: must be a finite number > 0, got '0'"),
        (["--lr", "nan"], "argument --lr: must be a finite number > 0, got 'nan'"),
        (["--lr", "inf"], "argument --lr: must be a finite number > 0, got 'inf'"),
        (["--beta1", "1.5"], "argument --beta1: must be a number in [0, 1), got '1.5'"),
        (["--beta2", "-0.1"], "argument --beta2: must be a number in [0, 1), got '-0.1'"),
        (["--scale-max", "nan"], "argument --scale-max: must be a finite number >= 1, got 'nan'"),
        (["--objective", "smooth_weight=abc"], "smooth_weight='abc': must be a number"),
        (["--objective", "num_scales=2.5"], "num_scales=2.5: must be an integer"),
        (["--objective", "max_residual=inf"], "max_residual=inf: must be a finite number"),
        (["--objective", "normalize_disp=maybe"], "normalize_disp='maybe': must be true or false"),
        (["--max-residual", "nan"], "argument --max-residual: must be a finite number > 0, got 'nan'"),
    ],
)
def test_bad_numbers_are_named_before_anything_runs(capsys, data, tmp_path, tiny_train_argv, option, needle):
    out = tmp_path / "run"
    fails(capsys, *_train(data, out, tiny_train_argv, "--steps", "1", *option), needles=[needle])
    assert not out.exists()


@pytest.mark.parametrize("command", ["view", "app"])
@pytest.mark.parametrize(
    "option, needle",
    [
        (["--port", "70000"], "argument --port: must be an integer in 0..65535 (0: a free one), got '70000'"),
        (["--port", "-5"], "argument --port: must be an integer in 0..65535 (0: a free one), got '-5'"),
        (
            ["--port", "eighty"],
            "argument --port: must be an integer in 0..65535 (0: a free one), got 'eighty'",
        ),
        (["--host", "not a host"], "--host not a host: cannot resolve it"),
        # TEST-NET-3: an address of no interface here; binding it sends nothing
        (["--host", "203.0.113.7"], "--host 203.0.113.7: refused: it would serve beyond this machine"),
        (
            ["--host", "203.0.113.7", "--allow-remote"],
            "--host 203.0.113.7: cannot bind to it on this machine",
        ),
    ],
)
def test_serving_options_fail_at_once_with_one_line(capsys, data, tmp_path, command, option, needle):
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"")
    argv = ["view", str(rrd)] if command == "view" else ["app", "--data", str(data)]
    t0 = time.monotonic()
    code, _, err = cli(capsys, *argv, *option)  # argparse's own refusal of a bad value is exit 2 too
    assert time.monotonic() - t0 < 10  # no server was started and waited on
    assert code == 2
    assert needle in error_line(err)


# --------------------------------------------------------------------------------------------
# orphans: children die with their parent, even on kill -9
# --------------------------------------------------------------------------------------------


def _children_of(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                continue
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_child_started_with_die_with_parent_ends_when_the_parent_is_killed(tmp_path):
    """The mechanism the demo (its trainings) and essential (its pool) use: kill -9 the parent,
    the child goes too."""
    code = (
        "import subprocess, sys, time\n"
        "from workbench.children import die_with_parent\n"
        "sleeper = [sys.executable, '-c', 'import time; time.sleep(120)']\n"
        "c = subprocess.Popen(sleeper, preexec_fn=die_with_parent)\n"
        "print(c.pid, flush=True); time.sleep(120)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    assert _alive(child)
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(child)


def test_killing_essential_leaves_no_pool_worker(make_synth, tmp_path):
    data = make_synth(tmp_path / "data", scenes=2, frames=40, height=64, width=208, moving=1)
    proc = subprocess.Popen([*SFMWB, "essential", str(data), "--workers", "2", "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 60
    workers: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None:
        workers = [
            c
            for c in _children_of(proc.pid)
            if "resource_tracker" not in Path(f"/proc/{c}/cmdline").read_bytes().decode(errors="replace")
        ]
        if len(workers) >= 2:
            break
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.skip("essential finished before its pool could be seen")
    assert workers, "no pool worker seen"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers)


# --------------------------------------------------------------------------------------------
# an unsafe checkpoint: refused, and the message says why and what to do
# --------------------------------------------------------------------------------------------


class _Pickled:  # any object beyond tensors and containers: weights_only refuses it
    pass


def test_a_checkpoint_with_pickled_objects_is_refused_saying_why(capsys, data, tmp_path):
    path = tmp_path / "unsafe.pt"
    torch.save({"state": _Pickled()}, path)
    line = fails(capsys, "predict", path, data, "--out", tmp_path / "pred", needles=[path, "refused"])
    assert "this file holds pickled Python objects that could run code when loaded" in line
    assert "only weights are loaded" in line
    assert "weights_only" not in line  # not torch's advice to load it anyway
    assert not (tmp_path / "pred").exists()


# --------------------------------------------------------------------------------------------
# a recording is replaced only by a complete one
# --------------------------------------------------------------------------------------------


def _eval_argv(tmp_path, rrd):
    from tests.test_eval_record import _setup

    raw, split, pred = _setup(tmp_path)
    return ["eval", "depth", "--kitti-raw", raw, "--split", split, "--predictions", pred,
            "--record", rrd, "--no-progress"]  # fmt: skip


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_a_failed_evaluation_leaves_the_earlier_recording_whole(capsys, tmp_path, monkeypatch):
    from workbench.errors import WorkbenchError
    from workbench.recording import paths
    from workbench.recording.evaluation import EvaluationRecorder
    from workbench.recording.reader import open_recording

    rrd = tmp_path / "eval.rrd"
    argv = _eval_argv(tmp_path, rrd)
    assert main([str(a) for a in argv]) == 0
    complete = rrd.read_bytes()
    assert open_recording(rrd).steps(paths.FRAME, paths.EVAL_RGB).tolist() == [0, 1]
    capsys.readouterr()

    calls = []

    def fail_on_second(self, frame, *a, **k):
        calls.append(frame)
        if len(calls) == 2:
            raise WorkbenchError(f"{rrd}: cannot write: no space left on device")
        return original(self, frame, *a, **k)

    original = EvaluationRecorder.log_frame
    monkeypatch.setattr(EvaluationRecorder, "log_frame", fail_on_second)
    fails(capsys, *argv, needles=[rrd, "no space left"])
    assert rrd.read_bytes() == complete  # not a half-written stream over the complete recording
    assert _hidden(tmp_path) == []  # and no temporary left


def test_a_killed_evaluation_leaves_the_earlier_recording_and_its_debris_goes_next_time(tmp_path):
    from workbench.recording.evaluation import EvaluationRecorder

    rrd = tmp_path / "eval.rrd"
    rrd.write_bytes(b"a complete recording")
    code = (
        "import sys, time; import numpy as np\n"
        "from workbench.recording.evaluation import EvaluationRecorder\n"
        f"r = EvaluationRecorder.open({str(rrd)!r})\n"
        "K = np.array([[50., 0, 48], [0, 50., 16], [0, 0, 1]])\n"
        "r.log_frame(0, np.zeros((32, 96, 3), np.uint8), K, np.ones((32, 96), np.float32))\n"
        "print('logging', flush=True); time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "logging"
        assert len(_hidden(tmp_path)) == 1  # the recording being written, beside the old one
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert rrd.read_bytes() == b"a complete recording"
    EvaluationRecorder.open(rrd).close(complete=False)  # the next evaluation removes the debris
    assert _hidden(tmp_path) == [] and rrd.read_bytes() == b"a complete recording"


def test_a_training_that_saved_no_checkpoint_does_not_report_success(
    capsys, data, tmp_path, tiny_train_argv, monkeypatch
):
    """Every save refused (here: as non-finite weights are): exit 2 naming the missing last.pt,
    not 'checkpoints in RUN' with none there."""
    from workbench.training import trainer

    monkeypatch.setattr(trainer._Run, "save_finite", lambda self, path, ck: False)
    out = tmp_path / "run"
    fails(
        capsys,
        *_train(data, out, tiny_train_argv, "--steps", "1"),
        needles=[out / "last.pt", "no checkpoint was written"],
    )
    assert not (out / "last.pt").exists()


def _closed_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # nothing listens there once it is closed


@pytest.mark.parametrize("form", ["grpc://127.0.0.1:{port}", "rerun+http://127.0.0.1:{port}/proxy"])
def test_recording_to_an_unreachable_viewer_fails_at_once(capsys, data, tmp_path, tiny_train_argv, form):
    """Rerun would retry in the background and hold the exit; the address is tried first."""
    target = form.format(port=_closed_port())
    out = tmp_path / "run"
    t0 = time.monotonic()
    fails(
        capsys,
        *_train(data, out, tiny_train_argv, "--record", target),
        needles=[target, "no Rerun viewer answers"],
    )
    assert time.monotonic() - t0 < 20
    assert not (out / "last.pt").exists()
    rrd_free = _eval_argv(tmp_path / "eval", target)
    t0 = time.monotonic()
    fails(capsys, *rrd_free, needles=[target, "no Rerun viewer answers"])
    assert time.monotonic() - t0 < 20


# --------------------------------------------------------------------------------------------
# non-finite input is refused where it is read, naming the file
# --------------------------------------------------------------------------------------------


@pytest.fixture
def cached(data, tmp_path):
    """A copy of the data with its five-point and flow caches."""
    import shutil

    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    assert main(["essential", str(copy), "--no-progress", "--workers", "1"]) == 0
    assert main(["flow", str(copy), "--no-progress"]) == 0
    return copy


def _poison_npz(path: Path, key: str, index) -> None:
    import numpy as np

    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays[key] = arrays[key].astype(arrays[key].dtype, copy=True)
    arrays[key][index] = np.nan
    np.savez(path, **arrays)


def test_a_five_point_cache_holding_nan_is_refused_and_recomputed(capsys, cached, tmp_path, tiny_train_argv):
    import numpy as np

    cache = next(cached.rglob("essential_L3_s1.npz"))
    with np.load(cache, allow_pickle=False) as z:  # pair 0 marked usable, its E NaN
        arrays = {k: z[k] for k in z.files}
    arrays["status"][0] = 0
    arrays["E"][0, 0, 0] = np.nan
    np.savez(cache, **arrays)
    capsys.readouterr()
    out = tmp_path / "run"
    fails(capsys, *tiny_train_argv(cached, out, "--variant", "ours", "--steps", "1"),
          needles=[cache, "non-finite E"])  # fmt: skip
    assert not out.exists()
    assert main(["essential", str(cached), "--no-progress", "--workers", "1"]) == 0  # not 'cache valid'
    assert "1 scene(s) computed, 1 skipped" in capsys.readouterr().out  # the damaged one only
    from workbench.data.folders import load_scene
    from workbench.fivepoint import check_cache

    assert check_cache(load_scene(cache.parent), 3, 1) is None


def test_a_flow_cache_holding_nan_is_refused(capsys, cached, tmp_path, tiny_train_argv):
    cache = next(cached.rglob("flow_dis_L3_s1.npz"))
    _poison_npz(cache, "flow", (0, 0, 0, 0))
    capsys.readouterr()
    out = tmp_path / "run"
    fails(capsys, *tiny_train_argv(cached, out, "--variant", "ours-flow", "--steps", "1"),
          needles=[cache, "non-finite flow"])  # fmt: skip
    assert not out.exists()


@pytest.mark.parametrize("damage", ["nan", "negative", "integer"])
def test_ground_truth_depth_that_is_not_finite_metres_is_refused(capsys, data, tmp_path, damage):
    import shutil

    import numpy as np

    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    path = sorted(copy.rglob("depth/*.npy"))[-1]
    depth = np.load(path)
    if damage == "nan":
        depth[0, 0] = np.nan
    elif damage == "negative":
        depth[0, 0] = -1.0
    else:
        depth = depth.astype(np.int32)
    np.save(path, depth)
    pred = tmp_path / "pred.npy"
    from workbench.data.folders import list_scenes

    scenes = list_scenes(copy, "val")
    n = sum(len(s) for s in scenes)
    np.save(pred, np.ones((n, 32, 96), np.float32))
    needle = "float metres" if damage == "integer" else "non-finite or negative"
    fails(capsys, "eval", "depth", "--data", copy, "--split", "val", "--predictions", pred,
          "--no-progress", needles=[path, needle])  # fmt: skip


def test_moving_evaluation_without_motion_masks_says_so(capsys, data, tmp_path):
    import shutil

    import numpy as np

    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    for d in copy.rglob("motion"):
        shutil.rmtree(d)
    from workbench.data.folders import list_scenes

    n = sum(len(s) for s in list_scenes(copy, "val"))
    pred = tmp_path / "pred.npy"
    np.save(pred, np.ones((n, 32, 96), np.float32))
    rrd, out = tmp_path / "eval.rrd", tmp_path / "r.json"
    argv = ["eval", "depth", "--data", copy, "--split", "val", "--predictions", pred, "--moving",
            "--record", rrd, "--json", out, "--no-progress"]  # fmt: skip
    fails(capsys, *argv, needles=["--moving needs motion masks"])
    assert not rrd.exists() and not out.exists() and _hidden(tmp_path) == []


@pytest.mark.parametrize(
    "folder, name, argv",
    [
        ("tum_fr3_office", "rgb.txt", ["prepare", "tum"]),
        ("kitti_raw_0926", "2011_09_26/calib_cam_to_cam.txt", ["prepare", "kitti-raw"]),
        ("kitti_odom_07", "times.txt", ["prepare", "kitti-odometry"]),
    ],
)
def test_a_list_file_that_is_not_utf8_is_one_line(capsys, shared_data, tmp_path, folder, name, argv):
    import shutil

    src = tmp_path / folder
    shutil.copytree(shared_data / folder, src, ignore=shutil.ignore_patterns("*.bin", "0000000[1-7]*.png"))
    for p in src.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    with open(src / name, "ab") as f:
        f.write(b"\xff\xfe not text\n")
    out = tmp_path / "out"
    extra = ["--cam", "0"] if folder == "kitti_odom_07" else []
    fails(capsys, *argv, src, "--out", out, *extra, needles=[src / name, "not UTF-8"])
    assert not out.exists() or not any(out.rglob("*.png"))  # nothing half-written


def test_prepare_refuses_to_keep_a_scene_of_another_size_and_reaps_its_own_debris(
    capsys, shared_data, tmp_path
):
    """A kept scene (no --force) is checked against --height/--width/--fx: the dataset would
    otherwise mix resolutions; the .partial copy a killed prepare left is removed."""
    src = shared_data / "tum_fr3_office"
    out = tmp_path / "tum"
    assert main(["prepare", "tum", str(src), "--out", str(out), "--height", "48", "--width", "64"]) == 0
    (scene,) = [p for p in out.iterdir() if p.is_dir()]
    debris = out / f".{scene.name}.{2**22 + 12345}.k9x2q7wz.partial"  # a dead writer's
    debris.mkdir()
    before = _snapshot(out)
    capsys.readouterr()
    fails(capsys, "prepare", "tum", src, "--out", out, "--height", "96", "--width", "128",
          needles=[scene, "64x48", "128x96", "--force"])  # fmt: skip
    assert not debris.exists()
    fails(capsys, "prepare", "tum", src, "--out", out, "--height", "48", "--width", "64", "--fx", "600",
          needles=[scene / "cam.txt", "other intrinsics"])  # fmt: skip
    assert _snapshot(out) == before  # the scene and the split files untouched
    assert main(["prepare", "tum", str(src), "--out", str(out), "--height", "48", "--width", "64"]) == 0


def test_a_run_killed_before_its_first_checkpoint_starts_afresh_with_the_same_command(
    capsys, data, tmp_path, tiny_train_argv
):
    """config.json and metrics.jsonl without a checkpoint are what a fresh run killed before its
    first save leaves: the same command removes them and trains; another config is refused."""
    out = tmp_path / "run"
    argv = _train(data, out, tiny_train_argv, "--steps", "1")
    code, _, err = cli(capsys, *argv)
    assert code == 0, err
    for name in ("last.pt", "best.pt"):
        (out / name).unlink(missing_ok=True)
    left = _snapshot(out)
    assert {"config.json", "metrics.jsonl"} <= set(left)
    other = _train(data, out, tiny_train_argv, "--steps", "2")
    fails(capsys, *other, needles=[out, "config.json", "of another run"])
    assert _snapshot(out) == left
    code, _, err = cli(capsys, *argv)
    assert code == 0, err
    assert "stopped before its first checkpoint removed; starting afresh" in err
    assert (out / "last.pt").is_file()
