"""A real `sfmwb train --record ... --log-images-every 2` on the synthetic world, read back."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main
from workbench.recording import paths
from workbench.recording.reader import open_recording

H, W = 32, 96
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def data(make_synth, module_tmp):
    root = make_synth(module_tmp.mktemp("rec_train"), scenes=2, frames=7, height=64, width=208, val_scenes=1)
    assert main(["essential", str(root), "--workers", "1", "--no-progress"]) == 0
    return root


def _train(data, out: Path, variant: str, record: Path, steps: int = 5) -> int:
    return main([
        "train", str(data), "--out", str(out), "--variant", variant, "--height", str(H), "--width", str(W),
        "--batch-size", "2", "--workers", "0", "--no-progress", "--val-batches", "1", "--val-every", "5",
        "--steps", str(steps), "--record", str(record), "--log-images-every", "2",
    ])  # fmt: skip


def test_train_record_holds_every_entity(data, tmp_path):
    rrd = tmp_path / "rec" / "ours.rrd"
    assert _train(data, tmp_path / "run", "ours", rrd) == 0
    r = open_recording(rrd)
    assert r.has_blueprint and not r.truncated
    assert r.steps().tolist() == [1, 2, 3, 4, 5]
    image_steps = [1, 2, 4]
    steps, total = r.scalars(paths.LOSS_TOTAL)
    assert steps.tolist() == [1, 2, 3, 4, 5] and np.isfinite(total).all()
    for key in ["photometric/0", "photometric/3", "smoothness/0", "epipolar_weight_mean", "epipolar_weight_max",  # noqa: E501
                "epipolar_clip_fraction"]:  # fmt: skip
        assert r.scalars(paths.term_path(key))[0].tolist() == [1, 2, 3, 4, 5], key
    for p in (paths.LR, paths.GRAD_NORM, paths.STEP_TIME, paths.SAMPLES_PER_S):
        assert len(r.scalars(p)[0]) == 5, p
    assert r.scalars(paths.VAL_LOSS)[0].tolist() == [5]

    shapes = {
        paths.TARGET_RGB: (H, W, 3),
        paths.TARGET_DEPTH: (H, W),
        paths.TARGET_GT_DEPTH: (H, W),
        paths.TARGET_GT_MOTION: (H, W),
        paths.INV_DEPTH: (H, W, 3),
        paths.TARGET_IMAGE: (3, 3),
        paths.TARGET_GRID: (20, 2),
    }
    for i in range(2):
        shapes.update({
            paths.src_rgb(i): (H, W, 3),
            paths.src_map(i, "warped"): (H, W, 3),
            paths.src_map(i, "photometric_error"): (H, W, 3),
            paths.src_map(i, "epipolar_weight"): (H, W, 3),
            paths.src_map(i, "valid"): (H, W),
            paths.src_camera(i): (4, 4),
            paths.src_image(i): (3, 3),
            paths.gt_src_camera(i): (4, 4),
            paths.src_warped_pixels(i): (20, 2),
        })  # fmt: skip
    for entity, shape in shapes.items():
        s = r.series(entity)
        assert s.steps.tolist() == image_steps, entity
        assert all(v.shape == shape for v in s.values), (entity, [v.shape for v in s.values])
    pts = r.series(paths.TARGET_POINTS)
    assert pts.steps.tolist() == image_steps and all(v.shape[1] == 3 and len(v) > 100 for v in pts.values)
    for traj in (paths.TRAJ_PRED, paths.TRAJ_GT):
        assert all(v[0].shape == (3, 3) for v in r.series(traj).values)
    # epipolar lines wherever the five-point E was usable (20 lines, one per grid pixel)
    lines = [r.series(paths.src_epilines(i)) for i in range(2)]
    assert sum(len(s) for s in lines) > 0
    assert all(len(v) == 20 for s in lines for v in s.values)
    # GT motion: the synthetic world has moving objects
    assert any((m > 0).any() for m in r.series(paths.TARGET_GT_MOTION).values)
    assert "ours" in r.static(paths.RUN_INFO)


@pytest.mark.slow
def test_sfmlearner_records_explainability(data, tmp_path):
    rrd = tmp_path / "sfm.rrd"
    assert _train(data, tmp_path / "run", "sfmlearner", rrd, steps=2) == 0
    r = open_recording(rrd)
    s = r.series(paths.src_map(0, "explainability"))
    assert s.steps.tolist() == [1, 2] and s.values[0].shape == (H, W, 3)
    assert len(r.scalars(paths.term_path("explainability/0"))[0]) == 2


def test_unwritable_record_fails_before_training(data, tmp_path, capsys):
    out = tmp_path / "run"
    rc = main([
        "train", str(data), "--out", str(out), "--variant", "norm-only", "--height", str(H), "--width", str(W),  # noqa: E501
        "--batch-size", "2", "--workers", "0", "--no-progress", "--steps", "2",
        "--record", "/proc/sfmwb-no-such-dir/x.rrd",
    ])  # fmt: skip
    assert rc == 2
    assert "sfmwb-no-such-dir" in capsys.readouterr().err
    assert not (out / "last.pt").exists()


def test_training_without_record_does_not_import_rerun(data, tmp_path):
    code = (
        "import sys; from workbench.cli import main;"
        f"rc = main(['train', {str(data)!r}, '--out', {str(tmp_path / 'r')!r}, '--variant', 'norm-only',"
        f" '--height', '{H}', '--width', '{W}', '--batch-size', '2', '--workers', '1', '--no-progress',"
        " '--val-batches', '1', '--steps', '1']);"
        "assert rc == 0, rc; assert 'rerun' not in sys.modules, 'rerun was imported'; print('no rerun')"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=170)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "no rerun" in res.stdout


@pytest.mark.parametrize("variant, cached", [("sfmlearner", True), ("norm-only", False)])
def test_every_variant_records_epipolar_lines_and_the_residual(data, make_synth, tmp_path, variant, cached):
    """Variants whose loss does not use E still record the epipolar lines, the residual of their
    warp and the weight ours would apply: E from the five-point cache, else the GT poses."""
    root = data if cached else make_synth(tmp_path / "nocache", scenes=2, frames=7, height=64, width=208)
    rrd = tmp_path / f"{variant}.rrd"
    assert _train(root, tmp_path / "run", variant, rrd, steps=2) == 0
    r = open_recording(rrd)
    assert r.series(paths.E_SOURCE).values[0] == ("five-point cache" if cached else "ground-truth poses")
    assert sum(len(v) for i in range(2) for v in r.series(paths.src_epilines(i)).values) > 0
    for name in ("epipolar_residual", "ours_weight"):
        values = r.series(paths.src_map(0, name)).values
        assert values and values[0].std() > 0, name  # a map, not a constant
    score = r.series(paths.MOVING_SCORE).values[0]
    assert np.nanmax(score) > np.nanmin(score) >= 1.0
    # a variant that does not weight by the residual has no applied-weight map
    assert paths.src_map(0, "epipolar_weight") not in r.entities()
