"""`sfmwb eval ... --record`: the evaluation recording, read back; no rerun import without it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from support.cli_faults import cli, error_line
from test_kitti_tree import WALL, make_kitti_raw

from workbench.cli import main

DATE = "2011_09_26"


def _setup(tmp_path: Path):
    raw = make_kitti_raw(tmp_path / "raw", {2: 3})
    split = tmp_path / "split.txt"
    split.write_text("".join(f"{DATE}/{DATE}_drive_0002_sync/image_02/data/{k:010d}.png\n" for k in (0, 2)))
    pred = np.full((2, 32, 96), WALL / 2, np.float32)
    pred[1] *= 1.5
    np.save(tmp_path / "p.npy", pred)
    return raw, split, tmp_path / "p.npy"


def test_record_read_back(tmp_path):
    from workbench.recording import paths
    from workbench.recording.reader import open_recording

    raw, split, pred = _setup(tmp_path)
    rrd = tmp_path / "eval.rrd"
    out = tmp_path / "r.json"
    assert (
        main(
            [
                "eval",
                "depth",
                "--kitti-raw",
                str(raw),
                "--split",
                str(split),
                "--predictions",
                str(pred),
                "--record",
                str(rrd),
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads(out.read_text())
    rec = open_recording(rrd)
    assert rec.steps(paths.FRAME, paths.EVAL_RGB).tolist() == [0, 1]
    steps, values = rec.scalars(paths.eval_metric_path("abs_rel"), paths.FRAME)
    assert steps.tolist() == [0, 1]
    np.testing.assert_allclose(values, [im["abs_rel"] for im in rep["images"]], atol=1e-6)
    summary = rec.static(paths.EVAL_SUMMARY)
    assert "abs rel" in str(summary)


def test_no_rerun_import_without_record(tmp_path):
    raw, split, pred = _setup(tmp_path)
    code = (
        "import sys; from workbench.cli import main; "
        f"rc = main(['eval', 'depth', '--kitti-raw', {str(raw)!r}, '--split', {str(split)!r}, "
        f"'--predictions', {str(pred)!r}, '--no-progress']); "
        "assert rc == 0, rc; assert 'rerun' not in sys.modules, 'rerun imported'; print('ok')"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith("ok")


def test_record_to_unwritable_path_fails_before_work(tmp_path, capsys):
    raw, split, pred = _setup(tmp_path)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = tmp_path / "r.json"
    rc, _, err = cli(
        capsys,
        *["eval", "depth", "--kitti-raw", raw, "--split", split, "--predictions", pred],
        *["--record", blocker / "eval.rrd", "--json", out, "--no-progress"],
    )
    assert rc == 2, err  # refused as --record is read, before any work
    assert f"argument --record: '{blocker / 'eval.rrd'}': '{blocker}' is a file" in error_line(err)
    assert not out.exists()


def test_moving_with_explainability_recorded(tmp_path):
    """A PoseExpNet checkpoint: AUC of the epipolar weight and of the inverted explainability
    mask; the weight map and the motion mask land in the recording on the frames scored."""
    from test_eval_cli import TestDepthFolders, _checkpoint

    from workbench.recording import paths
    from workbench.recording.reader import open_recording

    data = TestDepthFolders()._folders(tmp_path)
    ckpt = _checkpoint(tmp_path / "exp.pt", pose_net="PoseExpNet")
    rrd, out = tmp_path / "m.rrd", tmp_path / "m.json"
    assert (
        main(
            [
                "eval",
                "depth",
                "--data",
                str(data),
                "--checkpoint",
                str(ckpt),
                "--moving",
                "--record",
                str(rrd),
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    mv = json.loads(out.read_text())["moving"]
    for name in ("epipolar_weight", "explainability_inverted"):
        assert [f["frame"] for f in mv[name]["per_frame"]] == ["s0 000001", "s0 000002"]
        assert all(f["auc"] is None or 0 <= f["auc"] <= 1 for f in mv[name]["per_frame"])
    assert mv["explainability_inverted"]["n_frames"] == 2
    # a frame without a usable five-point E has no epipolar AUC (its weight is 1 everywhere)
    epi = mv["epipolar_weight"]
    assert epi["n_frames"] == sum(f["auc"] is not None for f in epi["per_frame"])
    rec = open_recording(rrd)
    assert rec.steps(paths.FRAME, paths.EVAL_EPI_WEIGHT).tolist() == [1, 2]
    assert rec.steps(paths.FRAME, paths.EVAL_MOTION).tolist() == [1, 2]
    # the flow-epipolar residual (float32 px, NaN where none) and the auto-mask of the warp
    assert rec.steps(paths.FRAME, paths.EVAL_FLOW_RESIDUAL).tolist() == [1, 2]
    assert rec.steps(paths.FRAME, paths.EVAL_AUTO_MASK).tolist() == [1, 2]
    H, W = rec.at(paths.EVAL_RGB, 1, paths.FRAME).shape[:2]
    flows = [rec.at(paths.EVAL_FLOW_RESIDUAL, k, paths.FRAME) for k in (1, 2)]
    masks = [rec.at(paths.EVAL_AUTO_MASK, k, paths.FRAME) for k in (1, 2)]
    assert all(f.shape == (H, W) and f.dtype == np.float32 for f in flows)
    assert all(m.shape == (H, W) and set(np.unique(m)) <= {0, 255} for m in masks)
    # identity poses give no five-point E here: no residual (values: tests/test_eval_moving.py)
    assert not any(np.isfinite(f).any() for f in flows)
    assert any(0 < (m > 127).mean() < 1 for m in masks)


def test_pose_trajectories_recorded(tmp_path):
    from test_eval_datasets import _gt_snippet_files

    from workbench.atomic import atomic_directory
    from workbench.data.folders import SceneWriter, load_scene
    from workbench.recording import paths
    from workbench.recording.reader import open_recording

    K = np.array([[40.0, 0, 47.5], [0, 40.0, 15.5], [0, 0, 1]])
    with atomic_directory(tmp_path / "data" / "s0") as d:
        w = SceneWriter(d, K)
        for i in range(6):
            T = np.eye(4)
            T[:3, 3] = [0.1 * i, 0, 1.0 * i]
            w.add_frame(np.zeros((32, 96, 3), np.uint8), pose=T)
        w.close()
    scene = load_scene(tmp_path / "data" / "s0")
    _gt_snippet_files(scene, tmp_path / "pred" / "s0", 3, 0.5)
    rrd = tmp_path / "p.rrd"
    assert (
        main(
            [
                "eval",
                "pose",
                "--data",
                str(tmp_path / "data"),
                "--split",
                "all",
                "--predictions",
                str(tmp_path / "pred"),
                "--record",
                str(rrd),
                "--no-progress",
            ]
        )
        == 0
    )
    rec = open_recording(rrd)
    assert "abs" not in str(rec.static(paths.EVAL_SUMMARY)) and "ATE" in str(rec.static(paths.EVAL_SUMMARY))
    pred = np.asarray(rec.static(paths.EVAL_TRAJ_PRED)[0])
    gt = np.asarray(rec.static(paths.EVAL_TRAJ_GT)[0])
    # scaled ground-truth snippets, chained with their ATE scales: the ground-truth path
    np.testing.assert_allclose(gt, [[0.1 * i, 0, 1.0 * i] for i in range(5)], atol=1e-6)
    np.testing.assert_allclose(pred, gt, atol=1e-5)
