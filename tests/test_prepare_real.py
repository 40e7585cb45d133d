"""`sfmwb prepare` on the real camera samples of ../shared/data (a few frames of each, copied to
tmp_path where a test damages them), and the sequence-folder readers of depth that real sensors
give for a subset of frames only."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main
from workbench.data import kitti
from workbench.data.folders import load_scene

SHARED = Path(__file__).parents[1].parent / "shared" / "data"
DATE, DRIVE = "2011_09_26", "2011_09_26_drive_0000_sync"


def _need(folder: str) -> Path:
    path = SHARED / folder
    if not path.is_dir():
        pytest.skip(f"real data sample {folder} not present at {path}")
    return path


def _kitti_raw_copy(dst: Path, frames: range) -> Path:
    """A KITTI raw tree in `dst` with `frames` of the shared drive (images, and scans where the
    sample has them: every third frame)."""
    src = _need("kitti_raw_0926")
    for f in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
        (dst / DATE).mkdir(parents=True, exist_ok=True)
        shutil.copy(src / DATE / f, dst / DATE / f)
    for sub, ext in (("image_02", "png"), ("velodyne_points", "bin")):
        (dst / DATE / DRIVE / sub / "data").mkdir(parents=True)
        for i in frames:
            p = src / DATE / DRIVE / sub / "data" / f"{i:010d}.{ext}"
            if p.is_file():
                shutil.copy(p, dst / DATE / DRIVE / sub / "data" / p.name)
    return dst


def _nothing_written(out: Path) -> bool:
    """No scene, no partial folder, no split file left in `out`."""
    return not out.exists() or not any(out.iterdir())


def _prepare_raw(raw: Path, out: Path, *extra: str) -> int:
    """prepare kitti-raw of camera 02, every frame kept (--min-parallax 0) unless `extra` says."""
    motion = [] if "--min-parallax" in extra else ["--min-parallax", "0"]
    return main(["prepare", "kitti-raw", str(raw), "--out", str(out), "--cams", "2", *motion, *extra])


class TestKittiRawVelodyne:
    def test_depth_for_the_frames_with_a_scan(self, tmp_path, capsys):
        raw = _kitti_raw_copy(tmp_path / "raw", range(7))
        out = tmp_path / "data"
        assert _prepare_raw(raw, out) == 0
        assert "velodyne depth (velodyne_x) for 3 of 7 frames" in capsys.readouterr().out
        scene = load_scene(out / f"{DRIVE}_02")
        assert len(scene) == 7
        assert scene.depth_frames == (0, 3, 6)
        assert scene.has_depth and scene.has_depth_at(3) and not scene.has_depth_at(1)
        d = scene.read_depth(3)
        assert d.shape == (128, 416) and d.dtype == np.float32
        # projected at the output size with the scaled P: each point sits on the full-size
        # projection of the same scan (pixel centres mapped by the resize), to the millimetre
        full = kitti.raw_depth_map(raw, DATE, DRIVE, 3, 2, pixel_offset=0)
        ys, xs = np.nonzero(d)
        assert len(ys) > 5000 and 3 < np.median(d[ys, xs]) < 80
        H, W = full.shape
        fy = np.rint((ys + 0.5) * H / 128 - 0.5).astype(int)
        fx = np.rint((xs + 0.5) * W / 416 - 0.5).astype(int)
        hit = np.zeros(len(ys), bool)
        for dy in range(-2, 3):
            for dx in range(-2, 3):
                g = full[np.clip(fy + dy, 0, H - 1), np.clip(fx + dx, 0, W - 1)]
                hit |= (g > 0) & (np.abs(g - d[ys, xs]) < 1e-3)
        hits = hit.sum()
        assert hits / len(ys) > 0.99

    def test_camera_z(self, tmp_path):
        raw = _kitti_raw_copy(tmp_path / "raw", range(3))
        assert _prepare_raw(raw, tmp_path / "x") == 0
        assert _prepare_raw(raw, tmp_path / "z", "--gt-depth", "camera-z") == 0
        x = load_scene(tmp_path / "x" / f"{DRIVE}_02").read_depth(0)
        z = load_scene(tmp_path / "z" / f"{DRIVE}_02").read_depth(0)
        both = (x > 0) & (z > 0)
        # the camera sits ~0.27 m ahead of the velodyne: z is smaller than x by about that
        assert 0.2 < np.median(x[both] - z[both]) < 0.35

    def test_damaged_scan_names_the_file_and_writes_nothing(self, tmp_path, capsys):
        raw = _kitti_raw_copy(tmp_path / "raw", range(4))
        scan = raw / DATE / DRIVE / "velodyne_points" / "data" / "0000000003.bin"
        scan.write_bytes(scan.read_bytes()[:-6])  # not a whole number of points
        out = tmp_path / "data"
        assert _prepare_raw(raw, out) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and str(scan) in err[0]
        assert _nothing_written(out)

    def test_missing_velo_calibration_names_the_file(self, tmp_path, capsys):
        raw = _kitti_raw_copy(tmp_path / "raw", range(4))
        (raw / DATE / "calib_velo_to_cam.txt").unlink()
        assert _prepare_raw(raw, tmp_path / "data") == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "calib_velo_to_cam.txt" in err[0]
        assert _nothing_written(tmp_path / "data")


@pytest.fixture(scope="module")
def subset_data(tmp_path_factory):
    """A prepared 7-frame KITTI raw scene at 64x208 with depth at frames 0, 3, 6."""
    tmp = tmp_path_factory.mktemp("subset")
    raw = _kitti_raw_copy(tmp / "raw", range(7))
    out = tmp / "data"
    assert _prepare_raw(raw, out, "--height", "64", "--width", "208") == 0
    return out


class TestDepthSubset:
    """Consumers of depth/ on a scene where only some frames have it."""

    def test_eval_items_only_frames_with_depth(self, subset_data):
        from workbench.evaluation.items import folder_items

        items = folder_items(subset_data, "all")
        assert [it.key[1] for it in items] == ["000000", "000003", "000006"]
        assert all(it.load_gt().shape == (64, 208) for it in items)

    def test_heldout_counts_scored_frames(self, subset_data):
        import torch

        from workbench.training.heldout import heldout_depth_score, scenes_with_depth

        scenes = scenes_with_depth([load_scene(subset_data / f"{DRIVE}_02")])
        assert len(scenes) == 1

        class Flat(torch.nn.Module):
            def forward(self, x):
                return [torch.ones(x.shape[0], 1, x.shape[2], x.shape[3])]

        r = heldout_depth_score(Flat(), scenes, 64, 208, torch.device("cpu"))
        assert r["images"] == 3 and r["abs_rel"] > 0

    def test_snippet_batches_zero_depth_where_missing(self, subset_data):
        from workbench.data.dataset import SnippetDataset

        ds = SnippetDataset(subset_data, None, 64, 208, ground_truth=True)
        assert ds.has_depth
        by_target = {int(ds[k]["tgt_index"]): ds[k]["gt_depth"] for k in range(len(ds))}
        assert set(by_target) == {1, 2, 3, 4, 5}
        assert by_target[3].shape == (1, 64, 208) and (by_target[3] > 0).sum() > 1000
        assert all(float(by_target[t].abs().sum()) == 0.0 for t in (1, 2, 4, 5))


# --------------------------------------------------------------------------------------------
# 7-Scenes
# --------------------------------------------------------------------------------------------


def _kitchen_copy(dst: Path, frames: range) -> Path:
    """scene/seq-01 in `dst` with `frames` of the shared kitchen (colour, pose, depth where the
    sample has it: every fourth frame) and camera-intrinsics.txt one level up. -> the seq folder."""
    src = _need("sevenscenes_kitchen")
    seq = dst / "kitchen" / "seq-01"
    seq.mkdir(parents=True)
    shutil.copy(src / "camera-intrinsics.txt", dst / "kitchen" / "camera-intrinsics.txt")
    for i in frames:
        for kind in ("color.jpg", "pose.txt", "depth.png"):
            p = src / "seq-01" / f"frame-{i:06d}.{kind}"
            if p.is_file():
                shutil.copy(p, seq / p.name)
    return seq


def _prepare_7scenes(seq: Path, out: Path, *extra: str) -> int:
    motion = [] if "--min-parallax" in extra else ["--min-parallax", "0"]
    return main(
        [
            "prepare",
            "7scenes",
            str(seq),
            "--out",
            str(out),
            "--height",
            "96",
            "--width",
            "128",
            *motion,
            *extra,
        ]
    )


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("error: ")
    return err[0]


class TestSevenScenes:
    def test_poses_depth_and_K(self, tmp_path, capsys):
        import cv2

        seq = _kitchen_copy(tmp_path / "src", range(13))
        out = tmp_path / "data"
        assert _prepare_7scenes(seq, out, "--stride", "2") == 0
        printed = capsys.readouterr().out
        assert "kitchen_seq-01: depth for 4 of 7 frames" in printed and "not registered" in printed
        scene = load_scene(out / "kitchen_seq-01")
        assert len(scene) == 7 and scene.read_image(0).shape == (96, 128, 3)
        sources = (scene.path / "source_frames.txt").read_text().split()
        assert sources == [f"frame-{f:06d}" for f in range(0, 13, 2)]
        # depth PNGs at frames 0, 4, 8, 12 of the original numbering = prepared 0, 2, 4, 6
        assert scene.depth_frames == (0, 2, 4, 6)
        assert scene.K[0, 0] == pytest.approx(585 * 0.2) and scene.K[1, 1] == pytest.approx(585 * 0.2)
        # half-pixel aligned resize: c' = (c + 0.5) s - 0.5
        assert scene.K[0, 2] == pytest.approx((320 + 0.5) * 0.2 - 0.5)
        from workbench.data.sevenscenes import read_pose

        for k, f in enumerate(range(0, 13, 2)):
            np.testing.assert_allclose(scene.poses[k], read_pose(seq / f"frame-{f:06d}.pose.txt"), atol=1e-8)
        raw = cv2.imread(str(seq / "frame-000004.depth.png"), cv2.IMREAD_UNCHANGED)
        small = cv2.resize(raw, (128, 96), interpolation=cv2.INTER_NEAREST).astype(np.float32) / 1000
        small[small > 65.0] = 0
        np.testing.assert_allclose(scene.read_depth(2), small, atol=1e-6)
        assert train_val(out) == (["kitchen_seq-01"], ["kitchen_seq-01"])

    def test_part_and_phases(self, tmp_path, capsys):
        """--first/--last take a part of the sequence, --phases one scene per phase of the stride:
        every frame of the part in exactly one scene, each scene stepping --stride frames."""
        seq = _kitchen_copy(tmp_path / "src", range(30))
        out = tmp_path / "data"
        assert (
            _prepare_7scenes(
                seq, out, "--stride", "3", "--first", "5", "--last", "22", "--phases", "--name", "k"
            )
            == 0
        )
        names = sorted(p.name for p in out.iterdir() if p.is_dir())
        assert names == ["k_p0", "k_p1", "k_p2"]
        used = []
        for phase, name in enumerate(names):
            sources = (out / name / "source_frames.txt").read_text().split()
            frames = [int(s.removeprefix("frame-")) for s in sources]
            assert frames == list(range(5 + phase, 23, 3))
            used += frames
            scene = load_scene(out / name)
            # depth PNGs every fourth original frame: the prepared frames that fall on one
            assert scene.depth_frames == tuple(k for k, f in enumerate(frames) if f % 4 == 0)
        assert sorted(used) == list(range(5, 23))
        # a range with no frame, or backwards, is one line naming the sequence / the options
        capsys.readouterr()
        assert _prepare_7scenes(seq, tmp_path / "d2", "--first", "100", "--last", "200") == 2
        assert "no frame numbered 100..200" in _one_error_line(capsys)
        assert _prepare_7scenes(seq, tmp_path / "d3", "--first", "9", "--last", "3") == 2
        assert "--first 9 --last 3" in _one_error_line(capsys)
        assert not (tmp_path / "d2").exists() and not (tmp_path / "d3").exists()

    def test_the_users_own_split_is_kept_when_scenes_are_added(self, tmp_path, capsys):
        """prepare rewrites the split lists it wrote itself, but never the user's own: new scenes
        go to train.txt, the user's val.txt stays, and the run says so."""
        seq = _kitchen_copy(tmp_path / "src", range(24))
        out = tmp_path / "data"
        part = ("--stride", "2", "--phases")
        assert _prepare_7scenes(seq, out, *part, "--first", "0", "--last", "7", "--name", "a") == 0
        assert _prepare_7scenes(seq, out, *part, "--first", "8", "--last", "15", "--name", "b") == 0
        ours = train_val(out)  # prepare's own lists: recomputed as scenes come
        assert sorted(ours[0] + ours[1]) == ["a_p0", "a_p1", "b_p0", "b_p1"] and len(ours[1]) == 1
        (out / "train.txt").write_text("a_p1\nb_p0\n")  # the user's choice: b_p1 left out
        (out / "val.txt").write_text("a_p0\n")
        capsys.readouterr()
        assert _prepare_7scenes(seq, out, *part, "--first", "16", "--last", "23", "--name", "c") == 0
        printed = capsys.readouterr().out
        assert (
            "kept your train.txt / val.txt (1 val scenes); new scenes added to train.txt: c_p0, c_p1"
            in printed
        )
        assert train_val(out) == (["a_p1", "b_p0", "c_p0", "c_p1"], ["a_p0"])

    def test_no_reading_values(self, tmp_path):
        import cv2

        seq = _kitchen_copy(tmp_path / "src", range(9))
        png = seq / "frame-000000.depth.png"
        d = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        d[:40, :40] = 65535  # the dataset's second no-reading mark
        cv2.imwrite(str(png), d)
        assert _prepare_7scenes(seq, tmp_path / "data", "--stride", "4") == 0
        depth = load_scene(tmp_path / "data" / "kitchen_seq-01").read_depth(0)
        assert depth[:8, :8].max() == 0 and depth.max() < 10  # metres: no 65.535 m reading

    def test_default_stride_and_motion_note(self, tmp_path, capsys):
        seq = _kitchen_copy(tmp_path / "src", range(32, 57, 8))  # frames stride 8 keeps, moving
        out = tmp_path / "data"
        assert (
            main(["prepare", "7scenes", str(seq), "--out", str(out), "--height", "96", "--width", "128"]) == 0
        )
        printed = capsys.readouterr().out
        assert "of 4 frames dropped as static or slow" in printed
        scene = load_scene(out / "kitchen_seq-01")
        assert scene.depth_frames == tuple(range(len(scene)))  # stride 8: every kept frame has depth

    def test_intrinsics_given_or_missing(self, tmp_path, capsys):
        seq = _kitchen_copy(tmp_path / "src", range(9))
        (seq.parent / "camera-intrinsics.txt").unlink()
        out = tmp_path / "data"
        assert _prepare_7scenes(seq, out, "--stride", "4") == 2
        assert "camera-intrinsics.txt: missing" in _one_error_line(capsys)
        assert _nothing_written(out)
        assert _prepare_7scenes(seq, out, "--stride", "4", "--fx", "585") == 0
        assert load_scene(out / "kitchen_seq-01").K[0, 0] == pytest.approx(117.0)

    @pytest.mark.parametrize(
        "damage, named",
        [
            ("pose_3x4", "frame-000004.pose.txt"),
            ("pose_words", "frame-000004.pose.txt"),
            ("depth_size", "frame-000008.depth.png"),
            ("colour_missing", "frame-000004.color.jpg"),
            ("colour_truncated", "frame-000008.color.jpg"),
        ],
    )
    def test_damaged_input_one_line_nothing_written(self, tmp_path, capsys, damage, named):
        import cv2

        seq = _kitchen_copy(tmp_path / "src", range(13))
        if damage == "pose_3x4":
            (seq / named).write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n")
        elif damage == "pose_words":
            (seq / named).write_text("identity\n")
        elif damage == "depth_size":
            cv2.imwrite(str(seq / named), np.full((240, 320), 1000, np.uint16))
        elif damage == "colour_missing":
            (seq / named).unlink()
        else:
            (seq / named).write_bytes((seq / named).read_bytes()[:2000])
        out = tmp_path / "data"
        assert _prepare_7scenes(seq, out, "--stride", "4") == 2
        line = _one_error_line(capsys)
        assert str(seq / named) in line
        assert _nothing_written(out)


