"""The app on a real KITTI drive (../shared/data/kitti_raw_0926): five frames prepared at 128x416
with `sfmwb prepare kitti-raw` (Velodyne depth for frames 0 and 3 only), the five-point and
flow caches, and an untrained `ours` checkpoint. What a real drive brings that a synthetic world
does not: sparse LiDAR depth, frames without a scan, no poses, and no motion masks.

- the LiDAR cloud the app draws is exactly the back-projected sparse depth, and its cloud
  metrics are computed against it;
- a frame without a scan says "no scan for this frame" (no cloud, no zero map);
- without motion masks every AUC place says "no motion masks in this dataset" and shows no
  number (the metrics table, each AUC / hole-rate ranking even with an eval report that has
  AUC values, the GT motion tile);
- the residual, applied weight and flow-residual tiles hold real maps;
- scripts/epipolar_mask_figure.py writes its PNG.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import numpy as np
import pytest
from support.app import wait_idle, wait_rendered
from support.real_drive import prepared_drive

from workbench.app.failure import MOTION_RANKINGS, NO_MOTION_MASKS, rank_frames
from workbench.app.gt_depth import NO_SCAN, frame_depth, is_sparse, spread_readings
from workbench.app.scene import GT_NAME
from workbench.app.server import AppConfig, WorkbenchApp, load_inputs
from workbench.cli import main

ROOT = Path(__file__).resolve().parents[1]
FRAMES = 5  # frames 0-4: scans at 0 and 3; snippet targets 1, 2, 3
SCAN, NO_SCAN_FRAME = 3, 2


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def drive(shared_data, module_tmp):
    """(prepared dataset root, untrained `ours` checkpoint)."""
    return prepared_drive(shared_data, module_tmp.mktemp("kitti0926"), FRAMES)


@pytest.fixture(scope="module")
def app(drive):
    data, ckpt = drive
    cfg = AppConfig(data=data, models=(("ours", ckpt),), port=_free_port())
    inputs = load_inputs(cfg, log=lambda m: None)
    assert not inputs.problems
    app = WorkbenchApp(inputs, port=cfg.port, log=lambda m: None).start()
    yield app
    app.stop()


def _show(app, frame: int) -> dict:
    app.scrub.gui_frame.value = frame
    wait_rendered(app)
    assert app.last_frame_info["frame"] == frame
    return app.last_frame_info


def test_the_drive_has_sparse_depth_on_every_third_frame(drive):
    from workbench.data.folders import list_scenes

    scene = list_scenes(drive[0])[0]
    assert scene.depth_frames == (0, 3) and scene.poses is None and not scene.has_motion
    d = scene.read_depth(SCAN)
    dense = np.where(np.arange(128)[:, None] > 40, 5.0, 0.0) * np.ones((1, 416))  # a sky, no holes
    assert is_sparse(d) and not is_sparse(dense)
    spread = spread_readings(d)
    np.testing.assert_array_equal(spread[d > 0], d[d > 0])  # readings kept, holes filled nearby
    assert (spread > 0).sum() > (d > 0).sum()
    assert (
        frame_depth(scene, NO_SCAN_FRAME).note == NO_SCAN and frame_depth(scene, NO_SCAN_FRAME).depth is None
    )


def test_lidar_cloud_is_the_back_projected_scan(app):
    """The ground-truth cloud holds one point per Velodyne reading (within the 80 m cap): the
    sparse depth back-projected with K and placed at the frame's camera pose."""
    from workbench.evaluation.pointcloud import backproject_depth
    from workbench.geometry_np import transform_points

    info = _show(app, SCAN)
    scene = app.dataset.scenes[0]
    gt = scene.read_depth(SCAN)
    assert info["ground_truth"] == {"note": "", "sparse": True, "points": int((gt > 0).sum())}
    cam, _ = backproject_depth(np.where(gt <= 80.0, gt, 0.0), scene.K)
    want = transform_points(info["T_world_cam"], cam)
    handle = app.scene_view.clouds[GT_NAME]
    assert handle.visible and len(handle.points) == len(want) > 5000
    np.testing.assert_allclose(handle.points, want, atol=1e-3)
    # the predicted cloud: the rows the scan covers only, all of them
    rows = np.flatnonzero((gt > 0).any(1))
    assert info["models"]["ours"]["points"] == (rows[-1] - rows[0] + 1) * gt.shape[1]


def test_cloud_metrics_against_the_scan(app):
    _show(app, SCAN)
    for _ in range(50):  # queued after SETTLE_S on the shown frame
        wait_idle(app)
        got = app.cloud_metrics.of(app.state.view.scene, SCAN, "ours")
        if got:
            break
    assert np.isfinite(got["chamfer"]) and got["chamfer"] > 0 and got["n_gt"] > 1000
    assert "chamfer" in app.images.gui_metrics.content


def test_frame_without_a_scan_says_so(app):
    info = _show(app, NO_SCAN_FRAME)
    assert info["ground_truth"] == {"note": NO_SCAN, "sparse": False, "points": 0}
    assert not app.scene_view.clouds[GT_NAME].visible  # no cloud passed off as data
    assert NO_SCAN in app.images.gui_metrics.content
    # the prediction is shown at the scene's median scale (the frame has none of its own)
    p = app.models[0].scene(info["scene"])
    assert not np.isfinite(p.metrics["scale"][NO_SCAN_FRAME])
    assert info["models"]["ours"]["scale"] == pytest.approx(np.nanmedian(p.metrics["scale"]))
    assert app.scene_view.clouds["ours"].visible


