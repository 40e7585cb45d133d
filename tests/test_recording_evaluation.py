"""EvaluationRecorder: frames, metrics, point clouds, trajectories and summary, read back."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from workbench.errors import WorkbenchError
from workbench.recording import paths
from workbench.recording.colormaps import DEPTH_PNG_MAX
from workbench.recording.evaluation import EvaluationRecorder, abs_rel_error_map
from workbench.recording.reader import open_recording

H, W, N = 32, 96, 4


def _frame(i: int):
    rng = np.random.default_rng(i)
    coarse = rng.uniform(0, 255, (H // 8, W // 8, 3)).astype(np.float32)
    import cv2

    img = np.clip(cv2.resize(coarse, (W, H), interpolation=cv2.INTER_LINEAR), 0, 255).astype(np.uint8)
    gt = np.full((H, W), 10.0, np.float32) + np.linspace(0, 20, W, dtype=np.float32)[None]
    gt[: H // 4] = 0  # sky: no GT
    pred = gt * 1.1 + 0.5
    pred[: H // 4] = 50.0
    T = np.eye(4)
    T[2, 3] = 1.5 * i
    return img, pred, gt, T


@pytest.fixture(scope="module")
def recorded(module_tmp):
    path = module_tmp.mktemp("eval") / "eval.rrd"
    K = np.array([[50.0, 0, W / 2 - 0.5], [0, 50.0, H / 2 - 0.5], [0, 0, 1]])
    rec = EvaluationRecorder.open(path, run_name="eval test")
    frames = {}
    for i in range(N):
        img, pred, gt, T = _frame(i)
        weight = 1 + np.random.default_rng(i).uniform(0, 1, (H, W))
        motion = np.zeros((H, W), np.int64)
        motion[10:20, 30:50] = 2
        img_arg = torch.from_numpy(img).permute(2, 0, 1).float() / 127.5 - 1 if i == 1 else img  # both forms
        rec.log_frame(
            i, img_arg, K, torch.from_numpy(pred), gt, metrics={"abs_rel": 0.1 * i, "a1": float("nan")},
            epipolar_weight=weight, motion_mask=motion, T_world_cam=T, T_world_cam_gt=T, name=f"seq {i:06d}",
        )  # fmt: skip
        frames[i] = (img, pred, gt, T, motion)
    xyz = np.array([[0, 0, 1.5 * i] for i in range(N)], np.float32)
    rec.log_trajectories(xyz + 0.1, xyz)
    rec.log_summary({"abs_rel": 0.123, "rmse": 4.5, "frames": N})
    rec.close()
    return open_recording(path), frames, K


def test_frames_and_blueprint(recorded):
    r, frames, K = recorded
    assert r.has_blueprint
    assert "frame" in r.timelines()
    assert r.steps("frame").tolist() == list(range(N))
    for i, (img, pred, gt, T, motion) in frames.items():
        rgb = r.at(paths.EVAL_RGB, i, "frame")
        assert rgb.shape == (H, W, 3) and np.abs(rgb.astype(float) - img).mean() < 4
        np.testing.assert_allclose(r.at(paths.EVAL_DEPTH, i, "frame"), pred, atol=pred.max() / DEPTH_PNG_MAX)
        np.testing.assert_allclose(r.at(paths.EVAL_GT_DEPTH, i, "frame"), gt, atol=gt.max() / DEPTH_PNG_MAX)
        assert r.at(paths.EVAL_ERROR, i, "frame").shape == (H, W, 3)
        assert r.at(paths.EVAL_EPI_WEIGHT, i, "frame").shape == (H, W, 3)
        np.testing.assert_array_equal(r.at(paths.EVAL_MOTION, i, "frame"), motion)
        np.testing.assert_allclose(r.at(paths.EVAL_CAMERA, i, "frame"), T, atol=1e-6)
        np.testing.assert_allclose(r.at(paths.EVAL_IMAGE, i, "frame"), K, rtol=1e-6)
        pts = r.at(paths.EVAL_POINTS_PRED, i, "frame")
        gpts = r.at(paths.EVAL_POINTS_GT, i, "frame")
        assert pts.shape[1] == 3 and len(gpts) < len(pts)  # the GT has no sky
        assert gpts[:, 2].min() >= 10 + T[2, 3] - 1e-3  # in the world frame: shifted by the pose
    assert r.at(paths.EVAL_FRAME_NAME, 2, "frame") == "seq 000002"


def test_metrics_trajectories_summary(recorded):
    r, _, _ = recorded
    steps, v = r.scalars(paths.eval_metric_path("abs_rel"), "frame")
    assert steps.tolist() == list(range(N))
    np.testing.assert_allclose(v, [0.1 * i for i in range(N)])
    assert paths.eval_metric_path("a1") not in r.entities()  # NaN metrics are left out
    pred = r.static(paths.EVAL_TRAJ_PRED)
    gt = r.static(paths.EVAL_TRAJ_GT)
    assert pred[0].shape == (N, 3) and gt[0].shape == (N, 3)
    np.testing.assert_allclose(pred[0] - gt[0], 0.1, atol=1e-6)
    summary = r.static(paths.EVAL_SUMMARY)
    assert "abs_rel" in summary and "0.1230" in summary


def test_error_map():
    gt = np.array([[2.0, 0.0], [4.0, 1.0]])
    pred = np.array([[1.0, 5.0], [4.0, 3.0]])
    e = abs_rel_error_map(pred, gt)
    np.testing.assert_allclose(e[[0, 1, 1], [0, 0, 1]], [0.5, 0.0, 2.0])
    assert np.isnan(e[0, 1])
    with pytest.raises(ValueError):
        abs_rel_error_map(pred, gt[:1])


def test_open_unwritable(tmp_path):
    with pytest.raises(WorkbenchError, match="sfmwb-no-such-dir"):
        EvaluationRecorder.open("/proc/sfmwb-no-such-dir/eval.rrd")
