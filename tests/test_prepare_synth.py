"""prepare kitti-odometry / eval pose --kitti-odometry on the synthetic world's KITTI odometry layout."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.cli import main
from workbench.data import kitti
from workbench.data.folders import load_scene, read_poses_file, read_split
from workbench.evaluation.predictions import format_snippet


@pytest.fixture(scope="module")
def synth_odom(make_synth, module_tmp):
    return make_synth(
        module_tmp.mktemp("synth_odom"), layout="kitti-odometry", scenes=2, frames=6, val_scenes=1
    )


def test_prepare_kitti_odometry_synth(synth_odom, tmp_path):
    out = tmp_path / "data"
    assert (
        main(
            [
                "prepare",
                "kitti-odometry",
                str(synth_odom),
                "--out",
                str(out),
                "--height",
                "32",
                "--width",
                "96",
                "--val",
                "01",
            ]
        )
        == 0
    )
    assert read_split(out, "train") == ["00"] and read_split(out, "val") == ["01"]
    for seq in ("00", "01"):
        s = load_scene(out / seq)
        gt = read_poses_file(synth_odom / "poses" / f"{seq}.txt")
        assert len(s) == 6
        np.testing.assert_allclose(s.poses, gt, atol=1e-8)  # camera 2 coincides with camera 0 here
        K = kitti.read_odometry_calib(synth_odom / "sequences" / seq / "calib.txt").K(2)
        img = kitti.find_odometry_sequence(synth_odom, seq).image_paths[0]
        import cv2

        H, W = cv2.imread(str(img)).shape[:2]
        assert s.K[0, 0] == pytest.approx(K[0, 0] * 96 / W)
        assert s.K[1, 2] == pytest.approx((K[1, 2] + 0.5) * 32 / H - 0.5)


def test_eval_pose_kitti_odometry_synth(synth_odom, tmp_path):
    gt = read_poses_file(synth_odom / "poses" / "00.txt")
    pred = tmp_path / "pred"
    pred.mkdir()
    for f in range(4):
        rel = np.linalg.inv(gt[f])[None] @ gt[f : f + 3]
        rel[:, :3, 3] *= 3.0
        (pred / f"{f:06d}.txt").write_text(format_snippet([0, 0.1, 0.2], rel))
    out = tmp_path / "p.json"
    assert (
        main(
            [
                "eval",
                "pose",
                "--kitti-odometry",
                str(synth_odom),
                "--sequence",
                "00",
                "--predictions",
                str(pred),
                "--five-point",
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads(out.read_text())
    assert rep["n_snippets"] == 4 and rep["ate_mean"] == pytest.approx(0, abs=1e-6)
    # The five-point algorithm on tiny synthetic frames with moving cars fails on the odd pair
    # (an inverted t); an evaluation convention slip would put every pair near pi or pi/2.
    fp = [a for s in rep["snippets"] for a in s["atde_five_point"] if a is not None]
    assert len(fp) == 8 and np.median(fp) < 0.3