def test_no_motion_masks_say_so(app):
    info = _show(app, SCAN)
    assert not app.dataset.has_motion and info["motion_note"] == NO_MOTION_MASKS
    text = app.images.gui_metrics.content
    assert NO_MOTION_MASKS in text and "moving AUC |" not in text and "0.500" not in text
    for ranking in MOTION_RANKINGS:
        app.failure.gui_ranking.value = ranking
        assert NO_MOTION_MASKS in app.failure.gui_note.content, ranking
        assert not any(b.visible for b in app.failure.gui_cases), ranking
    app.failure.gui_ranking.value = "largest error"
    assert app.ranked and app.ranked[0].frame in (0, SCAN)  # the frames with a scan


def test_an_eval_report_with_auc_values_ranks_nothing_without_masks(drive, tmp_path):
    """An AUC number without motion masks means nothing: even a report that carries some (a
    stale or foreign one) ranks no frame by it."""
    data, ckpt = drive
    from workbench.data.folders import list_scenes

    scene = list_scenes(data)[0]
    frames = [f"{scene.name} {scene.frame_stem(i)}" for i in range(len(scene))]
    report = tmp_path / "report.json"
    per_frame = [{"frame": f, "auc": 0.5, "hole_rate": 0.1} for f in frames]
    report.write_text(
        json.dumps(
            {
                "images": [{"frame": frames[SCAN], "abs_rel": 0.3}],
                "moving": {"epipolar_weight": {"per_frame": per_frame}, "depth": {"per_frame": per_frame}},
            }
        )
    )
    inputs = load_inputs(AppConfig(data=data, models=(("ours", ckpt),), evals=(("ours", report),)), log=print)
    p = inputs.models[0].scene(scene.name)
    for ranking in MOTION_RANKINGS:
        ranked, note = rank_frames(ranking, p, None, "ours", "", top=5, has_motion=inputs.dataset.has_motion)
        assert ranked == [] and NO_MOTION_MASKS in note, ranking


def test_weight_and_evidence_tiles_hold_real_maps(app):
    info = _show(app, SCAN)
    maps = info["models"]["ours"]["maps"]
    assert info["models"]["ours"]["e_source"] == "five-point cache"
    for key in ("would_see", "applied", "flow_residual", "auto_mask"):
        assert np.isfinite(maps[key]).mean() > 0.5, key
    assert np.nanstd(maps["flow_residual"]) > 0.01 and np.nanmax(maps["applied"]) > np.nanmin(maps["applied"])


def test_epipolar_mask_figure_writes_a_png(drive, tmp_path):
    import subprocess
    import sys

    import cv2

    data, ckpt = drive
    out = tmp_path / "fig.png"
    argv = [str(data), "--checkpoint", str(ckpt), "--count", "2", "--out", str(out)]
    script = ROOT / "scripts" / "epipolar_mask_figure.py"  # as a user runs it
    proc = subprocess.run([sys.executable, str(script), *argv], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > 2 * img.shape[0] and img.std() > 10


def test_cloud_colours_tell_the_two_clouds_apart(app):
    """'Colour clouds by: cloud' draws the model's cloud in its colour and the LiDAR's white (a
    near-constant predicted depth otherwise hides the scan behind an image-coloured sheet); the
    montage wraps at three tiles a line so the panel keeps its labels readable."""
    from workbench.app.images import GT_COLOR

    app.view.gui_color.value = "cloud"
    try:
        info = _show(app, SCAN)
        gt, ours = app.scene_view.clouds[GT_NAME], app.scene_view.clouds["ours"]
        assert (np.asarray(gt.colors) == GT_COLOR).all()
        assert (np.asarray(ours.colors) == app.scene_view.color_of("ours")).all()
    finally:
        app.view.gui_color.value = "image"
    tile_w = info["montage"].shape[1]
    assert tile_w <= 3 * 320 + 2 * 3 and info["montage"].shape[0] > 3 * 100


def test_a_kitti_raw_eval_report_gives_the_app_its_metrics(drive, tmp_path):
    """`sfmwb eval depth --kitti-raw` names frames by their KITTI path; the prepared scene's
    source_frames.txt maps them to the app's frames, so `--eval` shows the protocol's numbers
    (full-resolution Velodyne, Eigen crop) on the frames with a scan."""
    data, ckpt = drive
    raw = data.parent / "raw"
    split = tmp_path / "scans.txt"
    image = "2011_09_26/2011_09_26_drive_0000_sync/image_02/data/{:010d}.png\n"
    split.write_text(image.format(0) + image.format(SCAN))
    report = tmp_path / "kitti.json"
    argv = ["eval", "depth", "--kitti-raw", str(raw), "--split", str(split), "--checkpoint", str(ckpt)]
    assert main([*argv, "--json", str(report), "--device", "cpu", "--no-progress"]) == 0
    inputs = load_inputs(AppConfig(data=data, models=(("ours", ckpt),), evals=(("ours", report),)), log=print)
    assert not inputs.problems and inputs.models[0].metrics_from == report
    images = json.loads(report.read_text())["images"]
    p = inputs.models[0].scene(inputs.dataset.scenes[0].name)
    np.testing.assert_allclose(p.metrics["abs_rel"][[0, SCAN]], [r["abs_rel"] for r in images])
