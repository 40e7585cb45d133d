"""`sfmwb eval pose` on real camera frames (KITTI odometry 07, grayscale image_0): the baseline
breakdown of the report (workbench.evaluation.run_pose), the five-point ATDE on driving frames,
snippets longer than the pose net (run_pose.predict_snippet), and scripts/atde_baseline.py.

Six frames of ../shared/data/kitti_odom_07 are copied into a temporary odometry folder (frames
60-65: driving at ~0.8 m a frame, before the turn); nothing is written into ../shared."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from support.checkpoints import random_checkpoint

from workbench.cli import main
from workbench.demo import POSE_KEYS
from workbench.evaluation import pose as P

FRAMES = range(60, 66)
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "atde_baseline.py"
# the keys workbench.demo.results_entry reads, and the snippets
OLD_KEYS = (*POSE_KEYS, "n_snippets", "snippets")


# KITTI's poses have 7 significant digits, so their rotations are orthonormal to ~1e-7 only: the
# workbench inverts with R^T, these tests with np.linalg.inv, and they agree to about that
REL = 1e-6


def _poses(path: Path) -> np.ndarray:
    """KITTI poses file (3x4 row-major per line) -> (N, 4, 4), read here without the workbench."""
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3] = rows
    return T


def _check_bins(rep: dict, key: str, quantity: str) -> None:
    """Every bin of rep[key] agrees with the per-pair values: counts, medians, means."""
    pairs = rep["pairs"]
    bins = rep[key]["bins"]
    assert sum(b["n_pairs"] for b in bins) == len(pairs)
    for b in bins:
        hi = np.inf if b["hi"] is None else b["hi"]
        inside = [p for p in pairs if b["lo"] <= p[quantity] < hi]
        assert len(inside) == b["n_pairs"] > 0
        assert b["motion_median"] == pytest.approx(np.median([p[quantity] for p in inside]))
        for col in ("atde_five_point", "atde"):
            vals = [p[col] for p in inside if p[col] is not None]
            assert b[f"n_{col}"] == len(vals)
            if vals:
                assert b[f"{col}_median"] == pytest.approx(np.median(vals))
                assert b[f"{col}_mean"] == pytest.approx(np.mean(vals))
            else:
                assert b[f"{col}_median"] is None


@pytest.fixture(scope="module")
def odometry(shared_data, module_tmp):
    """An odometry sequence folder with frames 60-65 of kitti_odom_07 (image_0 only)."""
    src = shared_data / "kitti_odom_07"
    if not src.is_dir():
        pytest.skip(f"{src}: KITTI odometry 07 sample not present")
    root = module_tmp.mktemp("kitti07")
    (root / "image_0").mkdir()
    for f in FRAMES:
        shutil.copy(src / "image_0" / f"{f:06d}.png", root / "image_0" / f"{f:06d}.png")
    (root / "poses").mkdir()
    for name in ("calib.txt", "times.txt", "poses/07.txt"):
        shutil.copy(src / name, root / name)
    return root


@pytest.fixture(scope="module")
def odometry_report(odometry, module_tmp):
    """`eval pose --kitti-odometry --five-point` on frames 60-63 at full size (camera found alone)."""
    out = module_tmp.mktemp("rep") / "fp.json"
    args = ["eval", "pose", "--kitti-odometry", str(odometry), "--frames", "60-63", "--five-point"]
    assert main([*args, "--json", str(out), "--no-progress"]) == 0
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def folders(odometry, module_tmp):
    """The six frames prepared into a sequence folder at 128x416, every frame kept."""
    data = module_tmp.mktemp("data")
    args = ["prepare", "kitti-odometry", str(odometry), "--cam", "0", "--out", str(data)]
    assert main([*args, "--min-parallax", "0"]) == 0
    return data


class TestOdometryFivePoint:
    def test_old_keys_and_pairs(self, odometry_report):
        rep = odometry_report
        assert all(k in rep for k in OLD_KEYS)
        assert rep["n_snippets"] == 2 and rep["length"] == 3
        got = [(p["target"], p["source"], p["offset"]) for p in rep["pairs"]]
        assert got == [(61, 60, -1), (61, 62, 1), (62, 61, -1), (62, 63, 1)]
        assert rep["five_point_status"] == {"ok (on the fly)": 4}

    def test_baseline_is_the_true_translation_length(self, odometry_report, odometry):
        T = _poses(odometry / "poses" / "07.txt")
        for p in odometry_report["pairs"]:
            t, s = T[p["target"]], T[p["source"]]
            # the distance between the two camera centres, and the angle of R_src^T R_tgt
            assert p["baseline_m"] == pytest.approx(np.linalg.norm(t[:3, 3] - s[:3, 3]), rel=REL)
            w = cv2.Rodrigues(s[:3, :3].T @ t[:3, :3])[0]  # the rotation vector: its norm is the angle
            assert p["rotation_rad"] == pytest.approx(np.linalg.norm(w), rel=1e-4)
            assert 0.6 < p["baseline_m"] < 1.0  # driving, ~0.8 m a frame
        snip = odometry_report["snippets"][0]
        assert snip["baseline_m"] == [p["baseline_m"] for p in odometry_report["pairs"][:2]]

    def test_five_point_small_on_driving_frames(self, odometry_report):
        fp = [p["atde_five_point"] for p in odometry_report["pairs"]]
        assert all(a is not None and a < 0.03 for a in fp), fp  # the paper's mean is 0.0204
        assert odometry_report["atde_five_point_mean"] == pytest.approx(np.mean(fp))

    def test_bins_agree_with_pairs(self, odometry_report):
        _check_bins(odometry_report, "by_baseline", "baseline_m")
        _check_bins(odometry_report, "by_rotation", "rotation_rad")
        (b,) = odometry_report["by_baseline"]["bins"]  # all four pairs in 0.5-1 m
        assert (b["lo"], b["hi"]) == (0.5, 1.0)

    def test_reference_predictors(self, odometry_report, odometry):
        refs = odometry_report["reference_predictors"]
        T = _poses(odometry / "poses" / "07.txt")
        # zero motion: scale 0, so each snippet's ATE is sqrt(sum ||gt_i||^2) / n
        want = []
        for first in (60, 61):
            xyz = (np.linalg.inv(T[first]) @ T[first : first + 3])[:, :3, 3]
            want.append(np.sqrt((xyz**2).sum()) / 3)
        assert refs["zero_motion"]["ate_mean"] == pytest.approx(np.mean(want), rel=REL)
        assert refs["zero_motion"]["atde_mean"] is None
        fwd = [p["atde_constant_forward"] for p in odometry_report["pairs"]]
        assert refs["constant_forward"]["atde_mean"] == pytest.approx(np.mean(fwd))

    def test_two_cameras_without_image_2_ask_for_cam(self, odometry, tmp_path, capsys):
        root = tmp_path / "seq"
        shutil.copytree(odometry, root)
        (root / "image_1").mkdir()
        assert main(["eval", "pose", "--kitti-odometry", str(root), "--five-point", "--no-progress"]) == 2
        assert f"{root}: no image_2/" in capsys.readouterr().err


class TestFolderCheckpoint:
    @pytest.fixture(scope="class")
    @classmethod
    def ckpt(cls, module_tmp):
        return random_checkpoint(module_tmp.mktemp("ckpt") / "m.pt")

    @pytest.mark.parametrize("length", [3, 5])
    def test_network_and_five_point(self, folders, ckpt, tmp_path, length, capsys):
        out = tmp_path / "r.json"
        args = ["eval", "pose", "--data", str(folders), "--split", "all", "--checkpoint", str(ckpt)]
        fp = ["--five-point"] if length == 3 else []  # on the fly, the slow part: at 3 frames only
        assert main([*args, *fp, "--length", str(length), "--json", str(out), "--no-progress"]) == 0
        printed = capsys.readouterr().out
        assert "ATDE by baseline" in printed and "constant forward (no image)" in printed
        rep = json.loads(out.read_text())
        assert all(k in rep for k in OLD_KEYS)
        assert rep["n_snippets"] == len(FRAMES) - length + 1
        assert rep["composed_from"] == (None if length == 3 else 3)
        half = length // 2
        offsets = sorted({p["offset"] for p in rep["pairs"]})
        assert offsets == [o for o in range(-half, half + 1) if o]
        assert len(rep["pairs"]) == rep["n_snippets"] * (length - 1)
        # the untrained net still predicts every pair; the five-point algorithm is good here
        assert all(p["atde"] is not None for p in rep["pairs"])
        if length == 3:
            assert np.median([p["atde_five_point"] for p in rep["pairs"]]) < 0.03
        else:
            assert all(p["atde_five_point"] is None for p in rep["pairs"])
        _check_bins(rep, "by_baseline", "baseline_m")
        # poses.txt of the prepared folder is T_world_cam of the kept frames, 0-based
        T = _poses(folders / "07" / "poses.txt")
        for p in rep["pairs"]:
            i, j = p["target"], p["source"]
            assert p["baseline_m"] == pytest.approx(np.linalg.norm(T[i][:3, 3] - T[j][:3, 3]), rel=REL)
        far = [p["baseline_m"] for p in rep["pairs"] if abs(p["offset"]) == half]
        assert min(far) > 0.6 * half


class _WindowModel:
    """A stand-in pose net of 3 views that returns the true T_src_tgt of its window; its
    'images' are frame numbers."""

    num_views = 3

    def __init__(self, T_world: np.ndarray):
        self.T = T_world

    def predict_poses(self, frames):
        t, srcs = frames[1], (frames[0], frames[2])
        return np.stack([np.linalg.inv(self.T[s]) @ self.T[t] for s in srcs])


def test_longer_snippets_chain_windows(shared_data):
    """predict_snippet of a 5-frame snippet from a 3-view net: the two windows chained give the
    true poses in the first frame when each window is exact."""
    from workbench.evaluation.run_pose import predict_snippet

    path = shared_data / "kitti_odom_07" / "poses" / "07.txt"
    if not path.is_file():
        pytest.skip(f"{path}: KITTI odometry 07 poses not present")
    T = _poses(path)
    model = _WindowModel(T)
    for first in (0, 85, 150):  # slow start, the turn, the end
        frames = list(range(first, first + 5))
        got = predict_snippet(model, frames)
        want = np.linalg.inv(T[first])[None] @ T[frames]
        np.testing.assert_allclose(got, want, atol=REL)
        assert P.snippet_ate(want[:, :3, 3], got[:, :3, 3])[0] == pytest.approx(0, abs=REL)
    with pytest.raises(ValueError, match="4 images"):
        predict_snippet(model, [0, 1, 2, 3])


class TestPlotScript:
    def _run(self, *args):
        return subprocess.run(
            [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=120
        )

    def test_writes_png(self, odometry_report, tmp_path):
        rep = tmp_path / "k07.json"
        rep.write_text(json.dumps(odometry_report))
        png = tmp_path / "fig" / "atde.png"
        r = self._run(f"k07={rep}", "--out", str(png))
        assert r.returncode == 0, r.stderr
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000

    def test_report_without_the_new_keys_is_refused(self, odometry_report, tmp_path):
        old = {k: v for k, v in odometry_report.items() if k not in ("pairs", "by_baseline", "by_rotation")}
        bad = tmp_path / "old.json"
        bad.write_text(json.dumps(old))
        png = tmp_path / "fig" / "none.png"
        for path in (bad, tmp_path / "absent.json"):
            r = self._run(str(path), "--out", str(png))
            err = r.stderr.strip().splitlines()
            assert r.returncode == 2 and len(err) == 1 and str(path) in err[0], r.stderr
        assert not png.parent.exists() or not any(png.parent.iterdir())
