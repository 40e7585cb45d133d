"""ours-flow: the paper's objective with the photometric weight of moving pixels turned down by
the DIS flow's epipolar residual and monodepth2's auto-mask (losses.variants)."""

import json

import pytest
import torch

from losses import objective_of_tensors, variant_config
from workbench.geometry import pose_vec_to_mat


def _batch(B=2, S=2, H=32, W=96, seed=0):
    g = torch.Generator().manual_seed(seed)
    tgt = torch.rand(B, 3, H, W, generator=g) * 2 - 1
    srcs = torch.rand(B, S, 3, H, W, generator=g) * 2 - 1
    disps = [torch.full((B, 1, H >> k, W >> k), 0.5) for k in range(4)]
    T = pose_vec_to_mat(torch.tensor([0.0, 0.0, 0.2, 0.0, 0.0, 0.0]).expand(B, S, 6))
    f = 0.6 * W
    K = torch.tensor([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]]).expand(B, 3, 3)
    E = torch.zeros(B, S, 3, 3)
    return tgt, srcs, disps, T, K, E, torch.zeros(B, S, dtype=torch.bool)


def test_flow_residual_turns_the_photometric_weight_down():
    tgt, srcs, disps, T, K, E, E_valid = _batch()
    cfg = variant_config("ours-flow", moving_evidence="flow")
    with pytest.raises(ValueError, match="flow_residual"):
        objective_of_tensors(cfg, tgt, srcs, disps, T, K, E, E_valid)
    still = torch.zeros(2, 2, 1, 32, 96)
    moving = still.clone()
    moving[..., :, :48] = 10.0  # half of every image 10 px off its epipolar lines: weight e^-10
    a = objective_of_tensors(cfg, tgt, srcs, disps, T, K, E, E_valid, flow_residual=still)
    b = objective_of_tensors(cfg, tgt, srcs, disps, T, K, E, E_valid, flow_residual=moving)
    plain = objective_of_tensors(variant_config("ours"), tgt, srcs, disps, T, K, E, E_valid)
    assert a.terms["photometric/0"] == pytest.approx(float(plain.terms["photometric/0"]), rel=1e-6)
    assert float(b.terms["photometric/0"]) < 0.7 * float(a.terms["photometric/0"])
    factor = b.maps["moving_factor"]
    assert factor[..., :48].max() < 1e-4 and factor[..., 48:].min() == pytest.approx(1.0)
    assert "moving_factor" not in plain.maps


def test_auto_mask_leaves_out_pixels_the_unwarped_source_explains():
    tgt, srcs, disps, T, K, E, E_valid = _batch()
    cfg = variant_config("ours", moving_evidence="automask")
    # sources equal to the target: not warping explains every pixel (a camera standing still)
    same = tgt[:, None].expand_as(srcs).clone()
    out = objective_of_tensors(cfg, tgt, same, disps, T, K, E, E_valid)
    assert float(out.terms["photometric/0"]) == 0.0
    assert float(out.maps["moving_factor"].max()) == 0.0
    # independent noise: the warp and the identity are equally wrong, so only some pixels go
    out = objective_of_tensors(cfg, tgt, srcs, disps, T, K, E, E_valid)
    kept = float(out.maps["moving_factor"].mean())
    assert 0.05 < kept < 0.95


def test_ours_flow_trains_from_the_flow_cache(make_synth, tmp_path, tiny_train_argv):
    from workbench.cli import main
    from workbench.data.dataset import SnippetDataset

    # 64x208 frames: SIFT finds too few matches for a five-point E below that
    data = make_synth(tmp_path / "data", scenes=2, frames=6, height=64, width=208, val_scenes=1)
    out = tmp_path / "run"
    argv = tiny_train_argv(data, out, "--variant", "ours-flow", "--steps", "2", "--val-every", "2")
    assert main(["essential", str(data)]) == 0
    assert main(argv) == 2  # no flow cache yet: refused, nothing written
    assert not out.exists() or not (out / "last.pt").exists()
    assert main(["flow", str(data), "--no-progress"]) == 0
    ds = SnippetDataset(data, "train", 64, 208, augment=True, essential=True, flow=True)
    items = [ds[(i, 3)] for i in range(len(ds))]
    assert any(bool(it["E_valid"].any()) for it in items)
    for it in items:
        r = it["flow_residual"]
        assert r.shape == (2, 1, 64, 208) and torch.isfinite(r).all()
        assert not r[~it["E_valid"]].any()  # no E: no evidence
    assert max(float(it["flow_residual"].max()) for it in items) > 0
    assert main(argv) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["objective_config"]["moving_evidence"] == "flow+automask"


def test_diagnostics_of_an_ours_flow_checkpoint_apply_the_flow_factor(make_synth, tmp_path):
    """eval and the app score an ours-flow checkpoint with the factors it trained with (DIS flow
    on the fly, the auto-mask), so its 'applied weight' is the weight it applies, below what
    `ours` would apply wherever the evidence says moving or static-with-the-camera."""
    from support.checkpoints import random_checkpoint

    from workbench.data.folders import list_scenes
    from workbench.diagnostics import diagnose_snippet, snippet_essential
    from workbench.inference import load_model

    data = make_synth(tmp_path / "data", scenes=1, frames=5, height=64, width=208)
    model = load_model(random_checkpoint(tmp_path / "ours-flow.pt", 64, 208, variant="ours-flow"))
    scene = list_scenes(data)[0]
    images = {i: scene.read_image(i) for i in range(len(scene))}
    E, E_valid, e_source = snippet_essential(scene, 2, [1, 3], images)
    assert E_valid.any(), e_source
    _, diag = diagnose_snippet(model, [images[1], images[2], images[3]], scene.K, E, E_valid, e_source)
    applied, ours = diag.applied_weight[0, :, 0], diag.ours_weight[0, :, 0]
    valid = diag.valid[0, :, 0]
    assert bool((applied[valid] <= ours[valid] + 1e-6).all())
    assert float((applied[valid] < 0.5 * ours[valid]).float().mean()) > 0.01  # the factors act
