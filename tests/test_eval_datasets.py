"""eval pose / eval depth on prepared TUM and on synthetic sequence folders with a five-point cache."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main
from workbench.data.folders import load_scene
from workbench.evaluation.predictions import format_snippet, read_snippet_file

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
TUM = SHARED / "tum_fr3_office"


def _median_fp(rep: dict) -> float:
    """Median five-point ATDE over the pairs of a pose report."""
    return float(np.median([a for s in rep["snippets"] for a in s["atde_five_point"] if a is not None]))


def _gt_snippet_files(scene, out: Path, length: int, scale: float) -> None:
    """SfMLearner snippet files from the ground truth, scaled (an unknown global scale)."""
    out.mkdir(parents=True, exist_ok=True)
    for first in range(len(scene) - length + 1):
        T = scene.poses[first : first + length]
        rel = np.linalg.inv(T[0])[None] @ T
        rel[:, :3, 3] *= scale
        (out / f"{first:06d}.txt").write_text(format_snippet(np.arange(length) * 0.1, rel))


@pytest.mark.skipif(not TUM.is_dir(), reason="../shared/data/tum_fr3_office absent")
def test_tum_prepared_depth_and_pose(tmp_path):
    data = tmp_path / "tum"
    assert (
        main(
            [
                "prepare",
                "tum",
                str(TUM),
                "--out",
                str(data),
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
    scene = load_scene(data / "tum_fr3_office")
    # depth: the ground truth against itself (one scale off) is perfect after median scaling
    gts = [scene.read_depth(i) for i in range(len(scene))]
    np.save(tmp_path / "d.npy", np.stack([np.where(g > 0, g, 1.0) * 0.2 for g in gts]).astype(np.float32))
    out = tmp_path / "d.json"
    assert (
        main(
            [
                "eval",
                "depth",
                "--data",
                str(data),
                "--split",
                "all",
                "--predictions",
                str(tmp_path / "d.npy"),
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads(out.read_text())
    assert rep["n_images"] == len(scene) and rep["abs_rel"] == pytest.approx(0, abs=1e-6)
    # pose: scaled ground-truth snippets give zero ATE; five-point on the fly beside them
    _gt_snippet_files(scene, tmp_path / "pred" / scene.name, 3, 2.0)
    out = tmp_path / "p.json"
    assert (
        main(
            [
                "eval",
                "pose",
                "--data",
                str(data),
                "--split",
                "all",
                "--predictions",
                str(tmp_path / "pred"),
                "--five-point",
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads(out.read_text())
    assert rep["n_snippets"] == len(scene) - 2
    assert rep["ate_mean"] == pytest.approx(0, abs=1e-6) and rep["atde_mean"] == pytest.approx(0, abs=1e-4)
    assert sum(rep["five_point_status"].values()) == 2 * rep["n_snippets"]
    if rep["atde_five_point_mean"] is not None:
        assert 0 <= rep["atde_five_point_mean"] <= np.pi


def test_synthetic_with_essential_cache(make_synth, tmp_path):
    data = make_synth(tmp_path / "synth", scenes=1, frames=7, val_scenes=0)
    assert main(["essential", str(data), "--workers", "1", "--no-progress"]) == 0
    scene = load_scene(data / sorted(p.name for p in data.iterdir() if (p / "cam.txt").is_file())[0])
    _gt_snippet_files(scene, tmp_path / "pred" / "poses" / scene.name, 3, 0.5)  # `sfmwb predict`'s layout
    out = tmp_path / "p.json"
    assert (
        main(
            [
                "eval",
                "pose",
                "--data",
                str(data),
                "--split",
                "all",
                "--predictions",
                str(tmp_path / "pred"),
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads(out.read_text())
    assert rep["n_snippets"] == 5 and rep["ate_mean"] == pytest.approx(0, abs=1e-6)
    assert "ok" in rep["five_point_status"]  # read from the cache, not computed
    # 64x208 frames with moving cars give the five-point algorithm a few degrees of error (and
    # the odd failed pair); a convention slip (sign or frame of t) would put every pair near pi
    assert _median_fp(rep) < 0.3
    # five-point alone from the cache
    assert (
        main(
            [
                "eval",
                "pose",
                "--data",
                str(data),
                "--split",
                "all",
                "--five-point",
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads(out.read_text())
    assert rep["ate_mean"] is None and _median_fp(rep) < 0.3
    assert not any("on the fly" in k for k in rep["five_point_status"])


def test_predict_poses_then_eval_matches_checkpoint(make_synth, tmp_path):
    """Snippet files written by `sfmwb predict --poses` score the same as the checkpoint itself."""
    from test_eval_cli import _checkpoint

    data = make_synth(tmp_path / "synth", scenes=1, frames=5, val_scenes=0, height=32, width=96)
    ckpt = _checkpoint(tmp_path / "m.pt")
    assert (
        main(["predict", str(ckpt), str(data), "--out", str(tmp_path / "pred"), "--poses", "--device", "cpu"])
        == 0
    )
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert (
        main(
            [
                "eval",
                "pose",
                "--data",
                str(data),
                "--split",
                "all",
                "--predictions",
                str(tmp_path / "pred"),
                "--json",
                str(a),
                "--no-progress",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "eval",
                "pose",
                "--data",
                str(data),
                "--split",
                "all",
                "--checkpoint",
                str(ckpt),
                "--device",
                "cpu",
                "--json",
                str(b),
                "--no-progress",
            ]
        )
        == 0
    )
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["n_snippets"] == rb["n_snippets"] == 3
    for k in ("ate_mean", "ate_rmse_mean", "atde_mean"):
        assert ra[k] == pytest.approx(rb[k], rel=1e-4, abs=1e-7)


def test_five_frame_snippets(make_synth, tmp_path):
    """SfMLearner's 5-frame snippets: target in the middle, ATE over 5 poses, 4 ATDE pairs each."""
    data = make_synth(tmp_path / "synth", scenes=1, frames=7, val_scenes=0, height=32, width=96)
    scene = load_scene(data / "synth_000")
    _gt_snippet_files(scene, tmp_path / "pred" / scene.name, 5, 0.2)
    first = tmp_path / "pred" / scene.name / "000001.txt"
    _, T = read_snippet_file(first)
    T[2, :3, 3] += [0.05, 0.0, 0.0]  # one perturbed pose: that snippet's ATE is no longer zero
    first.write_text(format_snippet(np.arange(5) * 0.1, T))
    out = tmp_path / "p.json"
    assert (
        main(
            [
                "eval",
                "pose",
                "--data",
                str(data),
                "--split",
                "all",
                "--predictions",
                str(tmp_path / "pred"),
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads(out.read_text())
    assert rep["length"] == 5 and rep["target_index"] == 2 and rep["n_snippets"] == 3
    ates = [s["ate"] for s in rep["snippets"]]
    assert ates[0] == pytest.approx(0, abs=1e-6) and ates[2] == pytest.approx(0, abs=1e-6) and ates[1] > 1e-3
    assert all(len(s["atde"]) == 4 for s in rep["snippets"])
