"""scripts/depth_by_image_third.py: the per-third split of a frame's depth error, and its faults."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import depth_by_image_third as T  # noqa: E402


def test_a_third_put_too_far_shows_in_its_ratio_and_error():
    rng = np.random.default_rng(0)
    gt = rng.uniform(5, 40, size=(12, 30))
    gt[::3, ::4] = 0  # no reading
    pred = gt.copy()
    pred[:, 20:] *= 2.0  # the right third twice too far
    out = T.third_errors(pred, gt)
    # one scale for the whole frame: the right third stays twice as far as the rest
    assert out["right"]["ratio"] / out["left"]["ratio"] == pytest.approx(2.0)
    assert out["centre"]["ratio"] == pytest.approx(out["left"]["ratio"]) and out["right"]["ratio"] > 1.5
    assert out["right"]["abs_rel"] > 0.5 > out["left"]["abs_rel"]
    assert sum(v["n"] for v in out.values()) == int((gt > 0).sum())
    with pytest.raises(T.WorkbenchError, match="no reading up to 80 m"):
        T.third_errors(pred, np.zeros_like(gt))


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
    assert proc.returncode == 1
    assert (
        proc.stderr.strip().splitlines()[-1]
        == f"error: {scene / 'depth'}: no depth files (prepare the scene with depth first)"
    )
    assert not (tmp_path / "out.json").exists()
