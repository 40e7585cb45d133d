"""The evaluation recording on the real KITTI drive's sparse Velodyne depth: the recorded
ground-truth cloud is the back-projected scan (every reading, or readings evenly sampled when
there are more than the recorder's budget), not a pixel grid that keeps one scan line in eight.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.recording import paths
from workbench.recording.evaluation import EvaluationRecorder, sample_readings
from workbench.recording.reader import open_recording

DRIVE = "2011_09_26/2011_09_26_drive_0000_sync"


@pytest.fixture(scope="module")
def scan(shared_data):
    """(image (375, 1242, 3), sparse depth (375, 1242), K) of the drive's frame 3, as `sfmwb eval
    depth --kitti-raw` loads them."""
    from workbench.data import kitti
    from workbench.data.folders import read_image

    raw = shared_data / "kitti_raw_0926"
    if not (raw / DRIVE).is_dir():
        pytest.skip(f"{raw / DRIVE} is absent")
    date, drive = DRIVE.split("/")
    gt = kitti.raw_depth_map(raw, date, drive, 3, 2, 1, "velodyne_x")
    img = read_image(kitti.resolve_raw_image(raw / DRIVE, 2, 3))
    K = kitti.read_cam_to_cam(raw / date / "calib_cam_to_cam.txt", 2).K
    return img, gt, K


def test_sample_readings_keeps_every_reading_under_the_budget(scan):
    _, gt, _ = scan
    n = int((gt > 0).sum())
    assert 5000 < n < 40000 and (gt > 0).mean() < 0.1  # a sparse scan
    vs, us = sample_readings(gt, n + 1)
    assert len(vs) == n and (gt[vs, us] > 0).all()
    vs, us = sample_readings(gt, 4000)
    assert len(vs) == 4000 and (gt[vs, us] > 0).all()
    assert len(np.unique(vs)) > 0.5 * len(np.unique(np.nonzero(gt)[0]))  # rows of every scan line


def test_recorded_lidar_cloud_is_the_back_projected_scan(scan, tmp_path):
    from workbench.evaluation.pointcloud import backproject_depth

    img, gt, K = scan
    n = int((gt > 0).sum())
    path = tmp_path / "eval.rrd"
    rec = EvaluationRecorder.open(path, run_name="kitti0926", max_points=n)
    pred = np.where(gt > 0, gt, 20.0).astype(np.float32)
    rec.log_frame(0, img, K, pred, gt, metrics={"abs_rel": 0.0}, name="drive frame 3")
    rec.close()
    got = open_recording(path).at(paths.EVAL_POINTS_GT, 0, "frame")
    want, _ = backproject_depth(gt, K)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-3)


def test_training_recording_shows_no_depth_map_for_a_frame_without_a_scan(tmp_path):
    """A snippet whose target has no scan carries an all-zero gt_depth (no reading): the training
    recording clears the GT depth view at that step instead of logging a black map as data."""
    import test_recording_training as T

    from workbench.recording.training import TrainingRecorder

    path = tmp_path / "train.rrd"
    rec = TrainingRecorder.open(path, run_name="no scan", log_images_every=1)
    rec.on_start({"variant": "ours"})
    for step in (1, 2):
        info, batch, out, obj = T.make_step(step)
        if step == 2:
            batch["gt_depth"] = batch["gt_depth"] * 0
        rec.on_step(info, batch, out, obj)
    rec.on_end()
    r = open_recording(path)
    assert (r.at(paths.TARGET_GT_DEPTH, 1) > 0).any()
    with pytest.raises(KeyError):
        r.at(paths.TARGET_GT_DEPTH, 2)
    assert r.at(paths.TARGET_DEPTH, 2).shape == r.at(paths.TARGET_DEPTH, 1).shape  # the rest is there
