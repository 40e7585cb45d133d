"""scripts/export_sfmlearner_pytorch.py: our sequence folders in SfmLearner-Pytorch's layout."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from workbench.data.folders import list_scenes

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "export_sfmlearner_pytorch.py"


def run_export(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


def test_export_layout_and_intrinsics(synth_root, tmp_path):
    out = tmp_path / "spt"
    r = run_export(str(synth_root), str(out))
    assert r.returncode == 0, r.stderr
    for split in ("train", "val"):
        assert (out / f"{split}.txt").read_text() == (synth_root / f"{split}.txt").read_text()
    for sc in list_scenes(synth_root):
        dest = out / sc.name
        # What SfmLearner-Pytorch's SequenceFolder reads: sorted *.jpg and cam.txt via genfromtxt.
        jpgs = sorted(p.name for p in dest.glob("*.jpg"))
        assert jpgs == [f"{sc.frame_stem(i)}.jpg" for i in range(len(sc))]
        assert sorted(p.name for p in dest.iterdir()) == sorted([*jpgs, "cam.txt"])  # no png, no GT
        K = np.genfromtxt(dest / "cam.txt").astype(np.float64).reshape(3, 3)
        np.testing.assert_array_equal(K, sc.K)
        for i in (0, len(sc) - 1):
            img = cv2.cvtColor(cv2.imread(str(dest / jpgs[i])), cv2.COLOR_BGR2RGB)
            src = sc.read_image(i)
            assert img.shape == src.shape
            assert np.abs(img.astype(np.float32) - src).mean() < 4.0  # JPEG quality 95
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_export_refuses_damaged_frame_and_writes_nothing(synth_root, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(synth_root, data)
    scene = list_scenes(data, "val")[0]
    bad = scene.image_paths[3]
    bad.write_bytes(bad.read_bytes()[:200])  # a truncated PNG
    out = tmp_path / "spt"
    r = run_export(str(data), str(out))
    assert r.returncode == 2
    assert r.stderr.startswith("error: ") and str(bad) in r.stderr
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]  # no OUT, no .partial


def test_export_refuses_existing_output(synth_root, tmp_path):
    out = tmp_path / "spt"
    out.mkdir()
    r = run_export(str(synth_root), str(out))
    assert r.returncode == 2 and f"{out}: exists" in r.stderr
    assert list(out.iterdir()) == []
