"""The objective's recipe options (source reduction, photometric mean, smoothness target and
decay, epipolar weight forms), the sfmlearner-pytorch preset, the weight statistics every run
reports, and the trainer's --objective overrides and held-out depth score."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch

from losses import objective_of_tensors, variant_config
from losses.epipolar import sampson_residual, sampson_residual_pixels
from losses.smoothness import edge_aware_smoothness, second_order_smoothness
from workbench.errors import WorkbenchError
from workbench.geometry import essential_from_pose, pose_vec_to_mat, to_normalized
from workbench.training.config import TrainConfig, parse_override

B, S, H, W = 2, 2, 32, 96


def _K(f=(60.0, 60.0)):
    K = torch.tensor([[f[0], 0.0, (W - 1) / 2], [0.0, f[1], (H - 1) / 2], [0.0, 0.0, 1.0]])
    return K.expand(B, 3, 3).clone()


def _inputs(seed=0, shift=0.3):
    g = torch.Generator().manual_seed(seed)
    tgt = torch.rand(B, 3, H, W, generator=g) * 2 - 1
    src = torch.rand(B, S, 3, H, W, generator=g) * 2 - 1
    disps = [torch.rand(B, 1, H >> lvl, W >> lvl, generator=g) + 0.2 for lvl in range(4)]
    vec = torch.zeros(B, S, 6)
    vec[..., 0] = torch.tensor([shift, -0.5 * shift])  # sideways: part of each view leaves the image
    vec[..., 3:] = torch.randn(B, S, 3, generator=g) * 0.01
    T = pose_vec_to_mat(vec)
    E = essential_from_pose(pose_vec_to_mat(vec + 0.02 * torch.randn(B, S, 6, generator=g)))
    masks = [torch.rand(B, S, H >> lvl, W >> lvl, generator=g) * 0.8 + 0.1 for lvl in range(4)]
    return tgt, src, disps, T, _K(), E, torch.ones(B, S, dtype=torch.bool), masks


def _run(cfg, inputs):
    return objective_of_tensors(cfg, *inputs)


def test_photometric_sum_over_sources_mean_and_all_pixel_normalisation():
    inputs = _inputs()
    base = variant_config("norm-only", normalize_disp=False)
    out = _run(base, inputs)
    err, valid = out.maps["photometric_error"], out.maps["valid"]  # (B, S, 1, H, W)
    assert 0.05 < valid.float().mean() < 0.98  # some pixels leave the view: the options differ
    per_source = torch.stack([err[:, s][valid[:, s]].mean() for s in range(S)])
    frac = torch.stack([valid[:, s].float().mean() for s in range(S)])
    got = {
        ("sum", "valid"): per_source.sum(),
        ("mean", "valid"): per_source.mean(),
        ("sum", "all"): (per_source * frac).sum(),
    }
    for (reduction, mean), want in got.items():
        cfg = variant_config(
            "norm-only", normalize_disp=False, source_reduction=reduction, photometric_mean=mean
        )
        value = _run(cfg, inputs).terms["photometric/0"]
        assert value.item() == pytest.approx(want.item(), rel=1e-5), (reduction, mean)
    assert base.source_reduction == "sum"  # eq. 3: every preset sums over the sources


def test_smoothness_target_and_decay():
    inputs = _inputs(1)
    disps, tgt = inputs[2], inputs[0]
    cfg = variant_config("sfmlearner-noexp", smooth_target="depth", smooth_decay=2.3, smooth_weight=0.1)
    out = _run(cfg, inputs)
    assert out.terms["smoothness/0"].item() == pytest.approx(
        second_order_smoothness(1 / disps[0]).item(), rel=1e-6
    )
    cfg1 = variant_config("norm-only", normalize_disp=False)
    out1 = _run(cfg1, inputs)
    assert out1.terms["smoothness/0"].item() == pytest.approx(
        edge_aware_smoothness(disps[0], tgt).item(), rel=1e-6
    )
    total = sum(
        out.terms[f"photometric/{lvl}"] + 0.1 / 2.3**lvl * out.terms[f"smoothness/{lvl}"] for lvl in range(4)
    )
    assert out.total.item() == pytest.approx(total.item(), rel=1e-5)


def test_sfmlearner_pytorch_preset_is_its_readme_recipe():
    cfg = variant_config("sfmlearner-pytorch")
    assert (cfg.weighting, cfg.smoothness, cfg.smooth_target) == ("explainability", "second_order", "depth")
    assert (cfg.smooth_weight, cfg.smooth_decay, cfg.exp_weight) == (0.1, 2.3, 0.2)
    assert (cfg.normalize_disp, cfg.photometric_mean, cfg.source_reduction) == (False, "all", "sum")
    # its photometric term: mask-weighted error, invalid pixels count as zeros, summed over sources
    inputs = _inputs(2)
    out = _run(cfg, inputs)
    err, valid, mask = out.maps["photometric_error"], out.maps["valid"], out.maps["explainability"]
    want = sum(torch.where(valid[:, s], err[:, s] * mask[:, s], 0).mean() for s in range(S))
    assert out.terms["photometric/0"].item() == pytest.approx(want.item(), rel=1e-5)


def test_sampson_in_pixels_is_focal_times_normalised_and_zero_on_true_matches():
    g = torch.Generator().manual_seed(4)
    N = 3
    K = _K()[:1].expand(N, 3, 3).clone()
    E = essential_from_pose(pose_vec_to_mat(torch.randn(N, 6, generator=g) * 0.1))
    uv_t = torch.rand(N, 2, 4, 5, generator=g) * torch.tensor([W, H]).reshape(1, 2, 1, 1)
    uv_s = uv_t + torch.randn(N, 2, 4, 5, generator=g) * 3
    ones = torch.ones(N, 1, 4, 5)
    px = sampson_residual_pixels(torch.cat([uv_s, ones], 1), torch.cat([uv_t, ones], 1), E, K)
    norm = sampson_residual(to_normalized(uv_s, K), to_normalized(uv_t, K), E)
    assert torch.allclose(px, 60.0 * norm, rtol=1e-4, atol=1e-5)
    # a static point seen by a camera that moves by exactly E's pose: residual ~ 0
    T = pose_vec_to_mat(torch.tensor([[0.3, 0.05, 1.0, 0.01, -0.02, 0.0]]))
    X = torch.tensor([[[2.0, -1.0, 0.5], [0.5, 0.3, -0.2], [8.0, 10.0, 12.0]]])  # (1, 3 coords, 3 points)
    Xs = T[:, :3, :3] @ X + T[:, :3, 3:]
    Kp = _K()[:1]
    pt, ps = Kp @ X, Kp @ Xs
    pt, ps = (pt / pt[:, 2:]).reshape(1, 3, 1, 3), (ps / ps[:, 2:]).reshape(1, 3, 1, 3)
    r = sampson_residual_pixels(ps, pt, essential_from_pose(T), Kp)
    assert r.abs().max() < 1e-3


def test_weight_norm_mean_keeps_the_mean_and_temperature_sharpens():
    inputs = _inputs(5, shift=0.05)
    cfg = variant_config("ours", normalize_disp=False, residual="sampson_px", weight_norm="mean")
    out = _run(cfg, inputs)
    w, valid = out.maps["epipolar_weight"], out.maps["valid"]
    for b in range(B):
        for s in range(S):
            assert w[b, s][valid[b, s]].mean().item() == pytest.approx(1.0, rel=1e-4)
    assert out.terms["epipolar_weight_p99"] > out.terms["epipolar_weight_p50"]  # it reweights
    plain = _run(variant_config("ours", normalize_disp=False, residual="sampson_px"), inputs)
    sharp = _run(
        variant_config("ours", normalize_disp=False, residual="sampson_px", residual_temperature=0.5), inputs
    )
    r = plain.maps["epipolar_residual"]
    ok = r < 2.0  # below the bound for both (5 * 0.5)
    assert torch.allclose(sharp.maps["epipolar_weight"][ok], torch.exp(r[ok] / 0.5), rtol=1e-5)


def test_weight_statistics_of_every_variant():
    inputs = _inputs(6, shift=0.05)
    for name in ("ours", "sfmlearner-pytorch", "sfmlearner"):
        out = _run(variant_config(name), inputs)
        r, valid = out.maps["epipolar_residual"], out.maps["valid"]
        q = torch.quantile(r[valid].float(), torch.tensor([0.5, 0.99]))
        assert out.terms["epipolar_residual_p50"].item() == pytest.approx(q[0].item(), rel=1e-4)
        assert out.terms["epipolar_residual_p99"].item() == pytest.approx(q[1].item(), rel=1e-4)
        assert out.terms["epipolar_residual_max"].item() == pytest.approx(r[valid].max().item(), rel=1e-6)
        assert out.terms["epipolar_residual_p99"] > 0  # the residual is seen even where it is not applied
        if name == "ours":
            wq = torch.quantile(out.maps["epipolar_weight"][valid], torch.tensor([0.5, 0.99]))
            assert out.terms["epipolar_weight_p99"].item() == pytest.approx(wq[1].item(), rel=1e-4)
            assert out.terms["epipolar_weight_p99"] > 1
        else:
            assert out.terms["epipolar_weight_p50"] == 1 and out.terms["epipolar_weight_p99"] == 1


def test_objective_overrides_are_typed_by_their_field_and_refused_with_the_item():
    assert parse_override("smooth_weight=0.05") == ("smooth_weight", 0.05)
    assert parse_override("normalize-disp=false") == ("normalize_disp", False)
    assert parse_override("residual=sampson_px") == ("residual", "sampson_px")
    assert parse_override("smooth_decay=2") == ("smooth_decay", 2.0)  # a float field reads a float
    assert isinstance(parse_override("smooth_decay=2")[1], float)
    assert parse_override("num_scales=3") == ("num_scales", 3)
    cfg = TrainConfig(objective=("smooth_weight=0.05", "residual=sampson_px"))
    typed = TrainConfig(objective={"smooth_weight": 0.05, "residual": "sampson_px"})
    assert cfg == typed  # KEY=VALUE items and typed values give the same config
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(WorkbenchError, match="KEY=VALUE"):
        TrainConfig(objective=("smooth_weight",))
    with pytest.raises(WorkbenchError, match="unknown objective option"):
        TrainConfig(objective={"smooth_wieght": 0.1})
    with pytest.raises(WorkbenchError, match="residual"):
        TrainConfig(objective=("residual=geometric",))  # refused when the config is made
    for item, needle in (
        ("smooth_weight=abc", "smooth_weight='abc': must be a number"),
        ("num_scales=2.5", "num_scales=2.5: must be an integer"),
        ("normalize_disp=maybe", "normalize_disp='maybe': must be true or false"),
        ("max_residual=inf", "max_residual=inf: must be a finite number"),
    ):
        with pytest.raises(WorkbenchError, match=re.escape(needle)):
            TrainConfig(objective=(item,))
    spec = TrainConfig.preset("sfmlearner-pytorch", objective={"weighting": "epipolar"}).variant_spec
    assert (spec.explainability, spec.normalize_output, spec.needs_essential) == (False, False, True)
    # the nested, complete objective: the preset with the overrides, dumped with the config
    assert cfg.objective_config.smooth_weight == 0.05 and cfg.objective_config.residual == "sampson_px"
    assert cfg.to_dict()["objective_config"]["residual"] == "sampson_px"
    assert "objective" not in cfg.to_dict()  # no KEY=VALUE strings are stored
    # replace keeps the objective (a typed field like any other); new overrides apply on top of it
    assert cfg.replace(steps=5).objective_config == cfg.objective_config
    again = cfg.replace(objective={"max_residual": 3.0}).objective_config
    assert (again.smooth_weight, again.max_residual) == (0.05, 3.0)


def test_train_cli_objective_override_reaches_the_run(make_synth, tmp_path, tiny_train_argv):
    from workbench.cli import main

    data = make_synth(tmp_path / "data", scenes=2, frames=6, height=32, width=96, val_scenes=1)
    out = tmp_path / "run"
    argv = tiny_train_argv(data, out, "--steps", "2", "--val-every", "2", "--variant", "sfmlearner-pytorch")
    argv += ["--objective", "smooth_weight=0.3", "--objective", "smooth_decay=2", "--residual", "sampson_px"]
    assert main([*argv, "--no-normalize-disp"]) == 0
    saved = json.loads((out / "config.json").read_text())
    resolved = saved["objective_config"]  # the nested, typed objective of the run
    assert (resolved["smooth_weight"], resolved["smooth_decay"], resolved["normalize_disp"]) == (
        0.3,
        2.0,
        False,
    )
    assert (resolved["residual"], resolved["smoothness"]) == ("sampson_px", "second_order")
    assert TrainConfig.from_dict(saved).to_dict() == saved  # config.json is a plain dump of the config
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    detail = [r for r in lines if r.get("event") == "validation_detail"]
    assert detail and 0 < detail[-1]["depth_abs_rel"] < 10 and detail[-1]["depth_images"] == 6
    # resuming with another objective is refused before anything is written
    before = (out / "metrics.jsonl").read_text()
    argv = tiny_train_argv(data, out, "--steps", "4", "--variant", "sfmlearner-pytorch", "--resume")
    assert main([*argv, "--objective", "smooth_weight=0.1"]) == 2
    assert (out / "metrics.jsonl").read_text() == before


class _ConstantDepth(torch.nn.Module):
    def __init__(self, disp: float):
        super().__init__()
        self.disp = disp

    def forward(self, x):
        return [torch.full((x.shape[0], 1, x.shape[2], x.shape[3]), self.disp)]


def test_heldout_depth_score_of_a_constant_and_of_the_truth(make_synth, tmp_path):
    from workbench.data.folders import list_scenes
    from workbench.depth_metrics import DepthEvalConfig, evaluate_image, mean_metrics
    from workbench.training.heldout import heldout_depth_score

    data = make_synth(tmp_path / "data", scenes=2, frames=5, height=32, width=96, val_scenes=1)
    scenes = list_scenes(data, "val")
    score = heldout_depth_score(_ConstantDepth(0.5), scenes, 32, 96, torch.device("cpu"), batch_size=3)
    cfg = DepthEvalConfig(crop="none", max_depth=80.0)
    want = mean_metrics(
        [
            evaluate_image(sc.read_depth(i), np.full((32, 96), 2.0), cfg)
            for sc in scenes
            for i in range(len(sc))
        ]
    )
    assert score["images"] == 5 and score["abs_rel"] == pytest.approx(want["abs_rel"], rel=1e-6)
    assert score["disp_min"] == score["disp_max"] == 0.5
    assert score["abs_rel"] > 0.2  # a constant is far from the truth
    from workbench.training.heldout import constant_depth_score

    assert constant_depth_score(scenes) == pytest.approx(score["abs_rel"], rel=1e-6)
    sub = heldout_depth_score(_ConstantDepth(0.5), scenes, 32, 96, torch.device("cpu"), max_frames=2)
    assert sub["images"] == 2


def test_normalised_disparity_mean_reaches_the_network_and_the_checkpoint_record():
    from models.arch import ArchConfig, build_networks

    cfg = TrainConfig(variant="ours", objective=("normalized_disp_mean=5",))
    arch = cfg.arch().to_dict()
    assert arch["disp_mean"] == 5.0 and ArchConfig.from_dict(arch) == cfg.arch()
    assert (
        "disp_mean" not in TrainConfig(variant="ours").arch().to_dict()
    )  # the paper's 1: old records unchanged
    torch.manual_seed(0)
    depth_net, _ = build_networks(arch)
    depth_net.eval()
    disps = depth_net(torch.rand(2, 3, 32, 96) * 2 - 1)
    for d in disps:
        assert torch.allclose(d.mean(dim=(1, 2, 3)), torch.full((2,), 5.0), rtol=1e-5)
    with pytest.raises(WorkbenchError, match="normalized_disp_mean"):
        TrainConfig(variant="ours", objective={"normalized_disp_mean": 0})
