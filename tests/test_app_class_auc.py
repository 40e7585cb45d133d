"""The app's moving-object AUC per motion class (across the epipolar lines, along them, with the
camera): SceneMaps.auc_by_class, the per-frame metrics and the rankings made of it, and the
prediction cache that keeps it."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from support.fake import write_predictions_from_gt

from workbench.app import cache
from workbench.app.cache import load_model_predictions
from workbench.app.dataset_root import open_dataset
from workbench.app.failure import CLASS_AUC_KEYS, METRIC_NAMES, RANKINGS, rank_frames
from workbench.app.folder_source import PredictionsSource
from workbench.app.scene_maps import motion_at
from workbench.data.epipolar_truth import CLASS_ACROSS, CLASS_ALONG, CLASS_WITH_CAMERA
from workbench.diagnostics import snippet_motion_classes
from workbench.diagnostics.moving import class_aucs, roc_auc

CLASS_RANKS = ("lowest AUC: across the lines", "lowest AUC: along the lines", "lowest AUC: with the camera")


class _Bar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _progress(calls: list):
    def progress(desc, total):
        calls.append(desc)
        return _Bar()

    return progress


@pytest.fixture(scope="module")
def world(make_synth, module_tmp):
    """One scene of 6 frames with two crossing movers and one along the road (epipolar/ ground
    truth: across and along, no with-camera mover)."""
    root = module_tmp.mktemp("class_world") / "w"
    return make_synth(root, scenes=1, frames=6, motion_mix=(("crossing", 2), ("along", 1)))


@pytest.fixture(scope="module")
def loaded(world, module_tmp):
    pred = write_predictions_from_gt(world, module_tmp.mktemp("class_models") / "m", depth_noise=0.05, seed=1)
    ds = open_dataset(world)
    out = load_model_predictions(PredictionsSource("m", pred), ds, progress=_progress([]), log=lambda m: None)
    scene = ds.scenes[0]
    return ds, scene, pred, out[scene.name]


def _classes(scene, t):
    return snippet_motion_classes(scene, t, [t - 1, t + 1], scene.read_motion(t))


def test_class_auc_of_a_frame_is_the_auc_on_the_restricted_mask(loaded):
    """auc_by_class[t, across] is the AUC of the weight score `ours` would give the warp, the
    across movers against the static pixels only (the along movers left out), recomputed here
    from the diagnostics of the same snippet; a class the frame does not have is NaN, and so is
    every class of a frame that is no snippet target."""
    from workbench.diagnostics import diagnose_prediction, snippet_essential

    ds, scene, _, p = loaded
    by_class = p.maps.auc_by_class
    n = len(scene)
    assert by_class is not None and by_class.shape == (n, 3) and by_class.dtype == np.float64
    assert np.isnan(by_class[[0, n - 1]]).all()  # the ends are no snippet target
    checked = 0
    for t in (1, 2):
        srcs = [t - 1, t + 1]
        frames = {i: scene.read_image(i) for i in (t - 1, t, t + 1)}
        E, ok_E, e_src = snippet_essential(scene, t, srcs, frames)
        snippet = [frames[t - 1], frames[t], frames[t + 1]]
        diag = diagnose_prediction(p.depth[t], p.T_src_tgt[t], snippet, scene.K, E, ok_E, e_src)
        score, ok = diag.moving_scores(0)["epipolar_weight"]
        h, w = score.shape
        motion = motion_at(scene.read_motion(t), h, w)
        classes = motion_at(_classes(scene, t), h, w)
        for col, code in enumerate((CLASS_ACROSS, CLASS_ALONG, CLASS_WITH_CAMERA)):
            keep = np.asarray(ok, bool) & np.isfinite(score) & ((motion == 0) | (classes == code))
            labels = classes[keep] == code
            if labels.any():
                expected = roc_auc(score[keep], labels)
                assert np.isfinite(expected)
                assert by_class[t, col] == pytest.approx(expected, abs=1e-12), (t, col)
                checked += 1
            else:
                assert np.isnan(by_class[t, col]), (t, col)
        # leaving the along movers out changes the AUC: the across column is not the frame's AUC
        assert by_class[t, 0] != pytest.approx(p.maps.auc[t], abs=1e-6)
    assert checked >= 4  # across and along in both frames
    assert np.isnan(by_class[:, 2]).all()  # no mover moves with the camera in this world


def test_class_aucs_leave_other_movers_out():
    """The pure piece: positives are the class's pixels, negatives the static ones only; the other
    movers (and invalid pixels) change nothing; an absent class is NaN."""
    rng = np.random.default_rng(0)
    score = rng.normal(size=(8, 10))
    motion = np.zeros((8, 10), np.int32)
    motion[:2] = 1  # an across mover
    motion[2:4] = 2  # an along mover
    classes = np.where(motion == 1, CLASS_ACROSS, np.where(motion == 2, CLASS_ALONG, 0))
    ok = np.ones((8, 10), bool)
    ok[7, :3] = False
    score[2:4] += 100.0  # the along mover scores high: it must not touch the across AUC
    out = class_aucs(score, ok, motion, classes)
    static = (motion == 0) & ok
    by_hand = roc_auc(
        np.concatenate([score[:2].ravel(), score[static]]), np.r_[np.ones(20), np.zeros(static.sum())]
    )
    assert out[0] == pytest.approx(by_hand, abs=1e-12)
    assert out[1] == 1.0  # the along mover above every static pixel
    assert np.isnan(out[2])  # no with-camera pixel


def test_metrics_and_rankings_by_class(loaded):
    """frame_metrics gives auc_across / auc_along / auc_with-camera (the columns of auc_by_class);
    the new rankings (in the dropdown's RANKINGS) order frames ascending by that class's AUC,
    labelled with the class, and say why when there is nothing to rank."""
    _, scene, _, p = loaded
    assert set(CLASS_AUC_KEYS) == {"auc_across", "auc_along", "auc_with-camera"}
    assert set(CLASS_AUC_KEYS) <= set(METRIC_NAMES) and set(CLASS_RANKS) <= set(RANKINGS)
    for col, key in enumerate(CLASS_AUC_KEYS):
        np.testing.assert_array_equal(p.metrics[key], p.maps.auc_by_class[:, col])
    for ranking, key, cls in zip(CLASS_RANKS[:2], CLASS_AUC_KEYS, ("across", "along"), strict=False):
        ranked, note = rank_frames(ranking, p, None, "m", "", top=10)
        values = p.metrics[key]
        finite = np.flatnonzero(np.isfinite(values))
        assert note == "" and len(ranked) == len(finite) >= 2
        assert [r.frame for r in ranked] == list(finite[np.argsort(values[finite])])
        assert [r.value for r in ranked] == sorted(r.value for r in ranked)
        r0 = ranked[0]
        assert r0.label == f"frame {r0.frame}: AUC {cls} {values[r0.frame]:.3f}"
    ranked, note = rank_frames("lowest AUC: with the camera", p, None, "m", "", top=10)
    assert ranked == [] and "with-camera" in note  # classes exist, none of this one
    ranked, note = rank_frames("lowest AUC: across the lines", None, None, "m", "", top=10)
    assert ranked == [] and "no predictions" in note


def test_without_epipolar_truth_there_is_nothing_to_rank(world, tmp_path):
    """A world without epipolar/ (no motion classes): auc_by_class is None, the class metrics are
    NaN, the overall AUC is still there, and the class rankings say what they need."""
    root = tmp_path / "w"
    shutil.copytree(world, root)
    for d in root.glob("*/epipolar"):
        shutil.rmtree(d)
    pred = write_predictions_from_gt(root, tmp_path / "m", depth_noise=0.05, seed=1)
    ds = open_dataset(root)
    p = load_model_predictions(PredictionsSource("m", pred), ds, progress=_progress([]), log=lambda m: None)[
        ds.scenes[0].name
    ]
    assert p.maps.auc_by_class is None
    assert np.isfinite(p.metrics["auc"]).sum() >= 2
    for key in CLASS_AUC_KEYS:
        assert np.isnan(p.metrics[key]).all()
    for ranking in CLASS_RANKS:
        ranked, note = rank_frames(ranking, p, None, "m", "", top=5)
        assert ranked == [] and "epipolar/" in note and "synthetic world" in note


def test_damaged_epipolar_file_leaves_the_classes_out(world, tmp_path):
    """A damaged epipolar file: no class AUCs (None), the maps and the overall AUC still come."""
    root = tmp_path / "w"
    shutil.copytree(world, root)
    for f in sorted(root.glob("*/epipolar/*.npz")):
        f.write_bytes(b"not an npz")
    pred = write_predictions_from_gt(root, tmp_path / "m", depth_noise=0.05, seed=1)
    ds = open_dataset(root)
    p = load_model_predictions(PredictionsSource("m", pred), ds, progress=_progress([]), log=lambda m: None)[
        ds.scenes[0].name
    ]
    assert p.maps.auc_by_class is None and np.isfinite(p.metrics["auc"]).sum() >= 2


def test_cache_keeps_class_aucs_and_recomputes_an_old_version(world, tmp_path, monkeypatch):
    """The cache writes auc_by_class and reads it back (a memory map, with the class metrics); a
    cache of the previous version is recomputed, not read; a cache folder without the array
    (older writer) loads with auc_by_class None and the rankings say so instead of crashing."""
    pred = write_predictions_from_gt(world, tmp_path / "m", depth_noise=0.05, seed=1)
    ds = open_dataset(world)
    name = ds.scenes[0].name
    source = PredictionsSource("m", pred)
    calls: list = []

    monkeypatch.setattr(cache, "CACHE_VERSION", cache.CACHE_VERSION - 1)
    load_model_predictions(source, ds, progress=_progress(calls), log=lambda m: None)
    monkeypatch.undo()
    old_dirs = sorted((pred / "app_cache").iterdir())
    assert calls and len(old_dirs) == 1
    (old_dirs[0] / "maps_auc_by_class.npy").unlink()  # the previous version wrote no such array
    assert json.loads((old_dirs[0] / "meta.json").read_text())["version"] == cache.CACHE_VERSION - 1

    calls.clear()
    first = load_model_predictions(source, ds, progress=_progress(calls), log=lambda m: None)[name]
    assert calls, "a cache of the previous version is recomputed"
    folder = next(d for d in (pred / "app_cache").iterdir() if d not in old_dirs)
    assert (folder / "maps_auc_by_class.npy").is_file()
    # the previous version's folder, even under the current key, is refused
    assert cache._read_cache(old_dirs[0]) is None
    calls.clear()
    again = load_model_predictions(source, ds, progress=_progress(calls), log=lambda m: None)[name]
    assert calls == [], "a second start reads the cache"
    assert isinstance(again.maps.auc_by_class, np.memmap)
    np.testing.assert_array_equal(np.asarray(again.maps.auc_by_class), np.asarray(first.maps.auc_by_class))
    for key in CLASS_AUC_KEYS:
        np.testing.assert_array_equal(again.metrics[key], first.metrics[key])
    assert np.isfinite(again.metrics["auc_across"]).sum() >= 2

    (folder / "maps_auc_by_class.npy").unlink()  # a folder written without the array
    bare = cache._read_cache(folder)
    assert bare is not None and bare.maps.auc_by_class is None
    bare.metrics = {k: v for k, v in bare.metrics.items() if k not in CLASS_AUC_KEYS}
    ranked, note = rank_frames("lowest AUC: along the lines", bare, None, "m", "", top=5)
    assert ranked == [] and "epipolar/" in note


def test_checkpoint_maps_have_class_aucs_at_the_model_size(world, tmp_path):
    """A checkpoint's maps (32 x 96 model, 64 x 208 images): the classes are taken at the model's
    size, NaN at the ends and for the absent class, finite for the across movers."""
    from support.checkpoints import random_checkpoint

    from workbench.app.checkpoint_source import CheckpointSource

    path = random_checkpoint(tmp_path / "run" / "best.pt", 32, 96, "PoseNet", "ours", step=1)
    ds = open_dataset(world)
    p = load_model_predictions(CheckpointSource("ck", path), ds, progress=_progress([]), log=lambda m: None)[
        ds.scenes[0].name
    ]
    by_class = p.maps.auc_by_class
    n = len(ds.scenes[0])
    assert by_class is not None and by_class.shape == (n, 3)
    assert np.isnan(by_class[[0, n - 1]]).all() and np.isnan(by_class[:, 2]).all()
    assert np.isfinite(by_class[1:-1, 0]).all() and np.isfinite(by_class[1:-1, 1]).all()
    assert ((by_class[1:-1, :2] >= 0) & (by_class[1:-1, :2] <= 1)).all()
    np.testing.assert_array_equal(p.metrics["auc_along"], by_class[:, 1])