def train_val(out: Path) -> tuple[list[str], list[str]]:
    from workbench.data.folders import read_split

    return read_split(out, "train"), read_split(out, "val")


# --------------------------------------------------------------------------------------------
# Static / slow frames from the images
# --------------------------------------------------------------------------------------------


def _odometry_copy(dst: Path, frames: list[int]) -> Path:
    """A trimmed kitti_odom_07 (image_0 frames `frames`, calib, times, poses)."""
    src = _need("kitti_odom_07")
    (dst / "image_0").mkdir(parents=True)
    (dst / "poses").mkdir()
    for f in ("calib.txt", "times.txt"):
        shutil.copy(src / f, dst / f)
    shutil.copy(src / "poses" / "07.txt", dst / "poses" / "07.txt")
    for i in frames:
        shutil.copy(src / "image_0" / f"{i:06d}.png", dst / "image_0" / f"{i:06d}.png")
    return dst


def test_odometry_slow_start_thinned_driving_kept(tmp_path, capsys):
    """kitti_odom_07 starts at 0.09-0.2 m a frame in a turn, and drives 0.45 m a frame by frame
    40: the slow frames are thinned (every other one kept), the driving ones all kept, and the
    kept poses are those frames' ground truth."""
    root = _odometry_copy(tmp_path / "07", [*range(0, 7), *range(40, 45)])
    out = tmp_path / "data"
    assert (
        main(
            [
                "prepare",
                "kitti-odometry",
                str(root),
                "--cam",
                "0",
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
    printed = capsys.readouterr().out
    slow, fast = load_scene(out / "07_0"), load_scene(out / "07_1")
    assert len(fast) == 5 and "07_1: 0 of 5 frames dropped" in printed
    assert 3 <= len(slow) <= 4 and "07_0: " in printed and "of 7 frames dropped as static or slow" in printed
    from workbench.data.folders import read_poses_file

    gt = read_poses_file(root / "poses" / "07.txt")
    kept = [int(n) for n in (slow.path / "source_frames.txt").read_text().split()]
    assert kept[0] == 0 and all(b - a >= 2 for a, b in zip(kept, kept[1:], strict=False))
    np.testing.assert_allclose(slow.poses, gt[kept], atol=1e-8)  # the kept frames' own poses
    assert (fast.path / "source_frames.txt").read_text().split() == [f"{f:06d}" for f in range(40, 45)]


def test_kitti_raw_cameras_thinned_alike(tmp_path, capsys):
    """Both cameras of a drive share the rig's motion: the run is measured once (camera 02) and
    camera 03 keeps the same frames (here image_03 is a copy of image_02)."""
    raw = _kitti_raw_copy(tmp_path / "raw", range(9))
    drive = raw / DATE / DRIVE
    shutil.copytree(drive / "image_02", drive / "image_03")
    out = tmp_path / "data"
    assert (
        main(["prepare", "kitti-raw", str(raw), "--out", str(out), "--height", "64", "--width", "208"]) == 0
    )
    printed = capsys.readouterr().out
    a, b = load_scene(out / f"{DRIVE}_02"), load_scene(out / f"{DRIVE}_03")
    assert 3 <= len(a) < 9 and len(b) == len(a)  # ~1 px a frame in the queue: thinned
    assert f"{DRIVE}_03: the frames kept in {DRIVE}_02" in printed
    assert a.depth_frames == b.depth_frames


def test_kitti_raw_standing_car_dropped(tmp_path, capsys):
    """The last frames of kitti_raw_0926: the car stands in the queue (< 0.1 px a frame): one
    frame is left of the stretch, too few for a scene, and the report says so."""
    raw = _kitti_raw_copy(tmp_path / "raw", range(70, 76))
    out = tmp_path / "data"
    assert _prepare_raw(raw, out, "--min-parallax", "2") == 2
    line = _one_error_line(capsys)
    assert "nothing was prepared" in line and "1 frames left, fewer than --min-run 3" in line
    assert not (out / f"{DRIVE}_02").exists()
