"""Point-cloud comparison (open3d) and PLY export (workbench.evaluation.pointcloud)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.evaluation import pointcloud as PC

K = np.array([[50.0, 0, 31.5], [0, 50.0, 15.5], [0, 0, 1]])


def test_backproject():
    depth = np.zeros((32, 64))
    depth[15, 31] = 2.0  # on the optical axis (cx = 31.5 -> 0.5 px left of it)
    depth[0, 63] = 4.0
    pts, _ = PC.backproject_depth(depth, K)
    np.testing.assert_allclose(
        pts, [[4 * (63 - 31.5) / 50, 4 * (0 - 15.5) / 50, 4.0], [2 * -0.5 / 50, 2 * -0.5 / 50, 2.0]]
    )


def test_identical_clouds():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-5, 5, size=(3000, 3))
    r = PC.compare_clouds(pts, pts, PC.PointCloudConfig(voxel=0))
    assert r["chamfer"] == pytest.approx(0, abs=1e-9)
    assert r["icp_fitness"] == pytest.approx(1.0) and r["icp_rmse"] == pytest.approx(0, abs=1e-6)


def test_shifted_cloud():
    # A plane grid shifted along its normal by 0.05 m: every nearest distance is 0.05; ICP aligns it.
    u, v = np.meshgrid(np.linspace(-2, 2, 41), np.linspace(-1, 1, 21))
    gt = np.stack([u.ravel(), v.ravel(), np.full(u.size, 10.0)], 1)
    gt[:, 2] += 0.3 * gt[:, 0] ** 2  # curved, so ICP has something to lock onto
    pred = gt + np.array([0, 0, 0.05])
    r = PC.compare_clouds(pred, gt, PC.PointCloudConfig(voxel=0, icp_threshold=0.3))
    assert 0.02 < r["pred_to_gt"] <= 0.0501 and 0.02 < r["gt_to_pred"] <= 0.0501
    assert r["icp_fitness"] == pytest.approx(1.0)
    assert r["icp_rmse"] < 0.02  # after alignment the residual is far below the shift


def test_ply_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(100, 3)).astype(np.float32)
    cols = rng.integers(0, 255, size=(100, 3), dtype=np.uint8)
    path = PC.write_ply(tmp_path / "a.ply", pts, cols)
    np.testing.assert_allclose(PC.read_ply_points(path), pts, atol=1e-6)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
