"""The app's checkpoint source: predictions computed once through workbench.inference and the
objective's maps, cached beside the checkpoint, read back on the next start."""

from __future__ import annotations

import time

import numpy as np
import pytest

from workbench.app.sources import load_model_predictions, open_dataset


@pytest.mark.parametrize("pose_net", [pytest.param("PoseNet", marks=pytest.mark.slow), "PoseExpNet"])
def test_checkpoint_model_predicted_once_and_cached(synth_root, tmp_path, pose_net):
    import torch

    from models.arch import build_networks
    from workbench.app.sources import CheckpointSource
    from workbench.training.checkpoint import make_checkpoint, save_checkpoint

    torch.manual_seed(0)
    arch = {
        "depth_net": "DispNet",
        "depth_batch_norm": True,
        "normalize_output": False,
        "pose_net": pose_net,
        "pose_batch_norm": True,
        "num_views": 3,
    }
    depth_net, pose = build_networks(arch)
    variant = "ours" if pose_net == "PoseNet" else "sfmlearner"
    ckpt = make_checkpoint(
        step=1,
        variant=variant,
        config={"height": 64, "width": 208},
        arch=arch,
        depth_net=depth_net.state_dict(),
        pose_net=pose.state_dict(),
    )
    path = save_checkpoint(tmp_path / "run" / "best.pt", ckpt)
    ds = open_dataset(synth_root)
    ds = type(ds)(root=ds.root, scenes=ds.scenes[:1], image_size=ds.image_size, fingerprints=ds.fingerprints)
    first = load_model_predictions(CheckpointSource("ck", path), ds, log=lambda m: None)
    p = first[ds.scenes[0].name]
    n = len(ds.scenes[0])
    assert p.depth.shape == (n, 64, 208) and p.has_depth.all()
    assert np.isfinite(p.T_src_tgt[1:-1]).all() and np.isnan(p.T_src_tgt[0]).all()
    w = np.asarray(p.epi_log_weight[1:-1], np.float32)  # NaN only where no source has a valid warp
    assert np.isfinite(w).any() and np.nanmin(w) >= 0
    assert (p.explainability is not None) == (pose_net == "PoseExpNet")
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
    from workbench.app.sources import CheckpointSource, PredictionsSource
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
