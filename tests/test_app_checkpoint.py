"""The app's checkpoint source: predictions computed once through workbench.inference and the
objective's maps, cached beside the checkpoint, read back on the next start."""

from __future__ import annotations

import time

import numpy as np
import pytest
from support.checkpoints import random_checkpoint

from workbench.app.cache import load_model_predictions
from workbench.app.dataset_root import open_dataset


@pytest.mark.parametrize("pose_net", [pytest.param("PoseNet", marks=pytest.mark.slow), "PoseExpNet"])
def test_checkpoint_model_predicted_once_and_cached(synth_root, tmp_path, pose_net, monkeypatch):
    from workbench.app import checkpoint_source as checkpoint
    from workbench.app.checkpoint_source import CheckpointSource

    variant = "ours" if pose_net == "PoseNet" else "sfmlearner"
    path = random_checkpoint(tmp_path / "run" / "best.pt", 64, 208, pose_net, variant, step=1)
    ds = open_dataset(synth_root)
    ds = type(ds)(root=ds.root, scenes=ds.scenes[:1], image_size=ds.image_size, fingerprints=ds.fingerprints)
    seen = []  # images through the depth net: each frame once (a target's forward gives its depth)
    real = checkpoint._model

    def counted(*a):
        model = real(*a)
        if not seen:
            model.depth_net.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].shape[0]))
            seen.append(0)
        return model

    monkeypatch.setattr(checkpoint, "_model", counted)
    first = load_model_predictions(CheckpointSource("ck", path), ds, log=lambda m: None)
    assert sum(seen) == len(ds.scenes[0])
    p = first[ds.scenes[0].name]
    n = len(ds.scenes[0])
    assert p.depth.shape == (n, 64, 208) and p.has_depth.all()
    assert np.isfinite(p.T_src_tgt[1:-1]).all() and np.isnan(p.T_src_tgt[0]).all()
    m = p.maps
    # the residual an untrained net's warp would see under E is a real map: it varies over the
    # pixels of each target (an all-zero or constant map fails), for both variants
    w = np.asarray(m.ours_log_weight[1:-1], np.float32)
    assert (np.nanmax(w.reshape(n - 2, -1), 1) > np.nanmin(w.reshape(n - 2, -1), 1) + 1e-4).all()
    assert np.isnan(m.ours_log_weight[0]).all() and np.isnan(m.residual[-1]).all()  # no snippet there
    assert m.e_source in ("five-point cache", "five-point on the fly")
    assert np.isfinite(m.E[1:-1]).any()
    # the applied weight: only a variant that weights by the residual has one, and for `ours` it
    # is the weight `ours` would apply
    if variant == "ours":
        np.testing.assert_allclose(
            np.asarray(m.applied_log_weight, np.float32), np.asarray(m.ours_log_weight, np.float32), atol=1e-3
        )
    else:
        assert m.applied_log_weight is None and m.weighting == "explainability"
    assert (m.explainability is not None) == (pose_net == "PoseExpNet")
    aucs = p.metrics["auc"][np.isfinite(p.metrics["auc"])]
    assert len(aucs) >= 3 and np.ptp(aucs) > 1e-3 and not np.allclose(aucs, 0.5)
    assert (path.parent / "app_cache").is_dir()
    t0 = time.perf_counter()
    again = load_model_predictions(CheckpointSource("ck", path), ds, log=lambda m: None)
    assert time.perf_counter() - t0 < 1.0
    np.testing.assert_array_equal(np.asarray(again[ds.scenes[0].name].depth), np.asarray(p.depth))


def test_sfmwb_predict_output_matches_the_checkpoint_source(synth_root, tmp_path):
    """The predictions format as `sfmwb predict --poses` writes it is read back as the checkpoint
    itself predicts: same depth, same snippet poses."""
    import torch

    from models.arch import build_networks
    from workbench.app.checkpoint_source import CheckpointSource
    from workbench.app.folder_source import PredictionsSource
    from workbench.cli import main
    from workbench.training.checkpoint import make_checkpoint, save_checkpoint

    torch.manual_seed(1)
    arch = {
        "depth_net": "DispNet",
        "depth_batch_norm": True,
        "normalize_output": False,
        "pose_net": "PoseNet",
        "pose_batch_norm": True,
        "num_views": 3,
    }
    depth_net, pose = build_networks(arch)
    ckpt = make_checkpoint(
        step=1,
        variant="ours",
        config={"height": 64, "width": 208},
        arch=arch,
        depth_net=depth_net.state_dict(),
        pose_net=pose.state_dict(),
    )
    path = save_checkpoint(tmp_path / "run" / "best.pt", ckpt)
    out = tmp_path / "pred"
    assert (
        main(
            [
                "predict",
                str(path),
                str(synth_root),
                "--split",
                "val",
                "--out",
                str(out),
                "--poses",
                "--device",
                "cpu",
            ]
        )
        == 0
    )
    from workbench.data.folders import read_split

    ds = open_dataset(synth_root)
    val = read_split(synth_root, "val")
    ds = type(ds)(
        root=ds.root,
        scenes=tuple(s for s in ds.scenes if s.name in val),
        image_size=ds.image_size,
        fingerprints=ds.fingerprints,
    )
    name = ds.scenes[0].name
    from_files = load_model_predictions(PredictionsSource("p", out), ds, log=lambda m: None)[name]
    from_ckpt = load_model_predictions(CheckpointSource("c", path), ds, log=lambda m: None)[name]
    np.testing.assert_allclose(np.asarray(from_files.depth), np.asarray(from_ckpt.depth), rtol=1e-3)
    ok = np.isfinite(from_ckpt.T_src_tgt).all((1, 2, 3))
    assert ok.sum() == len(ds.scenes[0]) - 2
    np.testing.assert_allclose(from_files.T_src_tgt[ok], from_ckpt.T_src_tgt[ok], atol=1e-5)
