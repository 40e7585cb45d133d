"""The viser app without a browser: inputs, the prediction cache, bad input, and the callbacks
(set handle values as a browser would, then check the state and the scene)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support.app import no_progress, wait_idle, wait_rendered
from support.fake import write_predictions_from_gt

from workbench.app.cache import load_model_predictions
from workbench.app.dataset_root import open_dataset
from workbench.app.failure import rank_by_auc, rank_by_difference, rank_by_error, rank_by_hole_rate
from workbench.app.folder_source import PredictionsSource
from workbench.app.scene import GT_NAME, chain_trajectory, cloud_points, pick_pixel
from workbench.app.server import AppConfig, WorkbenchApp, load_inputs
from workbench.errors import WorkbenchError

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def models(synth_root, module_tmp):
    base = module_tmp.mktemp("app_models")
    a = write_predictions_from_gt(synth_root, base / "ours", depth_noise=0.05, seed=1)
    b = write_predictions_from_gt(synth_root, base / "sfmlearner", depth_noise=0.2, seed=2)
    return {"ours": a, "sfmlearner": b}


@pytest.fixture()
def app(synth_root, models):
    cfg = AppConfig(data=synth_root, models=tuple(models.items()), port=_free_port())
    app = WorkbenchApp(load_inputs(cfg, log=lambda m: None), port=cfg.port, log=lambda m: None).start()
    yield app
    app.stop()


# ------------------------------------------------------------------------------ pure pieces


def test_rankings_order_frames():
    a = {"abs_rel": np.array([0.1, 0.5, np.nan, 0.2]), "auc": np.array([0.9, 0.4, 0.7, np.nan])}
    b = {"abs_rel": np.array([0.3, 0.1, 0.1, 0.2])}
    assert [r.frame for r in rank_by_error(a)] == [1, 3, 0]
    assert [r.frame for r in rank_by_difference(a, b)][:2] == [1, 3]  # loses most: 0.5 - 0.1
    assert rank_by_difference(a, b, wins=True)[0].frame == 0  # wins most: 0.1 - 0.3
    assert [r.frame for r in rank_by_auc(a)] == [1, 2, 0]
    assert rank_by_hole_rate(a) == []  # the app computes no hole rate: only eval reports give one
    holes = rank_by_hole_rate({"hole_rate": np.array([0.2, np.nan, 0.6, 0.0])})
    assert [r.frame for r in holes] == [2, 0, 3] and holes[0].label == "frame 2: hole rate 0.600"


def test_cloud_and_pick_roundtrip():
    K = np.array([[50.0, 0, 20], [0, 50, 10], [0, 0, 1]])
    depth = np.full((20, 40), 5.0, np.float32)
    T = np.eye(4)
    T[:3, 3] = [1, 2, 3]
    pts, pix = cloud_points(depth, K, T, max_depth=80)
    assert pts.shape == (800, 3)
    np.testing.assert_allclose(pts[:, 2], 8.0, atol=1e-5)
    # a ray from the camera centre through pixel (7, 4) picks that pixel
    ray = np.linalg.inv(K) @ np.array([7.0, 4.0, 1.0])
    assert pick_pixel(T[:3, 3], ray, pts, pix) == (7, 4)
    assert pick_pixel(T[:3, 3], -ray, pts, pix) is None


def test_chain_trajectory_recovers_poses():
    rng = np.random.default_rng(0)
    gt = np.tile(np.eye(4), (6, 1, 1))
    for i in range(1, 6):
        gt[i, :3, 3] = gt[i - 1, :3, 3] + rng.normal(0, 1, 3)
    T = np.full((6, 2, 4, 4), np.nan)
    for t in range(1, 5):
        for j, o in enumerate((-1, 1)):
            T[t, j] = np.linalg.inv(gt[t + o]) @ gt[t]
    np.testing.assert_allclose(chain_trajectory(T, [-1, 1], None), gt, atol=1e-9)


# ------------------------------------------------------------------------------ inputs and cache


def test_predictions_are_cached_and_recomputed_when_changed(synth_root, tmp_path):
    pred = write_predictions_from_gt(synth_root, tmp_path / "m", seed=3)
    ds = open_dataset(synth_root)
    calls = []

    def progress(desc, total):
        calls.append(desc)
        return no_progress(desc, total)

    first = load_model_predictions(PredictionsSource("m", pred), ds, progress=progress, log=lambda m: None)
    assert calls, "the first start computes weights and metrics"
    cache_dirs = sorted((pred / "app_cache").iterdir())
    assert len(cache_dirs) == len(ds.scenes)
    calls.clear()
    again = load_model_predictions(PredictionsSource("m", pred), ds, progress=progress, log=lambda m: None)
    assert calls == [], "a second start reads the cache"
    name = ds.scenes[0].name
    np.testing.assert_array_equal(np.asarray(again[name].depth), np.asarray(first[name].depth))
    assert isinstance(again[name].depth, np.memmap)
    # a changed model is recomputed (new key), not served stale
    d = np.load(pred / "depth.npy")
    np.save(pred / "depth.npy", d * 2)
    third = load_model_predictions(PredictionsSource("m", pred), ds, progress=progress, log=lambda m: None)
    assert calls
    np.testing.assert_allclose(np.asarray(third[name].depth), 2 * np.asarray(first[name].depth), rtol=1e-6)
    # per-frame metrics are median-scaled: doubling the depth leaves abs rel unchanged
    np.testing.assert_allclose(third[name].metrics["abs_rel"], first[name].metrics["abs_rel"], rtol=1e-4)


def test_predictions_of_another_dataset_are_refused(synth_root, tmp_path):
    pred = write_predictions_from_gt(synth_root, tmp_path / "m", seed=3)
    ds = open_dataset(synth_root)
    lines = (pred / "frames.txt").read_text().splitlines()
    renamed = [f"other_scene_{ln}" for ln in lines]
    (pred / "frames.txt").write_text("\n".join(renamed) + "\n")
    with pytest.raises(WorkbenchError, match="none of its scenes"):
        PredictionsSource("m", pred).check(ds)
    wrong = list(lines)
    wrong[0] = wrong[0].split()[0] + " 999999"  # a frame the scene does not have
    (pred / "frames.txt").write_text("\n".join(wrong) + "\n")
    with pytest.raises(WorkbenchError, match="frames.txt.*not in.*999999"):
        PredictionsSource("m", pred).check(ds)
    extra = lines[:-1] + ["scene_elsewhere 000000"]  # a scene this dataset lacks: ignored
    (pred / "frames.txt").write_text("\n".join(extra) + "\n")
    PredictionsSource("m", pred).check(ds)
    (pred / "frames.txt").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(WorkbenchError, match="rows of depth.npy"):
        PredictionsSource("m", pred)


def test_bad_model_is_left_out_and_app_runs(synth_root, models, tmp_path):
    bad = write_predictions_from_gt(synth_root, tmp_path / "bad", seed=4)
    text = (bad / "frames.txt").read_text()
    (bad / "frames.txt").write_text(
        "".join(f"{ln.split()[0]} x{ln.split()[1]}\n" for ln in text.splitlines())
    )
    cfg = AppConfig(
        data=synth_root, models=(("ours", models["ours"]), ("bad", bad), ("gone", tmp_path / "nope"))
    )
    inputs = load_inputs(cfg, log=lambda m: None)
    assert [m.name for m in inputs.models] == ["ours"]
    assert len(inputs.problems) == 2 and "bad" in inputs.problems[0] and "frames.txt" in inputs.problems[0]
    app = WorkbenchApp(inputs, port=_free_port(), log=lambda m: None).start()
    try:
        assert app.images.gui_notices.visible and "bad" in app.images.gui_notices.content
        wait_rendered(app)
        assert "ours" in app.scene_view.clouds
    finally:
        app.stop()


def test_port_in_use_is_reported(synth_root, models):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        said = []
        inputs = load_inputs(
            AppConfig(data=synth_root, models=(("ours", models["ours"]),)), log=lambda m: None
        )
        app = WorkbenchApp(inputs, port=port, log=said.append).start()
        try:
            assert app.port != port
            assert any(f"port {port} is in use" in m and str(app.port) in m for m in said)
        finally:
            app.stop()


# ------------------------------------------------------------------------------ callbacks


def test_frame_slider_updates_images_and_clouds(app):
    wait_rendered(app)
    before = app.last_frame_info["montage"].copy()
    pts_before = np.array(app.scene_view.clouds["ours"].points)
    app.scrub.gui_frame.value = 5
    assert app.state.view.frame == 5
    wait_rendered(app)
    after = app.last_frame_info["montage"]
    assert np.abs(after.astype(int) - before.astype(int)).mean() > 1.0
    assert not np.array_equal(np.array(app.scene_view.clouds["ours"].points), pts_before)
    assert set(app.scene_view.clouds) == {"ours", "sfmlearner", GT_NAME}
    assert {
        "ground_truth/target",
        "ground_truth/source_0",
        "ground_truth/source_1",
        "ours",
        "sfmlearner",
    } <= set(app.scene_view.frustums)
    # the image on the target frustum is the current frame's
    app.scrub.gui_next.value = True
    assert app.state.view.frame == 6 and app.scrub.gui_frame.value == 6
    app.scrub.gui_prev.value = True
    assert app.state.view.frame == 5


def test_sequence_dropdown_switches_scene(app, synth_root):
    app.scrub.gui_frame.value = 7
    other = app.dataset.names[1]
    app.scrub.gui_scene.value = other
    assert app.state.view.scene == other and app.state.view.frame == 0
    assert app.scrub.gui_frame.value == 0
    wait_rendered(app)
    assert (app.last_frame_info["scene"], app.last_frame_info["frame"]) == (other, 0)


def test_toggles_and_colour_mode(app):
    app.view.gui_visible["sfmlearner"].value = False
    assert not app.state.view.is_visible("sfmlearner")
    wait_rendered(app)
    assert app.scene_view.clouds["sfmlearner"].visible is False
    assert app.scene_view.clouds["ours"].visible is True
    colors_img = np.array(app.scene_view.clouds["ours"].colors)
    app.view.gui_color.value = "error"
    assert app.state.view.color_mode == "error"
    wait_rendered(app)
    assert not np.array_equal(np.array(app.scene_view.clouds["ours"].colors), colors_img)
    app.view.gui_point_size.value = 0.2
    assert app.state.view.point_size == pytest.approx(0.2)


def test_failure_case_moves_slider(app):
    app.failure.gui_ranking.value = "largest error"
    assert app.ranked, "frames ranked by per-frame error"
    worst = app.ranked[0].frame
    errs = app.models[0].predictions[app.state.view.scene].metrics["abs_rel"]
    assert worst == int(np.nanargmax(errs))
    app.failure.gui_cases[0].value = True  # a click
    assert app.state.view.frame == worst and app.scrub.gui_frame.value == worst
    app.failure.gui_ranking.value = "loses most to"
    app.failure.gui_model.value = "ours"
    app.failure.gui_other.value = "sfmlearner"
    p = {m.name: m.predictions[app.state.view.scene].metrics["abs_rel"] for m in app.models}
    assert app.ranked[0].frame == int(np.nanargmax(p["ours"] - p["sfmlearner"]))
    app.failure.gui_ranking.value = "wins most over"
    assert app.ranked[0].frame == int(np.nanargmin(p["ours"] - p["sfmlearner"]))
    app.failure.gui_ranking.value = "lowest moving-object AUC"
    assert app.ranked and app.failure.gui_cases[0].visible


def test_epipolar_pixel_by_sliders_and_click(app):
    app.scrub.gui_frame.value = 4
    app.epi.gui_u.value = 60
    app.epi.gui_v.value = 40
    assert app.state.view.pixel == (60, 40)
    wait_rendered(app)
    text = app.epi.gui_info.content
    assert "Pixel (60, 40)" in text and text.count("| ours |") == 2 and text.count("| sfmlearner |") == 2
    assert app.scene_view.markers["ours"].visible
    # a click along the ray through a ground-truth point picks that point's pixel
    scene = app.dataset.scene(app.state.view.scene)
    K, T = scene.K, scene.poses[4]
    ray_cam = np.linalg.inv(K) @ np.array([30.0, 20.0, 1.0])

    class Click:
        ray_origin = tuple(T[:3, 3])
        ray_direction = tuple(T[:3, :3] @ ray_cam)

    if scene.read_depth(4)[20, 30] > 0:
        wait_rendered(app)  # the click picks among the points shown
        app._on_scene_click(Click())
        assert app.state.view.pixel == (30, 20)
        assert (app.epi.gui_u.value, app.epi.gui_v.value) == (30, 20)
    app.epi.gui_clear.value = True
    wait_rendered(app)
    assert app.state.view.pixel is None and "no pixel" in app.epi.gui_info.content


def test_point_cloud_metrics_beside_images(app):
    app.scrub.gui_frame.value = 3
    wait_rendered(app)
    wait_idle(app)
    md = app.images.gui_metrics.content
    assert "chamfer" in md
    row = next(line for line in md.splitlines() if line.startswith("| ours |"))
    assert "–" not in row.split("|")[6], row  # chamfer computed


def test_play_advances_frames(app):
    app.scrub.gui_fps.value = 30
    app.scrub.gui_play.value = True
    assert app.state.view.playing and app.scrub.gui_play.label == "Pause"
    start = app.state.view.frame
    deadline = time.time() + 5
    while app.state.view.frame == start and time.time() < deadline:
        time.sleep(0.05)
    app.scrub.gui_play.value = True
    assert not app.state.view.playing
    assert app.state.view.frame != start


def test_concurrent_callbacks_keep_state_consistent(app):
    import threading

    n = app.state.n_frames()
    errors = []

    def hammer(k):
        try:
            for j in range(15):
                app.scrub.gui_frame.value = (k * 3 + j) % n
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=hammer, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    app.request_render()
    wait_rendered(app)
    # after the storm the scene shows the state's frame
    assert app.last_frame_info["frame"] == app.state.view.frame


def test_cli_prints_url_and_stops_on_ctrl_c(synth_root, models):
    port = _free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "workbench",
            "app",
            "--data",
            str(synth_root),
            "--model",
            f"ours={models['ours']}",
            "--port",
            str(port),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
        env=env,
    )
    try:
        lines = []
        deadline = time.time() + 60
        while time.time() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "open http://" in line:
                break
        assert any(f"http://127.0.0.1:{port}" in ln for ln in lines), lines
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    with socket.socket() as s:  # the port is free again
        s.bind(("127.0.0.1", port))


def test_app_without_models_shows_the_dataset(synth_root):
    inputs = load_inputs(AppConfig(data=synth_root), log=lambda m: None)
    app = WorkbenchApp(inputs, port=_free_port(), log=lambda m: None).start()
    try:
        app.scrub.gui_frame.value = 4
        wait_rendered(app)
        assert app.state.view.frame == 4 and app.last_frame_info["frame"] == 4
        assert app.scene_view.clouds[GT_NAME].visible
        assert "no predictions" in app.failure.gui_note.content
    finally:
        app.stop()


def test_weight_histogram_of_a_frame():
    from workbench.app.panels import HIST_BINS, weight_histogram_figure

    rng = np.random.default_rng(0)
    r_a = 10 ** rng.uniform(-5, -3, 5000)  # an inert weight: exp(r) ~ 1.0001
    r_b = np.concatenate([10 ** rng.uniform(-1, 0.5, 900), [np.nan] * 100])  # one that matters
    fig = weight_histogram_figure({"a": r_a, "b": r_b, "none": np.array([np.nan])})
    assert [t.name.split(":")[0] for t in fig.data] == ["a", "b"]  # nothing to show: no trace
    a, b = fig.data
    assert sum(a.y) == pytest.approx(1.0) and sum(b.y) == pytest.approx(1.0)  # NaN left out
    centres = np.asarray(a.x)
    assert len(centres) == len(HIST_BINS) - 1
    mean_a = float(np.dot(centres, a.y))
    mean_b = float(np.dot(centres, b.y))
    assert -5 < mean_a < -3 and -1 < mean_b < 0.5
    w99 = float(b.name.split("p99 ")[1])
    assert w99 == pytest.approx(np.exp(np.nanpercentile(r_b, 99)), rel=1e-3)


def test_app_shows_the_weight_histogram(app):
    assert app.images.gui_weight_hist is not None
    app.render(app.state.view, force=True)
    assert "epipolar residual" in app.images.gui_weight_hist.figure.layout.title.text


def test_metrics_from_an_eval_report(synth_root, models, tmp_path):
    """--eval NAME=REPORT.json: the model's per-frame metrics are the report's (frames it names);
    a report that is not one is left out with its file named."""
    import json

    from workbench.cli import main

    report = tmp_path / "ours-depth.json"
    pred = str(models["ours"] / "depth.npy")
    argv = ["eval", "depth", "--data", str(synth_root), "--split", "all", "--predictions", pred]
    assert main([*argv, "--json", str(report), "--no-progress"]) == 0
    images = json.loads(report.read_text())["images"]
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    cfg = AppConfig(
        data=synth_root,
        models=tuple(models.items()),
        evals=(("ours", report), ("sfmlearner", bad), ("nobody", report)),
    )
    inputs = load_inputs(cfg, log=lambda m: None)
    ours = next(m for m in inputs.models if m.name == "ours")
    assert ours.metrics_from == report
    by_frame = {}
    for name, p in ours.predictions.items():
        scene = inputs.dataset.scene(name)
        for i in range(len(scene)):
            by_frame[f"{name} {scene.frame_stem(i)}"] = (p.metrics["abs_rel"][i], p.metrics["scale"][i])
    for rec in images:
        assert by_frame[rec["frame"]] == (rec["abs_rel"], rec["scale"])
    assert any(str(bad) in p and "not an `sfmwb eval depth --json` report" in p for p in inputs.problems)
    assert any("no model named 'nobody'" in p for p in inputs.problems)


def test_hole_rate_ranking_from_an_eval_report(synth_root, models, tmp_path):
    """--eval with an `sfmwb eval depth --moving` report: "highest hole rate" ranks the frames by
    its moving.depth.per_frame; without one the ranking says what it needs."""
    import json

    from workbench.app.failure import RANKINGS, rank_frames

    assert "highest hole rate" in RANKINGS
    scene = open_dataset(synth_root).scenes[0]
    n = len(scene)
    holes = [0.1 * (k % 5) for k in range(n)]
    frames = [f"{scene.name} {scene.frame_stem(k)}" for k in range(n)]
    report = tmp_path / "ours.json"
    report.write_text(
        json.dumps(
            {
                "images": [{"frame": frames[0], "abs_rel": 0.1}],
                "moving": {
                    "depth": {
                        "per_frame": [
                            {"frame": f, "hole_rate": h} for f, h in zip(frames, holes, strict=True)
                        ]
                    }
                },
            }
        )
    )
    cfg = AppConfig(data=synth_root, models=tuple(models.items()), evals=(("ours", report),))
    inputs = load_inputs(cfg, log=lambda m: None)
    ours = next(m for m in inputs.models if m.name == "ours")
    other = next(m for m in inputs.models if m.name == "sfmlearner")
    ranked, note = rank_frames("highest hole rate", ours.scene(scene.name), None, "ours", "", top=3)
    assert note == "" and [r.value for r in ranked] == pytest.approx([0.4, 0.4, 0.3][: len(ranked)])
    assert [holes[r.frame] for r in ranked] == pytest.approx([r.value for r in ranked])
    ranked, note = rank_frames("highest hole rate", other.scene(scene.name), None, "sfmlearner", "", top=3)
    assert ranked == [] and "--moving" in note


def test_motion_tile_colours_the_motion_classes(make_synth, tmp_path):
    """Where the scene has epipolar/, the GT motion tile colours each mover by its class (across /
    along / with-camera, from workbench.diagnostics) with a legend; else one colour per object."""
    from types import SimpleNamespace

    from workbench.app import images as im
    from workbench.app.frame_renderer import FrameRenderer
    from workbench.data.folders import load_scene
    from workbench.diagnostics import snippet_motion_classes

    root = make_synth(tmp_path / "w", scenes=1, frames=6, motion_mix=(("crossing", 2), ("along", 1)))
    scene = load_scene(root / next(p.name for p in sorted(root.iterdir()) if p.is_dir()))
    tile = lambda img, text: im.label_tile(img, text, 64, 208)  # noqa: E731
    t = 2
    motion = scene.read_motion(t)
    fake = SimpleNamespace(scene=scene, i=t, app=SimpleNamespace(offsets=(-1, 1)))
    out = FrameRenderer._motion_tile(fake, motion, tile)
    classes = snippet_motion_classes(scene, t, [t - 1, t + 1], motion)
    assert out.shape == (84, 208, 3) and (classes == 1).any()  # the crossers are across
    for name, rgb in im.MOTION_CLASS_COLORS.items():
        code = 1 + list(im.MOTION_CLASS_COLORS).index(name)
        shown = (out[20:] == rgb).all(-1)
        assert shown[:-16].any() == (classes == code).any(), name  # above the legend
        assert shown[-16:].any(), name  # the legend's box
    fake = SimpleNamespace(scene=SimpleNamespace(has_epipolar=False), i=t, app=fake.app)  # no epipolar/
    ids = motion
    np.testing.assert_array_equal(
        FrameRenderer._motion_tile(fake, ids, tile), tile(im.colorize_ids(ids), "GT motion mask")
    )


def test_flow_residual_and_auto_mask_tiles(app):
    """Beside the weight maps: the flow-epipolar residual and the auto-mask of each model's warp,
    the maps of workbench.diagnostics (not constant on a frame with movers and an E)."""
    app.scrub.gui_frame.value = 5
    wait_rendered(app)
    maps = app.last_frame_info["models"]["ours"]["maps"]
    flow, margin = maps["flow_residual"], maps["auto_mask"]
    assert flow.ndim == 2 and flow.shape == margin.shape
    assert np.nanstd(flow) > 0.01 and np.nanmin(flow) >= 0
    masked = margin[np.isfinite(margin)] >= 0
    assert 0 < masked.mean() < 1
    p = app.models[0].scene(app.state.view.scene)
    np.testing.assert_array_equal(flow, p.maps.flow_residual[5])


def test_a_bare_predictions_array_is_a_model_in_the_datasets_frame_order(synth_root, tmp_path):
    """NAME=FILE.npy (another network's published predictions): row i is the dataset's i-th frame;
    it shows the same depth as the predictions folder it was made from, and a wrong row count is
    refused naming the file."""
    from workbench.app.folder_source import PredictionsArraySource
    from workbench.app.model_sources import make_source

    pred = write_predictions_from_gt(synth_root, tmp_path / "m", seed=3)
    ds = open_dataset(synth_root)
    depth = np.load(pred / "depth.npy")
    row = {tuple(ln.split()): i for i, ln in enumerate((pred / "frames.txt").read_text().splitlines())}
    order = [row[(s.name, s.frame_stem(i))] for s in ds.scenes for i in range(len(s))]
    bare = tmp_path / "bare" / "published.npy"
    bare.parent.mkdir()
    np.save(bare, depth[order])
    source = make_source("other", bare)
    assert isinstance(source, PredictionsArraySource)
    log = lambda m: None  # noqa: E731
    got = load_model_predictions(source, ds, log=log)
    want = load_model_predictions(PredictionsSource("m", pred), ds, log=log)
    for name in ds.names:
        np.testing.assert_array_equal(np.asarray(got[name].depth), np.asarray(want[name].depth))
    np.save(bare, depth[order][:-1])
    with pytest.raises(WorkbenchError, match=r"published\.npy: \d+ rows of depth, but .* has \d+ frames"):
        make_source("other", bare).check(ds)
