"""Fault cases: bad input and faults thrown at `sfmwb` as a new user would.

Every case asserts the exit code, the one-line message on stderr (it names the file and what is
wrong; no traceback) and what is, or is not, left on disk. Data: a tiny synthetic world (two
scenes of 6 frames at 32x96), runs of a few steps (`tiny_train_argv`), real files, real sockets
on 127.0.0.1 and real signals. A full disk is simulated by an OSError(ENOSPC) injected at the
write (a small tmpfs needs privileges a test machine may not have).
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from support.cli_faults import cli, error_line, fails

from workbench.cli import main
from workbench.errors import WorkbenchError

SFMWB = [sys.executable, "-m", "workbench"]


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in Path(folder).rglob(".*"))


def dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def write_nan_checkpoint(path: Path) -> Path:
    """A real sfmwb checkpoint whose batch-norm running variance is NaN, written past the guard
    of save_checkpoint (as a trainer without the non-finite check once wrote)."""
    from models.arch import build_networks
    from workbench.atomic import atomic_save_torch
    from workbench.training.checkpoint import make_checkpoint
    from workbench.training.config import TrainConfig

    cfg = TrainConfig(data="x", out="y", variant="norm-only", height=32, width=96, batch_norm="on")
    arch = cfg.arch().to_dict()
    depth, pose = build_networks(arch)
    sd = depth.state_dict()
    key = next(k for k in sd if k.endswith("running_var"))
    sd[key] = torch.full_like(sd[key], float("nan"))
    ckpt = make_checkpoint(
        step=3, variant=cfg.variant, config=cfg.to_dict(), arch=arch, depth_net=sd, pose_net=pose.state_dict()
    )
    atomic_save_torch(path, ckpt)
    return path


def all_tensors_finite(path: Path) -> bool:
    ck = torch.load(path, map_location="cpu", weights_only=True)
    return all(
        bool(torch.isfinite(v).all())
        for net in ("depth_net", "pose_net")
        for v in ck[net].values()
        if v.is_floating_point()
    )


def strict_json(line: str):
    def no_constant(name):
        raise ValueError(f"{name} is not JSON")

    return json.loads(line, parse_constant=no_constant)


# --------------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def data(make_synth, module_tmp) -> Path:
    """Two scenes of 6 frames at 32x96 (one train, one val). Read-only: copy it to change it."""
    return make_synth(module_tmp.mktemp("faults") / "data", scenes=2, frames=6, height=32, width=96, moving=1)


@pytest.fixture
def copy(data, tmp_path) -> Path:
    dst = tmp_path / "data"
    shutil.copytree(data, dst)
    return dst


@pytest.fixture(scope="module")
def nan_ckpt(module_tmp) -> Path:
    return write_nan_checkpoint(module_tmp.mktemp("nanckpt") / "nan.pt")


@pytest.fixture(scope="module")
def run3(data, module_tmp, tiny_train_argv) -> Path:
    """A finished 3-step run (norm-only: no five-point cache). Read-only."""
    out = module_tmp.mktemp("run3") / "run"
    argv = tiny_train_argv(data, out, "--variant", "norm-only", "--steps", "3", "--val-every", "2")
    assert main(argv) == 0
    return out


@pytest.fixture(scope="module")
def diverged(data, module_tmp, tiny_train_argv):
    """A diverging run (batch norm on): --lr 1e30 --max-nonfinite 2 --checkpoint-every 1.
    -> (code, err, out)."""
    import contextlib
    import io

    out = module_tmp.mktemp("diverged") / "run"
    argv = tiny_train_argv(
        data, out, "--variant", "norm-only", "--batch-norm", "on", "--lr", "1e30", "--max-nonfinite", "2",
        "--checkpoint-every", "1", "--steps", "8",
    )  # fmt: skip
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(argv)
    return code, err.getvalue(), out


# --------------------------------------------------------------------------------------------
# model state that must never be saved
# --------------------------------------------------------------------------------------------


def test_skipped_step_leaves_every_weight_and_buffer(data, tmp_path, monkeypatch):
    """Step 2's loss is NaN: after it, every parameter AND buffer (batch norm's running
    statistics, which the training-mode forward updates) equals its value after step 1."""
    import models.arch
    from losses.objective import compute_objective
    from workbench.training.config import TrainConfig
    from workbench.training.observers import BaseObserver
    from workbench.training.trainer import train

    built = []
    real_build = models.arch.build_networks
    monkeypatch.setattr(
        models.arch, "build_networks", lambda arch: built.append(real_build(arch)) or built[-1]
    )
    calls = []

    def objective(*a, **k):
        out = compute_objective(*a, **k)
        calls.append(1)
        return out._replace(total=out.total * float("nan")) if len(calls) == 2 else out

    states = {}

    class Snapshot(BaseObserver):
        def on_step(self, info, batch, model_out, obj):
            depth, pose = built[-1]
            states[info.step] = {
                f"{n}.{k}": v.detach().clone()
                for n, net in (("depth", depth), ("pose", pose))
                for k, v in net.state_dict().items()
            }

    cfg = TrainConfig(
        data=str(data), out=str(tmp_path / "run"), variant="norm-only", batch_norm="on", height=32, width=96,
        batch_size=2, workers=0, progress=False, steps=3, checkpoint_every=100, val_every=100,
    )  # fmt: skip
    train(cfg, observers=[Snapshot()], objective_fn=objective)
    assert sorted(states) == [1, 2, 3]
    running = [k for k in states[1] if "running_mean" in k]
    assert running
    for k in states[1]:
        assert torch.equal(states[1][k], states[2][k]), f"{k} changed in the skipped step 2"
    assert any(not torch.equal(states[2][k], states[3][k]) for k in running)  # step 3 did update


def test_diverging_run_stops_with_one_line_and_saves_nothing_nonfinite(diverged):
    code, err, out = diverged
    assert code == 2
    line = error_line(err)
    assert "non-finite losses in a row" in line and "last.pt" in line
    for name in ("last.pt", "best.pt"):
        if (out / name).exists():
            assert all_tensors_finite(out / name), name
    assert not hidden(out)  # no temporary left


def test_predict_refuses_the_diverged_checkpoint(diverged, tmp_path, data, capsys):
    _, _, out = diverged
    if not (out / "last.pt").exists():
        pytest.skip("the run wrote no checkpoint")
    code, _, err = cli(capsys, "predict", out / "last.pt", data, "--out", tmp_path / "pred")
    if code == 0:  # a checkpoint that predicts is fine, as long as it predicts finite depth
        assert np.isfinite(np.load(tmp_path / "pred" / "depth.npy")).all()
        return
    assert code == 2
    line = error_line(err)
    assert str(out / "last.pt") in line and ("NaN" in line or "non-finite" in line)
    assert not (tmp_path / "pred" / "depth.npy").exists()


def test_metrics_jsonl_is_strict_json_with_null(diverged):
    _, _, out = diverged
    lines = (out / "metrics.jsonl").read_text().splitlines()
    recs = [strict_json(ln) for ln in lines]  # a bare NaN would raise
    skipped = [r for r in recs if r.get("event") == "skipped"]
    assert skipped and all(r["loss"] is None for r in skipped)


def test_save_checkpoint_refuses_nonfinite(tmp_path, nan_ckpt):
    from workbench.training.checkpoint import save_checkpoint

    ck = torch.load(nan_ckpt, map_location="cpu", weights_only=True)
    with pytest.raises(WorkbenchError) as e:
        save_checkpoint(tmp_path / "last.pt", ck)
    assert str(tmp_path / "last.pt") in str(e.value) and "running_var" in str(e.value)
    assert "\n" not in str(e.value)
    assert list(tmp_path.iterdir()) == []  # neither the file nor a temporary


def test_predict_refuses_nonfinite_checkpoint(capsys, tmp_path, data, nan_ckpt):
    fails(
        capsys,
        "predict",
        nan_ckpt,
        data,
        "--out",
        tmp_path / "p",
        needles=[nan_ckpt, "non-finite", "running_var"],
    )
    assert not (tmp_path / "p").exists()


def test_eval_refuses_nonfinite_checkpoint(capsys, tmp_path, data, nan_ckpt):
    report = tmp_path / "r.json"
    fails(capsys, "eval", "depth", "--data", data, "--checkpoint", nan_ckpt, "--split", "all",
          "--json", report,
          "--no-progress", needles=[nan_ckpt, "non-finite"])  # fmt: skip
    assert not report.exists()


def test_app_leaves_out_nonfinite_checkpoint(data, nan_ckpt):
    from workbench.app.server import AppConfig, load_inputs

    logged = []
    inputs = load_inputs(AppConfig(data=data, models=(("nan", nan_ckpt),)), log=logged.append)
    assert inputs.models == []
    assert len(logged) == 1 and str(nan_ckpt) in logged[0] and "non-finite" in logged[0]
    assert "\n" not in logged[0]


def _predictions_folder(folder: Path, data: Path, nan_rows: int | None) -> Path:
    from workbench.data.folders import list_scenes

    scenes = list_scenes(data)
    rows = [(sc.name, sc.frame_stem(i)) for sc in scenes for i in range(len(sc))]
    depth = np.full((len(rows), 32, 96), 5.0, np.float32)
    depth[: len(rows) if nan_rows is None else nan_rows] = np.nan
    folder.mkdir()
    np.save(folder / "depth.npy", depth)
    (folder / "frames.txt").write_text("".join(f"{a} {b}\n" for a, b in rows))
    return folder


def test_app_warns_on_nan_predictions(data, tmp_path):
    from workbench.app.server import AppConfig, load_inputs

    pred = _predictions_folder(tmp_path / "pred", data, nan_rows=2)
    logged = []
    inputs = load_inputs(AppConfig(data=data, models=(("p", pred),)), log=logged.append)
    assert [m.name for m in inputs.models] == ["p"]  # kept, with a warning
    warn = [m for m in logged if m.startswith("warning:")]
    assert len(warn) == 1 and str(pred / "depth.npy") in warn[0] and "2 of 12 rows" in warn[0]


def test_app_refuses_all_nan_predictions(data, tmp_path):
    from workbench.app.folder_source import PredictionsSource

    pred = _predictions_folder(tmp_path / "pred", data, nan_rows=None)
    with pytest.raises(WorkbenchError, match="every row holds NaN"):
        PredictionsSource("p", pred)


@pytest.mark.parametrize("damage", ["zero_row", "negative", "complex", "one_channel_ok"])
def test_app_and_eval_take_the_same_predictions_files(data, tmp_path, capsys, damage):
    """One rule for a predictions file: what eval depth refuses, the app refuses, naming the
    file (before, the app showed a disparity file saved as depth, zeros and all)."""
    from workbench.app.folder_source import PredictionsSource

    pred = _predictions_folder(tmp_path / "pred", data, nan_rows=0)
    depth = np.load(pred / "depth.npy")
    if damage == "zero_row":
        depth[3] = 0.0
    elif damage == "negative":
        depth[5, 0, 0] = -1.0
    elif damage == "complex":
        depth = depth.astype(np.complex64)
    else:  # (N, 1, H, W): accepted by both
        depth = depth[:, None]
    np.save(pred / "depth.npy", depth)
    code, _, err = cli(
        capsys, "eval", "depth", "--data", data, "--split", "val", "--predictions", pred / "depth.npy"
    )
    if damage == "one_channel_ok":
        assert code == 0, err
        assert PredictionsSource("p", pred).warnings == []
        return
    line = error_line(err)
    assert code == 2 and line.startswith(f"error: {pred / 'depth.npy'}: "), line
    with pytest.raises(WorkbenchError) as app_err:
        PredictionsSource("p", pred)
    assert str(app_err.value) == line.removeprefix("error: ")


# --------------------------------------------------------------------------------------------
# one-line errors instead of tracebacks
# --------------------------------------------------------------------------------------------


def _truncate(path: Path) -> None:
    b = path.read_bytes()
    path.write_bytes(b[: len(b) // 2])


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_damaged_image_is_found_before_the_run_folder(capsys, copy, tmp_path, tiny_train_argv, damage):
    frame = copy / "synth_000" / "000003.png"
    if damage == "truncated":
        _truncate(frame)
    else:
        frame.write_bytes(b"this is not a PNG file at all")
    argv = tiny_train_argv(copy, tmp_path / "run", "--variant", "norm-only", "--steps", "2")
    argv[argv.index("--workers") + 1] = "2"  # the default number of DataLoader workers
    fails(capsys, *argv, needles=[frame])
    assert not (tmp_path / "run").exists()  # no config.json / metrics.jsonl of a run that never started


def test_error_in_a_dataloader_worker_is_unwrapped(capsys, copy, tmp_path, tiny_train_argv, monkeypatch):
    """An image that passes the start-up check but fails in a worker: its own one-line message."""
    import workbench.data.dataset as dataset

    monkeypatch.setattr(dataset, "check_scene_images", lambda scene: (32, 96))  # no check
    frame = copy / "synth_000" / "000002.png"
    _truncate(frame)
    argv = tiny_train_argv(copy, tmp_path / "run", "--variant", "norm-only", "--steps", "2")
    argv[argv.index("--workers") + 1] = "2"
    line = fails(capsys, *argv, needles=[frame])
    assert "DataLoader worker" not in line and "Caught" not in line
    assert not (tmp_path / "run" / "last.pt").exists()


def test_text_file_as_checkpoint(capsys, tmp_path, data):
    ck = tmp_path / "model.pt"
    ck.write_text("these are my notes, not weights\n")
    fails(capsys, "predict", ck, data, "--out", tmp_path / "p", needles=[ck, "not a readable checkpoint"])
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("which", ["--dispnet", "--posenet"])
def test_text_file_in_import_checkpoint(capsys, tmp_path, which):
    text = tmp_path / "notes.pth.tar"
    text.write_text("epoch 10\nbest 0.12\n")  # torch.load: IndexError, not an unpickling error
    other = tmp_path / "other.pth.tar"
    other.write_text("these are my notes\n")
    args = {"--dispnet": other, "--posenet": other, which: text}
    out = tmp_path / "imported.pt"
    argv = ["import-checkpoint", *[x for k, v in args.items() for x in (k, v)], "--out", out]
    line = fails(capsys, *argv, needles=["not a readable"])
    assert str(text) in line or str(other) in line
    assert not out.exists()


def test_binary_snippet_pose_file(capsys, tmp_path, data):
    pred = tmp_path / "poses" / "synth_000"
    pred.mkdir(parents=True)
    bad = pred / "000000.txt"
    bad.write_bytes(bytes(range(256)) * 4)
    fails(capsys, "eval", "pose", "--data", data, "--predictions", tmp_path / "poses", "--split", "all",
          "--no-progress", needles=[bad, "not UTF-8"])  # fmt: skip


@pytest.mark.parametrize(
    "argv",
    [
        ["eval", "depth", "--data", "{data}", "--predictions", "{tmp}/none.npy", "--json", "{tmp}/folder"],
        ["eval", "pose", "--data", "{data}", "--five-point", "--json", "{tmp}/folder", "--no-progress"],
        ["essential", "{data}", "--json", "{tmp}/folder", "--no-progress", "--workers", "1"],
        ["import-checkpoint", "--dispnet", "{tmp}/a", "--posenet", "{tmp}/b", "--out", "{tmp}/folder"],
    ],
    ids=["eval-depth-json", "eval-pose-json", "essential-json", "import-checkpoint-out"],
)
def test_output_file_is_an_existing_folder(capsys, tmp_path, copy, argv):
    folder = tmp_path / "folder"
    folder.mkdir()
    for name in ("none.npy", "a", "b"):  # inputs that exist, so that the output is what is refused
        (tmp_path / name).write_bytes(b"")
    argv = [a.format(data=copy, tmp=tmp_path) for a in argv]
    fails(capsys, *argv, needles=[folder, "is a folder"])
    assert list(folder.iterdir()) == []
    assert not list(copy.rglob("essential_*.npz"))  # refused before any work


def test_predict_out_is_a_file(capsys, tmp_path, data, nan_ckpt):
    out = tmp_path / "out"
    out.write_text("x")
    fails(capsys, "predict", nan_ckpt, data, "--out", out, needles=[out, "is a file"])
    assert out.read_text() == "x"


needs_cpu_only = pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")


@needs_cpu_only
def test_device_cuda_without_cuda_predict(capsys, tmp_path, data, nan_ckpt):
    fails(capsys, "predict", nan_ckpt, data, "--out", tmp_path / "p", "--device", "cuda",
          needles=["--device cuda", "CUDA is not available"])  # fmt: skip
    assert not (tmp_path / "p").exists()


@needs_cpu_only
def test_device_cuda_without_cuda_train(capsys, tmp_path, data, tiny_train_argv):
    extra = ("--variant", "norm-only", "--device", "cuda", "--steps", "2")
    argv = tiny_train_argv(data, tmp_path / "run", *extra)
    fails(capsys, *argv, needles=["--device cuda", "CUDA is not available"])
    assert not (tmp_path / "run").exists()


@needs_cpu_only
def test_device_cuda_without_cuda_eval(capsys, tmp_path, data, nan_ckpt):
    fails(capsys, "eval", "pose", "--data", data, "--checkpoint", nan_ckpt, "--device", "cuda",
          "--no-progress",
          needles=["--device cuda", "CUDA is not available"])  # fmt: skip


def test_device_that_does_not_exist(capsys, tmp_path, data, nan_ckpt):
    fails(capsys, "predict", nan_ckpt, data, "--out", tmp_path / "p", "--device", "gpu0",
          needles=["--device gpu0", "not a torch device"])  # fmt: skip


BAD_K = {
    "zero-focal": "0 0 48\n0 50 16\n0 0 1\n",
    "negative-focal": "50 0 48\n0 -50 16\n0 0 1\n",
    "singular": "50 0 48\n0 50 16\n0 0 0\n",
}


@pytest.mark.parametrize("kind", sorted(BAD_K))
def test_bad_cam_txt_in_training(capsys, copy, tmp_path, tiny_train_argv, kind):
    cam = copy / "synth_000" / "cam.txt"
    cam.write_text(BAD_K[kind])
    argv = tiny_train_argv(copy, tmp_path / "run", "--variant", "norm-only", "--steps", "2")
    fails(capsys, *argv, needles=[cam])
    assert not (tmp_path / "run").exists()  # refused before last.pt (or anything) is written


@pytest.mark.parametrize("kind", ["zero-focal", "singular"])
def test_bad_cam_txt_in_essential(capsys, copy, kind):
    cam = copy / "synth_001" / "cam.txt"
    cam.write_text(BAD_K[kind])
    fails(capsys, "essential", copy, "--workers", "1", "--no-progress", needles=[cam])
    assert not list(copy.rglob("essential_*.npz"))


def _enospc_on(monkeypatch, name_part: str):
    """Make the fsync of any atomic write whose temporary name holds `name_part` fail with
    ENOSPC (as a full disk does: the data does not fit when it is flushed)."""
    import workbench.atomic as atomic

    real = os.fsync

    def fsync(fd):
        target = os.readlink(f"/proc/self/fd/{fd}") if os.path.exists(f"/proc/self/fd/{fd}") else ""
        if name_part in Path(target).name:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd)

    monkeypatch.setattr(atomic.os, "fsync", fsync)


def test_disk_full_during_synth(capsys, tmp_path, monkeypatch):
    """The third scene does not fit: one error naming it, and no half dataset (nothing at all)."""
    from workbench.data.folders import SceneWriter

    real = SceneWriter.add_frame

    def add_frame(self, *a, **k):
        if self.count == 2 and "synth_002" in str(self.path):
            raise OSError(errno.ENOSPC, "No space left on device", str(self.path / "000002.png"))
        return real(self, *a, **k)

    monkeypatch.setattr(SceneWriter, "add_frame", add_frame)
    out = tmp_path / "world"
    fails(capsys, "synth", out, "--scenes", "3", "--frames", "4", "--height", "32", "--width", "96",
          needles=[out / "synth_002", "no space left on device"])  # fmt: skip
    assert not out.exists()


def test_disk_full_when_opencv_writes_a_frame(capsys, tmp_path, monkeypatch):
    """cv2.imwrite only returns False on a full disk: the message still says why."""
    import shutil as sh

    import workbench.data.folders as folders

    monkeypatch.setattr(folders.cv2, "imwrite", lambda *a, **k: False)
    monkeypatch.setattr(sh, "disk_usage", lambda p: sh._ntuple_diskusage(10**9, 10**9, 0))
    out = tmp_path / "world"
    fails(capsys, "synth", out, "--scenes", "2", "--frames", "4", "--height", "32", "--width", "96",
          needles=[out / "synth_000" / "000000.png", "no space left on device"])  # fmt: skip
    assert not out.exists()


def test_disk_full_during_a_checkpoint(capsys, tmp_path, data, tiny_train_argv, monkeypatch):
    _enospc_on(monkeypatch, ".last.pt.")
    out = tmp_path / "run"
    fails(capsys, *tiny_train_argv(data, out, "--variant", "norm-only", "--steps", "1"),
          needles=[out / "last.pt", "no space left on device"])  # fmt: skip
    assert not (out / "last.pt").exists() and not hidden(out)  # and no 400 MB temporary


def test_disk_full_during_a_report(capsys, tmp_path, data, monkeypatch):
    _enospc_on(monkeypatch, ".r.json.")
    report = tmp_path / "r.json"
    fails(capsys, "eval", "pose", "--data", data, "--five-point", "--split", "all", "--no-progress",
          "--json", report, needles=[report, "no space left on device"])  # fmt: skip
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--height", "16000", "--width", "16000"], "argument --height: must be an integer in 32..4096"),
        (["--height", "8192", "--width", "32"], "argument --height: must be an integer in 32..4096"),
        (["--height", "2048", "--width", "4096"], "too large"),  # each side fits, the pixels do not
        (["--frames", "100000000"], "argument --frames: must be an integer in 3..100000"),
    ],
    ids=["16000x16000", "8192-high", "2048x4096", "frames"],
)
def test_synth_absurd_size(capsys, tmp_path, args, needle):
    out = tmp_path / "world"
    fails(capsys, "synth", out, *args, needles=["synth", needle])
    assert not out.exists()


# --------------------------------------------------------------------------------------------
# results that were silently wrong or partial
# --------------------------------------------------------------------------------------------


def test_stale_fivepoint_cache_of_another_seed(capsys, make_synth, tmp_path, tiny_train_argv):
    """Same frame names, other pixels (another seed): the copied cache is refused by name."""
    a = make_synth(tmp_path / "a", scenes=2, frames=6, height=32, width=96, moving=1, seed=0)
    b = make_synth(tmp_path / "b", scenes=2, frames=6, height=32, width=96, moving=1, seed=1)
    assert main(["essential", str(a), "--workers", "1", "--no-progress"]) == 0
    for npz in a.rglob("essential_L3_s1.npz"):
        shutil.copy(npz, b / npz.parent.name / npz.name)
    capsys.readouterr()
    fails(capsys, *tiny_train_argv(b, tmp_path / "run", "--variant", "ours", "--steps", "2"),
          needles=[b / "synth_000" / "essential_L3_s1.npz", "stale", "000000.png"])  # fmt: skip
    assert not (tmp_path / "run").exists()


def test_eval_pose_names_missing_snippet_files(capsys, tmp_path, data):
    from workbench.data.folders import list_scenes
    from workbench.data.snippets import snippet_targets
    from workbench.evaluation.predictions import format_snippet

    pred = tmp_path / "pred"
    n = 0
    for sc in list_scenes(data):
        for t in snippet_targets(len(sc), 3, 1):
            frames = [t - 1, t, t + 1]
            T0 = np.linalg.inv(sc.poses[frames[0]])
            text = format_snippet([float(i) for i in frames], np.stack([T0 @ sc.poses[i] for i in frames]))
            (pred / sc.name).mkdir(parents=True, exist_ok=True)
            (pred / sc.name / f"{frames[0]:06d}.txt").write_text(text)
            n += 1
    missing = pred / "synth_001" / "000002.txt"
    missing.unlink()
    report = tmp_path / "r.json"
    code, _, err = cli(capsys, "eval", "pose", "--data", data, "--predictions", pred, "--split", "all",
                       "--no-progress", "--json", report)  # fmt: skip
    assert code == 0
    warn = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert len(warn) == 1 and str(missing) in warn[0] and f"1 of {n}" in warn[0]
    rep = json.loads(report.read_text())
    assert rep["n_missing_files"] == 1 and rep["missing_files"] == [str(missing)]


@pytest.mark.parametrize("command", ["essential", "train"])
def test_root_without_split_files_is_refused(capsys, copy, tmp_path, tiny_train_argv, command):
    (copy / "train.txt").unlink()
    (copy / "val.txt").unlink()
    if command == "essential":
        fails(capsys, "essential", copy, "--workers", "1", "--no-progress", needles=[copy, "train.txt"])
        assert not list(copy.rglob("essential_*.npz"))
    else:
        fails(capsys, *tiny_train_argv(copy, tmp_path / "run", "--variant", "norm-only", "--steps", "2"),
              needles=[copy / "train.txt", "missing"])  # fmt: skip
        assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("force", [False, True])
def test_essential_refuses_a_frame_of_another_size(capsys, copy, force):
    import cv2

    frame = copy / "synth_000" / "000004.png"
    img = cv2.imread(str(frame))
    cv2.imwrite(str(frame), cv2.resize(img, (64, 24)))
    argv = ["essential", copy, "--workers", "1", "--no-progress"] + (["--force"] if force else [])
    fails(capsys, *argv, needles=[frame, "64x24", "cam.txt"])
    assert not list(copy.rglob("essential_*.npz"))


def _snapshot(run: Path) -> dict:
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in run.iterdir()}


def test_resume_with_another_data_folder_is_refused(capsys, run3, copy, tiny_train_argv):
    before = _snapshot(run3)
    config = (run3 / "config.json").read_bytes()
    argv = tiny_train_argv(copy, run3, "--variant", "norm-only", "--steps", "4", "--resume")
    fails(capsys, *argv, needles=[run3 / "last.pt", str(copy), "same DATA"])
    assert _snapshot(run3) == before and (run3 / "config.json").read_bytes() == config


def test_resume_with_fewer_steps_is_refused(capsys, run3, data, tiny_train_argv):
    before = _snapshot(run3)
    config = (run3 / "config.json").read_bytes()
    argv = tiny_train_argv(data, run3, "--variant", "norm-only", "--steps", "2", "--resume")
    fails(capsys, *argv, needles=[run3 / "last.pt", "step 3", "--steps 2"])
    assert _snapshot(run3) == before and (run3 / "config.json").read_bytes() == config


def test_config_json_matches_last_pt(run3):
    cfg = json.loads((run3 / "config.json").read_text())
    ck = torch.load(run3 / "last.pt", map_location="cpu", weights_only=True)
    assert cfg == json.loads(json.dumps(ck["config"]))  # JSON has lists, not tuples


# --------------------------------------------------------------------------------------------
# debris and orphans
# --------------------------------------------------------------------------------------------


def test_stale_checkpoint_temporaries_are_removed_on_resume(capsys, data, tmp_path, tiny_train_argv):
    out = tmp_path / "run"
    assert (
        main(tiny_train_argv(data, out, "--variant", "norm-only", "--steps", "1", "--val-every", "100")) == 0
    )
    stale = [out / f".last.pt.{dead_pid()}.k9x2q7wz.tmp", out / ".best.pt.ab12cd34.tmp"]  # ours, pid-less
    for p in stale:
        p.write_bytes(b"\0" * (1 << 20))
    live = out / f".best.pt.{os.getpid()}.inflight.tmp"  # a writer that is still running: kept
    live.write_bytes(b"\0")
    # not names this tool writes (a user's files): never touched
    users = [out / f".notes.{dead_pid()}.k9x2q7wz.tmp", out / ".a.b.tmp", out / ".last.pt.draft.tmp"]
    for p in users:
        p.write_bytes(b"mine")
    capsys.readouterr()
    code, _, err = cli(
        capsys, *tiny_train_argv(data, out, "--variant", "norm-only", "--steps", "2", "--resume")
    )
    assert code == 0, err
    assert not any(p.exists() for p in stale) and live.exists()
    assert all(p.read_bytes() == b"mine" for p in users)
    assert sum("removed ." in ln for ln in err.splitlines()) == 2


def test_killed_synth_leaves_nothing_the_next_run_trips_on(tmp_path):
    out = tmp_path / "world"
    argv = [*SFMWB, "synth", str(out), "--scenes", "3", "--frames", "40", "--height", "32", "--width", "96"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout.readline().startswith("scene 1/3 written")
        proc.kill()
    finally:
        proc.wait(30)
    assert not (out / "synth_000").exists() and not (out / "train.txt").exists()  # no half dataset
    small = [*SFMWB, "synth", str(out), "--scenes", "2", "--frames", "4", "--height", "32", "--width", "96"]
    again = subprocess.run(small, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in out.iterdir()) == ["synth_000", "synth_001", "train.txt", "val.txt"]


def test_overwrite_removes_debris_of_earlier_versions(capsys, copy):
    debris = [copy / ".synth_000.abc123xy.partial", copy / f".synth.{dead_pid()}.zz9yy8xx.partial"]
    for d in debris:
        d.mkdir()
        (d / "000000.png").write_bytes(b"x")
    code, _, err = cli(capsys, "synth", copy, "--scenes", "2", "--frames", "4", "--height", "32",
                       "--width", "96",
                       "--overwrite")  # fmt: skip
    assert code == 0, err
    assert hidden(copy) == []
    assert len(list((copy / "synth_000").glob("*.png"))) == 4


def _recording(path: Path) -> Path:
    import rerun as rr

    rec = rr.RecordingStream("faults")
    rec.save(str(path))
    for i in range(3):
        rec.set_time("step", sequence=i)
        rec.log("points", rr.Points3D(np.random.default_rng(i).normal(size=(50, 3))))
    rec.flush()
    rec.disconnect()
    del rec
    return path


@pytest.fixture(scope="module")
def rrd(module_tmp) -> Path:
    return _recording(module_tmp.mktemp("rrd") / "rec.rrd")


def _start_view(rrd: Path, *extra: str):
    from workbench.recording.viewer import free_port

    web, grpc = free_port(), free_port()
    proc = subprocess.Popen(
        [*SFMWB, "view", str(rrd), "--port", str(web), "--grpc-port", str(grpc), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    lines = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.strip().startswith("http://"):
            return proc, web, grpc
    proc.kill()
    raise AssertionError(f"view did not start: {lines} {proc.stderr.read()}")


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _children_of(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                status = (d / "status").read_text()
            except OSError:
                continue
            if f"\nPPid:\t{pid}\n" in status and "\nState:\tZ" not in status:
                out.append(int(d.name))
    return out


def _wait_closed(ports, timeout=15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(_listening(p) for p in ports):
            return True
        time.sleep(0.2)
    return False


def test_view_sigterm_stops_the_server(rrd):
    proc, web, grpc = _start_view(rrd)
    servers = _children_of(proc.pid)
    assert servers and _listening(web) and _listening(grpc)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == 0
    assert _wait_closed([web, grpc])
    assert not any(Path(f"/proc/{p}").exists() and "Z" not in _state(p) for p in servers)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text().split("\nState:\t", 1)[1][:1]
    except (OSError, IndexError):
        return "Z"


def test_view_sigkill_takes_the_server_with_it(rrd):
    proc, web, grpc = _start_view(rrd)
    servers = _children_of(proc.pid)
    assert servers
    proc.kill()
    proc.wait(10)
    assert _wait_closed([web, grpc])
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_state(p) != "Z" for p in servers):
        time.sleep(0.2)
    assert all(_state(p) == "Z" for p in servers)  # gone (or a zombie awaiting init)


@pytest.mark.parametrize("flag", ["--port", "--grpc-port"])
def test_view_port_in_use(capsys, rrd, flag):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        fails(capsys, "view", rrd, flag, port, needles=[f"{flag} {port}", "already in use"])


def test_view_refuses_a_5_byte_recording(capsys, tmp_path, rrd):
    short = tmp_path / "short.rrd"
    short.write_bytes(rrd.read_bytes()[:5])
    fails(capsys, "view", short, needles=[short, "truncated"])


def test_view_warns_about_a_truncated_recording(tmp_path, rrd):
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(rrd.read_bytes()[: rrd.stat().st_size // 2])
    proc, web, grpc = _start_view(cut)
    proc.send_signal(signal.SIGTERM)
    proc.wait(20)
    err = proc.stderr.read()
    warn = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert len(warn) == 1 and str(cut) in warn[0] and "truncated" in warn[0]
    assert _wait_closed([web, grpc])


def test_recording_problem_reads_the_message_headers(tmp_path, rrd):
    from workbench.recording.viewer import recording_problem

    assert recording_problem(rrd) is None
    header_only = tmp_path / "h.rrd"
    header_only.write_bytes(rrd.read_bytes()[:12])
    assert "no data" in recording_problem(header_only)
    b = rrd.read_bytes()
    kind, length = struct.unpack_from("<QQ", b, 12)
    unclosed = tmp_path / "u.rrd"
    unclosed.write_bytes(b[: 12 + 16 + length])  # one whole message, no end marker
    assert "not closed" in recording_problem(unclosed)


def test_leftover_process_check_sees_a_stray_process(leftover_processes):
    """The end-of-run check of conftest.py (pytest_sessionfinish) finds a process this run started."""
    stray = subprocess.Popen(["sleep", "60"], start_new_session=True)
    try:
        assert stray.pid in [pid for pid, _ in leftover_processes()]
    finally:
        stray.kill()
        stray.wait()
    assert stray.pid not in [pid for pid, _ in leftover_processes()]


# --------------------------------------------------------------------------------------------
# smaller
# --------------------------------------------------------------------------------------------


def test_metrics_one_line_a_step(run3):
    recs = [strict_json(ln) for ln in (run3 / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in recs if r["event"] == "step"] == [1, 2, 3]


def test_metrics_after_resume_hold_each_line_once(capsys, data, tmp_path, tiny_train_argv):
    out = tmp_path / "run"
    args = ("--variant", "norm-only", "--val-every", "1", "--checkpoint-every", "2")
    assert main(tiny_train_argv(data, out, *args, "--steps", "2")) == 0
    log = out / "metrics.jsonl"
    # a run killed after logging step 3 (and its validation) but before the checkpoint of step 4
    with open(log, "a") as f:
        f.write(
            '{"event": "step", "step": 3, "loss": 1.0}\n{"event": "validation", "step": 3, "val_loss": 1.0}\n'
        )
        f.write('{"event": "step", "st')  # cut off mid-line by the kill
    assert main(tiny_train_argv(data, out, *args, "--steps", "4", "--resume")) == 0
    recs = [strict_json(ln) for ln in log.read_text().splitlines()]
    keys = [(r["event"], r["step"]) for r in recs if r["event"] in ("step", "validation")]
    assert len(keys) == len(set(keys)) and ("validation", 3) in keys and ("validation", 4) in keys


def test_best_pt_holds_no_optimiser_state(run3):
    best = torch.load(run3 / "best.pt", map_location="cpu", weights_only=True)
    last = torch.load(run3 / "last.pt", map_location="cpu", weights_only=True)
    assert best["optimizer"] is None and last["optimizer"] is not None
    assert (run3 / "best.pt").stat().st_size < 0.5 * (run3 / "last.pt").stat().st_size


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_atomic_writes_follow_the_umask(tmp_path, umask):
    from workbench.atomic import atomic_directory, atomic_write_text

    old = os.umask(umask)
    try:
        atomic_write_text(tmp_path / "a.json", "{}")
        with atomic_directory(tmp_path / "scene") as d:
            (d / "x").write_text("x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o666 & ~umask
    assert (tmp_path / "scene").stat().st_mode & 0o777 == 0o777 & ~umask


def test_synth_scene_folders_follow_the_umask(data):
    umask = os.umask(0)
    os.umask(umask)
    assert (data / "synth_000").stat().st_mode & 0o777 == 0o777 & ~umask
    assert (data / "train.txt").stat().st_mode & 0o777 == 0o666 & ~umask
