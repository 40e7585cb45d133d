"""`sfmwb eval depth` / `sfmwb eval pose` end to end on real files: KITTI-format trees written
here, ../shared/data, and checkpoints of freshly initialised networks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support.checkpoints import random_checkpoint
from test_kitti_tree import WALL, make_kitti_raw

from workbench.cli import main

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
ODOM = SHARED / "kitti_odom_06"
DATE = "2011_09_26"


def _split(tmp_path: Path, drive: int, frames) -> Path:
    f = tmp_path / "split.txt"
    f.write_text(
        "".join(f"{DATE}/{DATE}_drive_{drive:04d}_sync/image_02/data/{k:010d}.png\n" for k in frames)
    )
    return f


def _checkpoint(path: Path, height=32, width=96, pose_net="PoseNet") -> Path:
    return random_checkpoint(path, height, width, pose_net)


class TestDepthKittiRaw:
    @pytest.fixture()
    def raw(self, tmp_path):
        return make_kitti_raw(tmp_path / "raw", {2: 4})

    def test_perfect_and_scaled(self, raw, tmp_path):
        split = _split(tmp_path, 2, [3, 0, 1])
        np.save(tmp_path / "perfect.npy", np.full((3, 32, 96), WALL, np.float32))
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
                    str(tmp_path / "perfect.npy"),
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 0
        )
        rep = json.loads(out.read_text())
        assert rep["n_images"] == 3 and rep["abs_rel"] == pytest.approx(0, abs=1e-6) and rep["a1"] == 1.0
        for key in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
            assert key in rep and key in rep["images"][0]
        assert rep["images"][0]["frame"].endswith("drive_0002_sync/image_02/data/0000000003")
        assert set(rep["caps"]) == {"80", "50"}
        # one global scale off: perfect after median scaling, 75% abs rel without it
        np.save(tmp_path / "scaled.npy", np.full((3, 32, 96), WALL / 4, np.float32))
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
                    str(tmp_path / "scaled.npy"),
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 0
        )
        rep = json.loads(out.read_text())
        assert rep["abs_rel"] == pytest.approx(0, abs=1e-6) and rep["images"][0]["scale"] == pytest.approx(4)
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
                    str(tmp_path / "scaled.npy"),
                    "--json",
                    str(out),
                    "--no-median-scaling",
                    "--no-progress",
                ]
            )
            == 0
        )
        assert json.loads(out.read_text())["abs_rel"] == pytest.approx(0.75, abs=1e-6)

    def test_pointclouds_and_ply(self, raw, tmp_path):
        split = _split(tmp_path, 2, [1])
        np.save(tmp_path / "p.npy", np.full((1, 32, 96), 3.0, np.float32))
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
                    str(tmp_path / "p.npy"),
                    "--json",
                    str(out),
                    "--pointclouds",
                    "--ply",
                    str(tmp_path / "ply"),
                    "--no-progress",
                ]
            )
            == 0
        )
        pc = json.loads(out.read_text())["pointclouds"]
        assert pc["n_frames"] == 1 and pc["chamfer"] < 0.2 and pc["icp_fitness"] > 0.9
        assert sorted(p.name for p in (tmp_path / "ply").iterdir()) == ["000000_gt.ply", "000000_pred.ply"]

    @pytest.mark.parametrize("bad", ["length", "nan", "negative"])
    def test_bad_predictions(self, raw, tmp_path, bad, capsys):
        split = _split(tmp_path, 2, [0, 1])
        pred = np.full((3 if bad == "length" else 2, 32, 96), 5.0, np.float32)
        if bad == "nan":
            pred[1, 3, 4] = np.nan
        if bad == "negative":
            pred[1, 3, 4] = -1
        np.save(tmp_path / "bad.npy", pred)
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
                    str(tmp_path / "bad.npy"),
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 2
        )
        err = capsys.readouterr().err
        assert "bad.npy" in err
        assert {"length": "3 predictions", "nan": "NaN", "negative": "negative"}[bad] in err
        assert not out.exists() and not list(tmp_path.glob(".r.json*"))

    @pytest.mark.parametrize("missing", ["velodyne", "calib"])
    def test_missing_files(self, raw, tmp_path, missing, capsys):
        split = _split(tmp_path, 2, [0, 1])
        if missing == "velodyne":
            victim = raw / DATE / f"{DATE}_drive_0002_sync" / "velodyne_points" / "data" / "0000000001.bin"
        else:
            victim = raw / DATE / "calib_velo_to_cam.txt"
        victim.unlink()
        np.save(tmp_path / "p.npy", np.full((2, 32, 96), 5.0, np.float32))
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
                    str(tmp_path / "p.npy"),
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 2
        )
        assert victim.name in capsys.readouterr().err
        assert not out.exists()

    def test_frames_txt_orders_rows(self, raw, tmp_path):
        split = _split(tmp_path, 2, [0, 1])
        pred_dir = tmp_path / "pred"
        pred_dir.mkdir()
        # rows named by frames.txt (in another order than the split); then one frame missing: an error
        np.save(
            pred_dir / "depth.npy",
            np.stack([np.full((32, 96), WALL), np.full((32, 96), WALL)]).astype(np.float32),
        )
        (pred_dir / "frames.txt").write_text(
            f"{DATE}_drive_0002_sync_02 0000000001\n{DATE}_drive_0002_sync_02 0000000000\n"
        )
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
                    str(pred_dir / "depth.npy"),
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 0
        )
        assert json.loads(out.read_text())["n_images"] == 2
        (pred_dir / "frames.txt").write_text(
            f"{DATE}_drive_0002_sync_02 0000000001\n{DATE}_drive_0002_sync_02 0000000003\n"
        )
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
                    str(pred_dir / "depth.npy"),
                    "--no-progress",
                ]
            )
            == 2
        )

    def test_checkpoint_through_prepared_test_split(self, raw, tmp_path):
        ckpt = _checkpoint(tmp_path / "m.pt")
        split = _split(tmp_path, 2, [0, 2])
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
                    "--checkpoint",
                    str(ckpt),
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 0
        )
        rep = json.loads(out.read_text())
        assert rep["n_images"] == 2 and 0 <= rep["abs_rel"] < 10 and 0 <= rep["a1"] <= 1


class TestDepthFolders:
    def _folders(self, tmp_path, with_motion=True):
        from workbench.atomic import atomic_directory
        from workbench.data.folders import SceneWriter, write_split

        rng = np.random.default_rng(0)
        K = np.array([[40.0, 0, 47.5], [0, 40.0, 15.5], [0, 0, 1]])
        with atomic_directory(tmp_path / "data" / "s0") as d:
            w = SceneWriter(d, K)
            for _ in range(4):
                depth = rng.uniform(2, 30, (32, 96)).astype(np.float32)
                depth[:3] = 0  # sky
                motion = np.zeros((32, 96), np.uint16)
                motion[10:20, 30:50] = 1
                w.add_frame(
                    rng.integers(0, 255, (32, 96, 3), dtype=np.uint8),
                    pose=np.eye(4),
                    depth=depth,
                    motion=motion if with_motion else None,
                )
            w.close()
        write_split(tmp_path / "data", "val", ["s0"])
        return tmp_path / "data"

    def test_gt_against_itself_with_frames_txt(self, tmp_path):
        from workbench.data.folders import load_scene

        data = self._folders(tmp_path)
        s = load_scene(data / "s0")
        gts = [s.read_depth(i) for i in range(4)]
        pred = np.stack([np.where(g > 0, g, 1.0) for g in gts]).astype(np.float32) * 0.1
        np.save(tmp_path / "depth.npy", pred[::-1].copy())
        (tmp_path / "frames.txt").write_text("".join(f"s0 {k:06d}\n" for k in (3, 2, 1, 0)))
        out = tmp_path / "r.json"
        assert (
            main(
                [
                    "eval",
                    "depth",
                    "--data",
                    str(data),
                    "--predictions",
                    str(tmp_path / "depth.npy"),
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 0
        )
        rep = json.loads(out.read_text())
        assert rep["n_images"] == 4 and rep["abs_rel"] == pytest.approx(0, abs=1e-6)
        assert rep["protocol"]["crop"] == "none"

    def test_moving_auc_with_checkpoint(self, tmp_path):
        data = self._folders(tmp_path)
        ckpt = _checkpoint(tmp_path / "m.pt")
        out = tmp_path / "r.json"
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
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 0
        )
        mv = json.loads(out.read_text())["moving"]
        e = mv["epipolar_weight"]
        assert len(e["per_frame"]) == 2  # targets 1 and 2 have a full snippet
        # scored where the five-point step found an E (these tiny frames may have none)
        assert e["n_frames"] == sum(f["auc"] is not None for f in e["per_frame"])
        assert e["auc_overall"] is None or 0 <= e["auc_overall"] <= 1


@pytest.mark.skipif(not ODOM.is_dir(), reason="../shared/data/kitti_odom_06 absent")
class TestPoseOdometry:
    def test_five_point_atde(self, tmp_path):
        out = tmp_path / "p.json"
        assert (
            main(
                [
                    "eval",
                    "pose",
                    "--kitti-odometry",
                    str(ODOM),
                    "--frames",
                    "12-14",
                    "--five-point",
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 0
        )
        rep = json.loads(out.read_text())
        assert rep["n_snippets"] == 1 and rep["n_pairs_five_point"] == 2
        assert rep["atde_five_point_mean"] < 0.03
        assert rep["ate_mean"] is None and rep["snippets"][0]["frames"] == [12, 13, 14]

    def test_snippet_files_from_scaled_gt(self, tmp_path):
        from workbench.data.folders import read_poses_file
        from workbench.evaluation.predictions import format_snippet

        gt = read_poses_file(ODOM / "poses" / "06.txt")
        pred_dir = tmp_path / "pred"
        pred_dir.mkdir()
        first = np.linalg.inv(gt[12]) @ gt[12:15]
        first[:, :3, 3] *= 0.3  # unknown global scale
        (pred_dir / "000012.txt").write_text(format_snippet([0, 0.1, 0.2], first))
        out = tmp_path / "p.json"
        assert (
            main(
                [
                    "eval",
                    "pose",
                    "--kitti-odometry",
                    str(ODOM),
                    "--predictions",
                    str(pred_dir),
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 0
        )
        rep = json.loads(out.read_text())
        assert rep["ate_mean"] == pytest.approx(0, abs=1e-6) and rep["ate_rmse_mean"] == pytest.approx(
            0, abs=1e-6
        )
        assert rep["atde_mean"] == pytest.approx(0, abs=1e-5) and rep["n_snippets"] == 1
        # a pose file with the wrong number of lines: an error naming it, no report
        (pred_dir / "000012.txt").write_text(format_snippet([0, 0.1], first[:2]) + "0 0 0 0 0 0 0 1\n" * 2)
        out.unlink()
        assert (
            main(
                [
                    "eval",
                    "pose",
                    "--kitti-odometry",
                    str(ODOM),
                    "--predictions",
                    str(pred_dir),
                    "--length",
                    "3",
                    "--json",
                    str(out),
                    "--no-progress",
                ]
            )
            == 2
        )
        assert not out.exists()


def test_pose_on_folders_with_checkpoint(tmp_path):
    import torch

    from workbench.atomic import atomic_directory
    from workbench.data.folders import SceneWriter
    from workbench.geometry import pose_vec_to_mat

    rng = np.random.default_rng(0)
    K = np.array([[40.0, 0, 47.5], [0, 40.0, 15.5], [0, 0, 1]])
    with atomic_directory(tmp_path / "data" / "s0") as d:
        w = SceneWriter(d, K)
        for i in range(5):
            T = pose_vec_to_mat(
                torch.tensor([0.1 * i, 0, 1.0 * i, 0, 0.01 * i, 0], dtype=torch.float64)
            ).numpy()
            w.add_frame(rng.integers(0, 255, (32, 96, 3), dtype=np.uint8), pose=T)
        w.close()
    ckpt = _checkpoint(tmp_path / "m.pt")
    out = tmp_path / "p.json"
    assert (
        main(
            [
                "eval",
                "pose",
                "--data",
                str(tmp_path / "data"),
                "--split",
                "all",
                "--checkpoint",
                str(ckpt),
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads(out.read_text())
    assert rep["n_snippets"] == 3 and rep["length"] == 3
    assert rep["ate_mean"] is not None and rep["ate_rmse_mean"] >= rep["ate_mean"]
    assert len(rep["snippets"][0]["atde"]) == 2
