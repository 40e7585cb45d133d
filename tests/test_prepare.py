"""`sfmwb prepare ...` on KITTI-format trees written here and on ../shared/data."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from test_kitti_tree import K_RAW, SIZE, make_kitti_raw

from workbench.cli import main
from workbench.data.folders import list_scenes, load_scene, read_split
from workbench.data.prepare import from_kitti_raw as P
from workbench.errors import WorkbenchError

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def test_consecutive_runs():
    assert P.consecutive_runs([1, 2, 3, 5, 6, 9]) == [[1, 2, 3], [5, 6], [9]]
    assert P.consecutive_runs([0, 3, 6, 12], step=3) == [[0, 3, 6], [12]]


class TestKittiRaw:
    def test_train_split(self, tmp_path):
        raw = make_kitti_raw(tmp_path / "raw", {1: 10, 2: 4})  # drive 0002 is an Eigen test scene
        static = tmp_path / "static.txt"
        static.write_text("2011_09_26 2011_09_26_drive_0001_sync 0000000004\n")
        out = tmp_path / "data"
        rc = main(
            [
                "prepare",
                "kitti-raw",
                str(raw),
                "--out",
                str(out),
                "--height",
                "32",
                "--width",
                "96",
                "--static-frames",
                str(static),
            ]
        )
        assert rc == 0
        scenes = sorted(p.name for p in out.iterdir() if (p / "cam.txt").is_file())
        # frame 4 removed: runs 0-3 and 5-9, for cameras 02 and 03; drive 0002 excluded
        assert scenes == [
            "2011_09_26_drive_0001_sync_02_0",
            "2011_09_26_drive_0001_sync_02_1",
            "2011_09_26_drive_0001_sync_03_0",
            "2011_09_26_drive_0001_sync_03_1",
        ]
        s = load_scene(out / "2011_09_26_drive_0001_sync_02_1")
        assert len(s) == 5 and s.poses is None
        img = s.read_image(0)
        assert img.shape == (32, 96, 3)
        # frame 5 of the raw drive, resized
        raw_img = cv2.cvtColor(
            cv2.imread(
                str(
                    raw / "2011_09_26" / "2011_09_26_drive_0001_sync" / "image_02" / "data" / "0000000005.png"
                )
            ),
            cv2.COLOR_BGR2RGB,
        )
        np.testing.assert_array_equal(img, cv2.resize(raw_img, (96, 32), interpolation=cv2.INTER_AREA))
        sx, sy = 96 / SIZE[1], 32 / SIZE[0]
        np.testing.assert_allclose(
            s.K,
            [
                [K_RAW[0, 0] * sx, 0, (K_RAW[0, 2] + 0.5) * sx - 0.5],
                [0, K_RAW[1, 1] * sy, (K_RAW[1, 2] + 0.5) * sy - 0.5],
                [0, 0, 1],
            ],
            atol=1e-6,
        )
        train, val = read_split(out, "train"), read_split(out, "val")
        assert sorted(train + val) == scenes and len(val) == 1
        assert len(list_scenes(out, "train")) == 3
        # a rerun keeps the existing scenes and writes nothing new
        report = P.prepare_kitti_raw(raw, out, P.PrepareConfig(height=32, width=96), static_frames=static)
        assert report.scenes == [] and len(report.skipped_existing) == 4
        # no temporary folders left (the one hidden file is prepare's record of the split lists it wrote)
        assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".sfmwb-splits.json"]

    def test_shipped_static_frames_removed(self, tmp_path):
        # 2011_09_26_drive_0009 frames 386, 387 are static in the shipped list; 0009 is a test
        # scene, so use the list's rule on a training drive name taken from it.
        shipped = (P.splits_dir() / "static_frames.txt").read_text().splitlines()
        from workbench.data.kitti import read_test_scenes

        test = read_test_scenes(P.splits_dir() / "test_scenes_eigen.txt")
        line = next(
            ln
            for ln in shipped
            if ln.split()[1].removesuffix("_sync") not in test and ln.split()[0] == "2011_09_26"
        )
        drive, frame = line.split()[1], int(line.split()[2])
        num = int(drive.split("_")[-2])
        raw = make_kitti_raw(tmp_path / "raw", {num: frame + 4})
        out = tmp_path / "data"
        P.prepare_kitti_raw(raw, out, P.PrepareConfig(height=32, width=96, min_run=1), cams=(2,))
        total = sum(len(load_scene(p)) for p in out.iterdir() if (p / "cam.txt").is_file())
        static_here = sum(1 for ln in shipped if ln.split()[1] == drive and int(ln.split()[2]) < frame + 4)
        assert static_here >= 1 and total == frame + 4 - static_here

    def test_test_split(self, tmp_path):
        raw = make_kitti_raw(tmp_path / "raw", {2: 6})
        files = tmp_path / "test_files.txt"
        files.write_text(
            "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000004.png\n"
            "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000001.png\n"
        )
        out = tmp_path / "test"
        assert (
            main(
                [
                    "prepare",
                    "kitti-raw",
                    str(raw),
                    "--out",
                    str(out),
                    "--split",
                    "test",
                    "--test-files",
                    str(files),
                    "--height",
                    "32",
                    "--width",
                    "96",
                ]
            )
            == 0
        )
        assert read_split(out, "test") == ["2011_09_26_drive_0002_sync_02"]
        s = load_scene(out / "2011_09_26_drive_0002_sync_02")
        assert [p.name for p in s.image_paths] == ["0000000001.png", "0000000004.png"]

    def test_not_a_raw_tree(self, tmp_path):
        with pytest.raises(WorkbenchError, match="not a KITTI raw tree"):
            P.prepare_kitti_raw(tmp_path, tmp_path / "out")


@pytest.mark.skipif(not (SHARED / "tum_fr3_office").is_dir(), reason="../shared/data/tum_fr3_office absent")
def test_prepare_tum_real(tmp_path):
    out = tmp_path / "tum"
    assert (
        main(
            [
                "prepare",
                "tum",
                str(SHARED / "tum_fr3_office"),
                "--out",
                str(out),
                "--stride",
                "3",
                "--height",
                "96",
                "--width",
                "128",
            ]
        )
        == 0
    )
    s = load_scene(out / "tum_fr3_office")
    # frames 2..15 have ground truth; every third from frame 2: 2, 5, 8, 11, 14
    assert len(s) == 5 and s.poses.shape == (5, 4, 4) and s.has_depth
    from workbench.data import tum

    seq = tum.load_tum(SHARED / "tum_fr3_office")
    np.testing.assert_allclose(s.poses, seq.poses[[2, 5, 8, 11, 14]], atol=1e-8)
    d = s.read_depth(0)
    assert d.shape == (96, 128) and 0.3 < np.median(d[d > 0]) < 10
    assert s.K[0, 0] == pytest.approx(535.4 * 128 / 640)


@pytest.mark.skipif(not (SHARED / "kitti_odom_06").is_dir(), reason="../shared/data/kitti_odom_06 absent")
def test_prepare_kitti_odometry_real(tmp_path):
    out = tmp_path / "odom"
    assert (
        main(
            [
                "prepare",
                "kitti-odometry",
                str(SHARED / "kitti_odom_06"),
                "--out",
                str(out),
                "--height",
                "64",
                "--width",
                "208",
            ]
        )
        == 0
    )
    s = load_scene(out / "06")  # frames 12-14 (17 stands alone and is left out)
    assert len(s) == 3
    from workbench.data.folders import read_poses_file

    gt = read_poses_file(SHARED / "kitti_odom_06" / "poses" / "06.txt")
    np.testing.assert_allclose(s.poses, gt[12:15], atol=1e-8)
    assert s.K[0, 0] == pytest.approx(707.0912 * 208 / 1226)
    assert s.read_image(0).shape == (64, 208, 3)


def test_prepare_video_frames(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(5):
        cv2.imwrite(str(frames / f"f{k:03d}.jpg"), np.full((60, 80, 3), 30 * k, np.uint8))
    out = tmp_path / "own"
    assert (
        main(
            [
                "prepare",
                "video",
                str(frames),
                "--out",
                str(out),
                "--fx",
                "70",
                "--height",
                "32",
                "--width",
                "64",
            ]
        )
        == 0
    )
    s = load_scene(out / "frames")
    assert len(s) == 5
    np.testing.assert_allclose(
        s.K,
        [[70 * 0.8, 0, (39.5 + 0.5) * 0.8 - 0.5], [0, 70 * 32 / 60, (29.5 + 0.5) * 32 / 60 - 0.5], [0, 0, 1]],
        atol=1e-6,
    )
    assert main(["prepare", "video", str(frames), "--out", str(tmp_path / "x")]) == 2  # no intrinsics
    Kf = tmp_path / "K.txt"
    Kf.write_text("70 0 40\n0 70 30\n0 0 1\n")
    assert (
        main(
            [
                "prepare",
                "video",
                str(frames),
                "--out",
                str(tmp_path / "y"),
                "--intrinsics",
                str(Kf),
                "--height",
                "32",
                "--width",
                "64",
            ]
        )
        == 0
    )


def test_prepare_video_file(tmp_path):
    path = tmp_path / "clip.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (80, 60))
    if not vw.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for k in range(7):
        vw.write(np.full((60, 80, 3), 30 * k, np.uint8))
    vw.release()
    out = tmp_path / "own"
    assert (
        main(
            [
                "prepare",
                "video",
                str(path),
                "--out",
                str(out),
                "--fx",
                "70",
                "--stride",
                "2",
                "--height",
                "32",
                "--width",
                "64",
            ]
        )
        == 0
    )
    s = load_scene(out / "clip")
    assert len(s) == 4  # frames 0, 2, 4, 6
    assert abs(int(s.read_image(3).mean()) - 180) <= 3
    assert read_split(out, "train") == ["clip"]
