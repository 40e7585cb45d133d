"""KITTI raw / odometry readers and the velodyne ground-truth depth map (workbench.data.kitti)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from workbench.data import kitti
from workbench.errors import WorkbenchError

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"

# velodyne (x forward, y left, z up) -> camera (x right, y down, z forward)
T_CAM_VELO = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float)
K = np.array([[100.0, 0, 50.0], [0, 100.0, 20.0], [0, 0, 1]])


def _P(K, bx=0.0):
    P = np.zeros((3, 4))
    P[:, :3] = K
    P[0, 3] = -K[0, 0] * bx
    return P


class TestCalib:
    def test_round_trip(self, tmp_path):
        kitti.write_calib_cam_to_cam(tmp_path / "c2c.txt", {2: _P(K), 3: _P(K, 0.54)}, (40, 100))
        kitti.write_calib_velo_to_cam(tmp_path / "v2c.txt", T_CAM_VELO)
        c = kitti.read_cam_to_cam(tmp_path / "c2c.txt", 2)
        assert c.image_size == (40, 100)
        np.testing.assert_allclose(c.K, K)
        np.testing.assert_allclose(kitti.read_cam_to_cam(tmp_path / "c2c.txt", 3).P_rect[0, 3], -54.0)
        np.testing.assert_allclose(kitti.read_velo_to_cam(tmp_path / "v2c.txt"), T_CAM_VELO)

    def test_missing_key_names_file(self, tmp_path):
        (tmp_path / "c2c.txt").write_text("calib_time: x\nR_rect_00: 1 0 0 0 1 0 0 0 1\n")
        with pytest.raises(WorkbenchError, match=r"c2c.txt: no P_rect_02"):
            kitti.read_cam_to_cam(tmp_path / "c2c.txt")
        with pytest.raises(WorkbenchError, match=r"nope.txt: calibration file missing"):
            kitti.read_velo_to_cam(tmp_path / "nope.txt")

    def test_odometry_calib(self, tmp_path):
        kitti.write_odometry_calib(tmp_path / "calib.txt", [_P(K)] * 4)
        c = kitti.read_odometry_calib(tmp_path / "calib.txt")
        np.testing.assert_allclose(c.K(2), K)
        np.testing.assert_allclose(c.Tr, np.eye(4))


class TestDepthMap:
    def test_projection_rounding_nearest_and_bounds(self):
        pts = np.array(
            [
                [10.0, 0.0, 0.0, 0],  # straight ahead: u = 50, v = 20 -> pixel (49, 19) (devkit's -1)
                [5.0, 0.0, 0.0, 0],  # same pixel, nearer: wins
                [20.0, -2.0, -1.0, 0],  # u = 50 + 100*2/20 = 60, v = 20 + 100/20 = 25 -> (59, 24)
                [-10.0, 0.0, 0.0, 0],  # behind: dropped
                [10.0, 10.0, 0.0, 0],  # u = 50 - 100 = -50: outside, dropped
            ],
            np.float32,
        )
        d = kitti.velodyne_depth_map(pts, T_CAM_VELO, np.eye(3), _P(K), (40, 100))
        assert d.dtype == np.float32 and d.shape == (40, 100)
        assert d[19, 49] == pytest.approx(5.0)
        assert d[24, 59] == pytest.approx(20.0)
        assert np.count_nonzero(d) == 2

    def test_velodyne_forward_distance_or_camera_z(self):
        # the camera 0.3 m ahead of the velodyne and 0.1 m below it: x and z differ by 0.3 m
        T = np.eye(4)
        T[:3, :3] = T_CAM_VELO[:3, :3]
        T[:3, 3] = [0.0, 0.1, -0.3]
        pts = np.array([[10.0, 0.0, 0.0, 0], [20.0, -2.0, -1.0, 0]], np.float32)
        x = kitti.velodyne_depth_map(pts, T, np.eye(3), _P(K), (40, 100), pixel_offset=0)
        z = kitti.velodyne_depth_map(pts, T, np.eye(3), _P(K), (40, 100), 0, depth_kind="camera_z")
        assert sorted(x[x > 0].tolist()) == pytest.approx([10.0, 20.0])  # the published default
        assert sorted(z[z > 0].tolist()) == pytest.approx([9.7, 19.7])
        assert np.array_equal(x > 0, z > 0)  # same pixels
        with pytest.raises(ValueError, match="depth_kind"):
            kitti.velodyne_depth_map(pts, T, np.eye(3), _P(K), (40, 100), depth_kind="range")

    def test_raw_tree_and_missing_files(self, tmp_path):
        date, drive = "2011_09_26", "2011_09_26_drive_0001_sync"
        (tmp_path / date / drive / "velodyne_points" / "data").mkdir(parents=True)
        (tmp_path / date / drive / "image_02" / "data").mkdir(parents=True)
        with pytest.raises(WorkbenchError, match="calib_cam_to_cam.txt"):
            kitti.raw_depth_map(tmp_path, date, drive, 3)
        kitti.write_calib_cam_to_cam(tmp_path / date / "calib_cam_to_cam.txt", {2: _P(K)}, (40, 100))
        kitti.write_calib_velo_to_cam(tmp_path / date / "calib_velo_to_cam.txt", T_CAM_VELO)
        with pytest.raises(WorkbenchError, match=r"0000000003.bin: velodyne scan missing"):
            kitti.raw_depth_map(tmp_path, date, drive, 3)
        kitti.write_velodyne(
            tmp_path / date / drive / "velodyne_points" / "data" / "0000000003.bin", np.array([[8.0, 0, 0]])
        )
        d = kitti.raw_depth_map(tmp_path, date, drive, 3)
        assert d[19, 49] == pytest.approx(8.0)
        drives = kitti.list_raw_drives(tmp_path)
        assert [(r.date, r.name, r.short_name) for r in drives] == [(date, drive, "2011_09_26_drive_0001")]
        (tmp_path / date / drive / "velodyne_points" / "data" / "0000000004.bin").write_bytes(b"123456")
        with pytest.raises(WorkbenchError, match="0000000004.bin"):
            kitti.raw_depth_map(tmp_path, date, drive, 4)


class TestSplits:
    def test_eigen_line(self):
        e = kitti.parse_eigen_file_line("2011_09_26/2011_09_26_drive_0002_sync/image_03/data/0000000069.png")
        assert (e.date, e.drive, e.cam, e.frame) == ("2011_09_26", "2011_09_26_drive_0002_sync", 3, 69)
        with pytest.raises(WorkbenchError, match="list.txt:4"):
            kitti.parse_eigen_file_line("garbage", "list.txt:4")

    def test_shipped_lists(self):
        from importlib.resources import files

        d = files("workbench.data") / "splits"
        entries = kitti.read_eigen_files(Path(str(d / "test_files_eigen.txt")))
        assert len(entries) == 697
        scenes = kitti.read_test_scenes(Path(str(d / "test_scenes_eigen.txt")))
        assert len(scenes) == 28 and all("_sync" not in s for s in scenes)
        assert {e.drive.removesuffix("_sync") for e in entries} <= scenes
        static = kitti.read_static_frames(Path(str(d / "static_frames.txt")))
        assert len(static) == 8044 and ("2011_09_26_drive_0009_sync", 386) in static

    @pytest.mark.skipif(not (SHARED / "kitti_splits").is_dir(), reason="../shared/data/kitti_splits absent")
    def test_shipped_lists_equal_the_originals(self):
        from importlib.resources import files

        for name in ("test_files_eigen.txt", "test_scenes_eigen.txt", "static_frames.txt"):
            shipped = Path(str(files("workbench.data") / "splits" / name)).read_bytes()
            assert shipped == (SHARED / "kitti_splits" / name).read_bytes()


@pytest.mark.skipif(not (SHARED / "kitti_odom_06").is_dir(), reason="../shared/data/kitti_odom_06 absent")
def test_odometry_sequence_real():
    seq = kitti.find_odometry_sequence(SHARED / "kitti_odom_06")
    assert seq.name == "06" and seq.frames == (12, 13, 14, 17)
    assert seq.poses.shape == (1101, 4, 4)
    assert seq.K[0, 0] == pytest.approx(707.0912) and "no calib.txt" in seq.K_source
    assert seq.times is not None and len(seq.times) == 1101
