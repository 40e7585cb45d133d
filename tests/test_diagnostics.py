"""workbench.diagnostics: one source for every diagnostic map.

- the maps-agree test: one checkpoint and frame through `sfmwb eval depth --moving`, the training
  recorder (its .rrd read back with the project's reader) and the app's checkpoint source give
  the same moving-object score map and the same AUC;
- for every variant the residual map is a real map: the moving-object AUCs differ between
  frames (not a flat 0.5), also for variants that do not weight by the residual;
- properties of the residual of a prediction (zero for the true pose, growing off it).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from support.checkpoints import random_checkpoint

from workbench.cli import main

H, W = 64, 208


def _arch(variant: str) -> dict:
    from losses.variants import variant_config

    ocfg = variant_config(variant)
    return {
        "depth_net": "DispNet",
        "depth_batch_norm": False,
        "normalize_output": bool(ocfg.normalize_disp),
        "pose_net": "PoseExpNet" if ocfg.weighting == "explainability" else "PoseNet",
        "pose_batch_norm": False,
        "num_views": 3,
    }


def _checkpoint(path, variant: str, seed: int = 0):
    return random_checkpoint(path, H, W, variant=variant, seed=seed, step=1, arch=_arch(variant))


@pytest.fixture(scope="module")
def data(module_tmp):
    """One scene of 8 frames with moving objects and its five-point cache."""
    from workbench.data.synth import SynthConfig, generate

    root = module_tmp.mktemp("diag")
    generate(root, SynthConfig(scenes=1, frames=8, height=H, width=W, moving=3, seed=3, layout="folders"))
    assert main(["essential", str(root), "--workers", "1", "--no-progress"]) == 0
    return root


@pytest.mark.parametrize("variant", ["ours", "sfmlearner"])
def test_eval_recorder_and_app_give_the_same_maps_and_aucs(data, tmp_path, variant):
    from workbench.app.cache import load_model_predictions
    from workbench.app.checkpoint_source import CheckpointSource
    from workbench.app.dataset_root import open_dataset
    from workbench.data.dataset import SnippetDataset
    from workbench.diagnostics import ModelNetworks, objective_for, snippet_score_maps
    from workbench.diagnostics.moving import source_mean
    from workbench.inference import load_model
    from workbench.recording import paths
    from workbench.recording.reader import open_recording
    from workbench.recording.training import TrainingRecorder
    from workbench.training.observers import RunInfo, StepInfo
    from workbench.training.step import forward, score

    ckpt = _checkpoint(tmp_path / "run" / "best.pt", variant)
    # --- eval --moving: the JSON report's per-frame AUC, and the maps of the function it calls
    report = tmp_path / "eval.json"
    argv = ["eval", "depth", "--data", str(data), "--split", "all", "--checkpoint", str(ckpt), "--moving"]
    assert main([*argv, "--json", str(report), "--no-progress"]) == 0
    per_frame = {
        f["frame"]: f["auc"] for f in json.loads(report.read_text())["moving"]["epipolar_weight"]["per_frame"]
    }
    ds = SnippetDataset(data, None, H, W, essential=True, ground_truth=True)
    scene = ds.scenes[0]
    k = 2  # an item in the middle of the scene
    t = int(ds.items[k][1])
    label = f"{scene.name} {scene.frame_stem(t)}"
    assert label in per_frame and np.isfinite(per_frame[label])
    model = load_model(ckpt, device="cpu")
    imgs = [scene.read_image(i) for i in (t - 1, t, t + 1)]
    E, E_valid = ds.caches[0].for_snippet(t, [t - 1, t + 1])
    m = snippet_score_maps(model, imgs, scene.K, E, E_valid)
    eval_score, eval_ok = source_mean(m["epipolar_weight"], m["valid"])

    # --- the training recorder on the same frame (the trainer's forward and objective)
    batch = torch.utils.data.default_collate([ds[k]])
    ocfg = objective_for(variant)
    with torch.no_grad():
        outputs = forward(ModelNetworks(model), batch)
        objective = score(ocfg, outputs, batch)
    rrd = tmp_path / "train.rrd"
    rec = TrainingRecorder.open(rrd, log_images_every=1)
    rec.on_start(RunInfo(config={}, out=str(tmp_path), start_step=0, total_steps=1, variant=variant))
    rec.on_step(StepInfo(1, 2e-4, 1.0, 0.1, 10.0, False), batch, outputs, objective)
    rec.on_end()
    r = open_recording(rrd)
    rec_score = np.asarray(r.at(paths.MOVING_SCORE, 1), np.float64)
    rec_auc = r.scalars(paths.moving_auc_path("epipolar_weight"))[1][0]
    assert r.at(paths.E_SOURCE, 1) == "five-point cache"

    # --- the app's checkpoint source
    preds = load_model_predictions(CheckpointSource(variant, ckpt), open_dataset(data), log=lambda msg: None)
    p = preds[scene.name]
    app_score = np.exp(np.asarray(p.maps.ours_log_weight[t], np.float64))
    assert p.e_source == "five-point cache"

    # the same map (float32 storage in the recording and the app) and the same AUC, exactly
    assert eval_ok.any() and np.nanmax(eval_score) > np.nanmin(eval_score)
    np.testing.assert_array_equal(np.isfinite(rec_score), eval_ok)
    np.testing.assert_array_equal(np.isfinite(app_score), eval_ok)
    np.testing.assert_allclose(rec_score[eval_ok], eval_score[eval_ok], rtol=1e-6)
    np.testing.assert_allclose(app_score[eval_ok], eval_score[eval_ok], rtol=1e-6)
    assert per_frame[label] == rec_auc == p.metrics["auc"][t]
    for f, auc in per_frame.items():  # every frame eval scored: the app took the same AUC
        i = next(i for i in range(len(scene)) if f == f"{scene.name} {scene.frame_stem(i)}")
        assert auc == p.metrics["auc"][i]


VARIANTS = (
    "ours",
    "ours-paper",
    "epi-only",
    "norm-only",
    "sfmlearner-noexp",
    "sfmlearner",
    "sfmlearner-pytorch",
)


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_has_a_residual_map_whose_auc_ranks_frames(data, tmp_path, variant):
    """Variants that do not weight by the residual (norm-only, sfmlearner, ...) still get the
    residual of their warp under the five-point E, so the moving-object AUC differs between
    frames instead of a flat 0.5 (an all-ones weight would give 0.5 on every frame)."""
    from workbench.data.folders import list_scenes
    from workbench.diagnostics import diagnose_snippet, frame_aucs, snippet_essential
    from workbench.inference import load_model

    model = load_model(_checkpoint(tmp_path / "ck.pt", variant, seed=1), device="cpu")
    scene = list_scenes(data)[0]
    aucs = []
    for t in range(1, len(scene) - 1):
        imgs = {i: scene.read_image(i) for i in (t - 1, t, t + 1)}
        E, ok, src = snippet_essential(scene, t, [t - 1, t + 1], imgs)
        assert src == "five-point cache" and ok.any()
        _, diag = diagnose_snippet(model, [imgs[t - 1], imgs[t], imgs[t + 1]], scene.K, E, ok, src)
        r = diag.residual[0][diag.valid[0] & diag.E_valid[0, :, None, None, None]]
        assert r.numel() and float(r.max()) > float(r.min())  # a map, not a constant
        assert diag.weights_by_residual == (variant in ("ours", "ours-paper", "epi-only"))
        if not diag.weights_by_residual:
            assert bool((diag.applied_weight == 1).all())  # and it is labelled as not applied
        aucs.append(frame_aucs(diag, scene.read_motion(t)[None])["epipolar_weight"][0])
    aucs = np.array(aucs)
    aucs = aucs[np.isfinite(aucs)]
    assert len(aucs) >= 4
    assert np.ptp(aucs) > 0.02 and np.abs(aucs - 0.5).max() > 0.02  # a ranking, not a flat 0.5
    assert len(np.unique(np.round(aucs, 6))) == len(aucs)  # every frame has its own place


def test_residual_of_a_prediction_is_zero_for_the_true_pose_and_grows_off_it():
    from workbench.diagnostics import diagnose_prediction
    from workbench.geometry import essential_from_pose, pose_vec_to_mat

    rng = np.random.default_rng(0)
    K = np.array([[60.0, 0, 47.5], [0, 60, 15.5], [0, 0, 1]])
    depth = rng.uniform(4, 20, (32, 96)).astype(np.float32)
    imgs = [rng.integers(0, 255, (32, 96, 3), dtype=np.uint8) for _ in range(3)]
    T = pose_vec_to_mat(
        torch.tensor([[0.1, 0.0, -0.5, 0.0, 0.01, 0.0], [-0.1, 0.0, 0.5, 0.0, -0.01, 0.0]])
    ).numpy()
    E = essential_from_pose(torch.as_tensor(T)).numpy()
    ok = np.ones(2, bool)
    d = diagnose_prediction(depth, T, imgs, K, E, ok, "ground-truth poses")
    valid = d.valid[0, :, 0].numpy()
    r = d.residual[0, :, 0].numpy()
    assert valid.mean() > 0.5 and r[valid].max() < 1e-5  # any depth: on the epipolar line
    T_off = T.copy()
    T_off[:, 0, 3] += 0.3  # a pose that disagrees with E
    r_off = diagnose_prediction(depth, T_off, imgs, K, E, ok, "ground-truth poses").residual[0, :, 0].numpy()
    assert np.median(r_off[valid]) > 1e-3
    none = diagnose_prediction(depth, T_off, imgs, K, E, np.array([True, False]), "ground-truth poses")
    assert float(none.residual[0, 1].abs().max()) == 0.0 and bool((none.ours_weight[0, 1] == 1).all())
    assert float(none.ours_weight[0, 0].max()) > 1.0


def test_objective_of_a_checkpoint_follows_its_saved_config():
    from workbench.diagnostics import objective_for
    from workbench.training.config import TrainConfig

    saved = TrainConfig(
        data="d", out="o", variant="ours", objective=("residual=sampson", "max_residual=3")
    ).to_dict()
    for config in (saved, {"objective": ["residual=sampson", "max_residual=3"]}):
        cfg = objective_for("ours", config)
        assert (cfg.residual, cfg.max_residual, cfg.weighting) == ("sampson", 3.0, "epipolar")
    assert objective_for("ours").residual == "algebraic"
    assert objective_for("sfmlearner", {}, has_mask=False).weighting == "none"
    assert objective_for("no-such-variant") is None
