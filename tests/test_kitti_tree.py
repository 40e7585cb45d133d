"""A tiny KITTI raw tree written file by file (the real formats), shared by the prepare and eval
tests, and a check that the readers see it as KITTI."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from workbench.data import kitti

# velodyne (x forward, y left, z up) -> camera 0 (x right, y down, z forward)
T_CAM_VELO = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float)
SIZE = (40, 100)  # H, W of the rectified images
K_RAW = np.array([[50.0, 0, 49.5], [0, 50.0, 19.5], [0, 0, 1]])
WALL = 10.0  # metres: every LiDAR point lies on a wall this far ahead


def make_kitti_raw(root: Path, drives: dict[str, int], date: str = "2011_09_26", wall: float = WALL) -> Path:
    """Write RAW/<date>/... with the given {drive number: frame count}, cameras 02 and 03 and
    velodyne scans of a fronto-parallel wall `wall` metres ahead. Returns root."""
    root = Path(root)
    d = root / date
    d.mkdir(parents=True, exist_ok=True)
    P2 = np.hstack([K_RAW, np.zeros((3, 1))])
    P3 = P2.copy()
    P3[0, 3] = -K_RAW[0, 0] * 0.54
    kitti.write_calib_cam_to_cam(d / "calib_cam_to_cam.txt", {2: P2, 3: P3}, SIZE)
    kitti.write_calib_velo_to_cam(d / "calib_velo_to_cam.txt", T_CAM_VELO)
    ys, zs = np.meshgrid(np.linspace(-9, 9, 120), np.linspace(-3.5, 3.5, 60))
    pts = np.stack([np.full(ys.size, wall), ys.ravel(), zs.ravel()], 1)
    rng = np.random.default_rng(0)
    for num, n in drives.items():
        drive = d / f"{date}_drive_{num:04d}_sync"
        for cam in (2, 3):
            (drive / f"image_{cam:02d}" / "data").mkdir(parents=True, exist_ok=True)
        (drive / "velodyne_points" / "data").mkdir(parents=True, exist_ok=True)
        for f in range(n):
            for cam in (2, 3):
                img = rng.integers(0, 255, size=SIZE + (3,), dtype=np.uint8)
                cv2.imwrite(str(drive / f"image_{cam:02d}" / "data" / f"{f:010d}.png"), img)
            kitti.write_velodyne(drive / "velodyne_points" / "data" / f"{f:010d}.bin", pts)
    return root


def test_tree_reads_as_kitti(tmp_path):
    make_kitti_raw(tmp_path, {1: 3})
    drives = kitti.list_raw_drives(tmp_path)
    assert [d.name for d in drives] == ["2011_09_26_drive_0001_sync"]
    assert kitti.raw_frame_ids(drives[0].path, 3) == [0, 1, 2]
    depth = kitti.raw_depth_map(tmp_path, "2011_09_26", drives[0].name, 1)
    assert depth.shape == SIZE
    assert np.count_nonzero(depth) > 0.5 * depth.size
    np.testing.assert_allclose(depth[depth > 0], WALL, rtol=1e-5)
