"""The per-third split of a frame's depth error (workbench.evaluation.image_thirds), and the faults of
scripts/depth_by_image_third.py, which prints it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from workbench.errors import WorkbenchError
from workbench.evaluation.image_thirds import third_errors

ROOT = Path(__file__).resolve().parents[1]


def test_a_third_put_too_far_shows_in_its_ratio_and_error():
    rng = np.random.default_rng(0)
    gt = rng.uniform(5, 40, size=(12, 30))
    gt[::3, ::4] = 0  # no reading
    pred = gt.copy()
    pred[:, 20:] *= 2.0  # the right third twice too far
    out = third_errors(pred, gt)
    # one scale for the whole frame: the right third stays twice as far as the rest
    assert out["right"]["ratio"] / out["left"]["ratio"] == pytest.approx(2.0)
    assert out["centre"]["ratio"] == pytest.approx(out["left"]["ratio"]) and out["right"]["ratio"] > 1.5
    assert out["right"]["abs_rel"] > 0.5 > out["left"]["abs_rel"]
    assert sum(v["n"] for v in out.values()) == int((gt > 0).sum())
    with pytest.raises(WorkbenchError, match="no reading up to 80 m"):
        third_errors(pred, np.zeros_like(gt))


def test_a_scene_without_depth_is_refused_naming_the_folder(tmp_path):
    scene = tmp_path / "scene"  # a readable scene (two frames, intrinsics) without depth files
    scene.mkdir()
    for i in range(2):
        cv2.imwrite(str(scene / f"{i:06d}.png"), np.zeros((8, 16, 3), np.uint8))
    (scene / "cam.txt").write_text("10 0 8\n0 10 4\n0 0 1\n")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "depth_by_image_third.py"), str(scene),
         str(tmp_path / "x.pt"), "--json", str(tmp_path / "out.json")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2  # a user's fault, as sfmwb exits on one
    assert (
        proc.stderr.strip().splitlines()[-1]
        == f"error: {scene / 'depth'}: no depth files (prepare the scene with depth first)"
    )
    assert not (tmp_path / "out.json").exists()


def test_the_constant_row_scores_a_constant_depth(tmp_path):
    """--constant: the row of a depth map that is one value everywhere, which a model that learned
    nothing gives (its ratios are the scene's own layout, not a model's)."""
    scene = tmp_path / "scene"
    (scene / "depth").mkdir(parents=True)
    rng = np.random.default_rng(1)
    gt = rng.uniform(5, 40, size=(8, 15)).astype(np.float32)
    gt[:, 10:] *= 3.0  # the right third far
    for i in range(2):
        cv2.imwrite(str(scene / f"{i:06d}.png"), np.zeros((8, 15, 3), np.uint8))
        np.save(scene / "depth" / f"{i:06d}.npy", gt)
    (scene / "cam.txt").write_text("10 0 7\n0 10 4\n0 0 1\n")
    out = tmp_path / "out.json"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "depth_by_image_third.py"), str(scene), "--constant",
         "--json", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    row = json.loads(out.read_text())["constant depth"]
    expected = third_errors(np.ones_like(gt), gt.astype(np.float64))
    for third in ("left", "centre", "right"):
        assert row[third]["ratio"] == pytest.approx(expected[third]["ratio"])
        assert row[third]["frames"] == 2
    assert row["right"]["ratio"] < 1 < row["left"]["ratio"]  # a constant puts the far third too near
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "depth_by_image_third.py"), str(scene)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2 and "give a checkpoint or --constant" in proc.stderr
