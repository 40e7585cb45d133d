"""The multi-scale objective: keys and shapes, every variant, numerical safety, and its direction."""

from __future__ import annotations

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from losses import OBJECTIVE_PRESETS, ObjectiveConfig, objective_of_tensors, variant_config
from losses.objective import MAP_KEYS, TERM_KEYS, Objective
from workbench.errors import WorkbenchError
from workbench.geometry import essential_from_pose, inverse_warp, pose_vec_to_mat

B, S, H, W = 2, 2, 32, 96


def flow_kw(cfg, src_imgs):
    """ours-flow's flow_residual for a variant that needs it: zeros (every pixel on its line, so
    the flow factor is 1 and the variant reduces to its other terms)."""
    if cfg.moving_evidence not in ("flow", "flow+automask"):
        return {}
    B, S, _, H, W = src_imgs.shape
    return {"flow_residual": torch.zeros(B, S, 1, H, W)}


def make_K(b=B, f=60.0):
    K = torch.tensor([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]])
    return K.expand(b, 3, 3).clone()


def disp_pyramid(disp0: torch.Tensor, n: int = 4) -> list[torch.Tensor]:
    return [disp0] + [F.interpolate(disp0, scale_factor=0.5**lvl, mode="area") for lvl in range(1, n)]


def random_inputs(seed=0, extreme=False):
    g = torch.Generator().manual_seed(seed)
    tgt = torch.rand(B, 3, H, W, generator=g) * 2 - 1
    src = torch.rand(B, S, 3, H, W, generator=g) * 2 - 1
    if extreme:  # disparities from almost zero to large, poses that throw warps far off the image
        disps = [
            torch.exp(torch.empty(B, 1, H >> lvl, W >> lvl).uniform_(-9, 2.3, generator=g))
            for lvl in range(4)
        ]
        vec = torch.cat(
            [torch.randn(B, S, 3, generator=g) * 20, (torch.rand(B, S, 3, generator=g) * 2 - 1) * 3.1], -1
        )
    else:
        disps = [torch.rand(B, 1, H >> lvl, W >> lvl, generator=g) + 0.05 for lvl in range(4)]
        vec = torch.randn(B, S, 6, generator=g) * 0.05
    E = torch.randn(B, S, 3, 3, generator=g)
    E_valid = torch.tensor([[True, False], [True, True]])
    masks = [torch.rand(B, S, H >> lvl, W >> lvl, generator=g) for lvl in range(4)]
    return tgt, src, disps, vec, E, E_valid, masks


@pytest.mark.parametrize("name", list(OBJECTIVE_PRESETS))
def test_keys_and_shapes(name):
    cfg = variant_config(name)
    tgt, src, disps, vec, E, E_valid, masks = random_inputs()
    out = objective_of_tensors(
        cfg, tgt, src, disps, pose_vec_to_mat(vec), make_K(), E, E_valid, masks, **flow_kw(cfg, src)
    )
    expected_terms = {f"photometric/{lvl}" for lvl in range(4)} | {f"smoothness/{lvl}" for lvl in range(4)}
    expected_terms |= {"epipolar_weight_mean", "epipolar_weight_max", "epipolar_clip_fraction"}
    expected_terms |= {f"epipolar_{k}_p{q}" for k in ("weight", "residual") for q in (50, 99)}
    expected_terms |= {"epipolar_residual_max"}
    if cfg.weighting == "explainability":
        expected_terms |= {f"explainability/{lvl}" for lvl in range(4)}
    assert set(out.terms) == expected_terms == set(TERM_KEYS(cfg))
    assert all(v.dim() == 0 and not v.requires_grad for v in out.terms.values())
    expected_maps = set(MAP_KEYS) | ({"explainability"} if cfg.weighting == "explainability" else set())
    expected_maps |= {"moving_factor"} if cfg.moving_evidence != "none" else set()
    assert set(out.maps) == expected_maps
    shapes = {
        "warped": 3,
        "photometric_error": 1,
        "epipolar_residual": 1,
        "epipolar_weight": 1,
        "valid": 1,
        "src_pixels": 2,
        "explainability": 1,
        "moving_factor": 1,
    }
    for k, v in out.maps.items():
        assert v.shape == (B, S, shapes[k], H, W), k
        assert not v.requires_grad
    assert out.maps["valid"].dtype == torch.bool
    assert out.total.dim() == 0 and out.total.requires_grad is False  # no input needs grad here
    # The maps are the residual of the five-point E, 0 for pairs without one.
    assert (out.maps["epipolar_residual"][0, 1] == 0).all()
    if cfg.moving_evidence != "none":  # ours-flow: the applied weight includes the moving factor
        assert (out.maps["epipolar_weight"] <= 1.0001 * torch.exp(out.maps["epipolar_residual"])).all()
    elif cfg.weighting != "epipolar":
        assert (out.maps["epipolar_weight"] == 1).all()
        assert out.terms["epipolar_weight_mean"].item() == 1.0
    else:
        assert (out.maps["epipolar_weight"][0, 1] == 1).all()  # E_valid False: weight 1
        assert out.terms["epipolar_weight_max"].item() >= out.terms["epipolar_weight_mean"].item() >= 1.0


def test_total_is_the_documented_sum():
    tgt, src, disps, vec, E, E_valid, masks = random_inputs()
    for name in OBJECTIVE_PRESETS:
        cfg = variant_config(name)
        out = objective_of_tensors(
            cfg, tgt, src, disps, pose_vec_to_mat(vec), make_K(), E, E_valid, masks, **flow_kw(cfg, src)
        )
        want = sum(
            out.terms[f"photometric/{lvl}"]
            + cfg.smooth_weight / cfg.smooth_decay**lvl * out.terms[f"smoothness/{lvl}"]
            for lvl in range(4)
        )
        if cfg.weighting == "explainability":
            want = want + cfg.exp_weight * sum(out.terms[f"explainability/{lvl}"] for lvl in range(4))
        torch.testing.assert_close(out.total, want)


@pytest.mark.parametrize("name", list(OBJECTIVE_PRESETS) + ["sampson"])
@pytest.mark.parametrize("seed", [0, 1])
def test_gradients_finite_for_random_and_extreme_inputs(name, seed):
    cfg = variant_config("ours", residual="sampson") if name == "sampson" else variant_config(name)
    tgt, src, disps, vec, E, E_valid, masks = random_inputs(seed, extreme=True)
    disps = [d.requires_grad_() for d in disps]
    vec.requires_grad_()
    masks = [m.requires_grad_() for m in masks]
    out = objective_of_tensors(
        cfg, tgt, src, disps, pose_vec_to_mat(vec), make_K(), E, E_valid, masks, **flow_kw(cfg, src)
    )
    assert torch.isfinite(out.total)
    assert all(torch.isfinite(v) for v in out.terms.values())
    out.total.backward()
    for t in disps + [vec] + (masks if name == "sfmlearner" else []):
        assert t.grad is not None and torch.isfinite(t.grad).all()
    assert (~out.maps["valid"]).any()  # some warps really did land off the image


def test_clip_fraction_counts_where_the_bound_bites():
    tgt, src, disps, vec, E, E_valid, masks = random_inputs()
    E_valid = torch.ones(B, S, dtype=torch.bool)
    out = objective_of_tensors(
        variant_config("ours", max_residual=1e-4), tgt, src, disps, pose_vec_to_mat(vec), make_K(), E, E_valid
    )
    assert 0.5 < out.terms["epipolar_clip_fraction"].item() <= 1.0
    out = objective_of_tensors(
        variant_config("ours"), tgt, src, disps, pose_vec_to_mat(vec), make_K(), E, E_valid
    )
    assert out.terms["epipolar_clip_fraction"].item() == 0.0  # inside the image the bound never bites


def test_no_usable_e_means_plain_photometric():
    """E_valid all False: 'ours' is exactly 'norm-only' (weight 1 everywhere)."""
    tgt, src, disps, vec, E, _, _ = random_inputs()
    none = torch.zeros(B, S, dtype=torch.bool)
    T = pose_vec_to_mat(vec)
    a = objective_of_tensors(variant_config("ours"), tgt, src, disps, T, make_K(), E, none)
    b = objective_of_tensors(variant_config("norm-only"), tgt, src, disps, T, make_K(), E, none)
    torch.testing.assert_close(a.total, b.total)


def test_predicted_pose_equal_to_five_point_pose_gives_weight_one():
    tgt, src, disps, vec, _, _, _ = random_inputs()
    T = pose_vec_to_mat(vec.double()).float()
    E = essential_from_pose(T.double()).float()
    out = objective_of_tensors(
        variant_config("ours"), tgt, src, disps, T, make_K(), E, torch.ones(B, S, dtype=torch.bool)
    )
    assert out.maps["epipolar_residual"].max().item() < 1e-4
    assert out.terms["epipolar_weight_mean"].item() == pytest.approx(1.0, abs=1e-4)


def test_mask_of_ones_reduces_sfmlearner_to_noexp():
    tgt, src, disps, vec, E, E_valid, _ = random_inputs()
    T = pose_vec_to_mat(vec)
    ones = [torch.ones(B, S, H >> lvl, W >> lvl) for lvl in range(4)]
    a = objective_of_tensors(variant_config("sfmlearner"), tgt, src, disps, T, make_K(), E, E_valid, ones)
    b = objective_of_tensors(variant_config("sfmlearner-noexp"), tgt, src, disps, T, make_K(), E, E_valid)
    torch.testing.assert_close(a.total, b.total)


def test_variant_presets_follow_the_table():
    v = OBJECTIVE_PRESETS
    assert (v["ours"].weighting, v["ours"].smoothness, v["ours"].smooth_weight, v["ours"].normalize_disp) == (
        "epipolar",
        "edge_aware",
        0.2,
        True,
    )
    assert (v["epi-only"].weighting, v["epi-only"].normalize_disp) == ("epipolar", False)
    assert (v["norm-only"].weighting, v["norm-only"].normalize_disp) == ("none", True)
    assert (
        v["sfmlearner-noexp"].weighting,
        v["sfmlearner-noexp"].smoothness,
        v["sfmlearner-noexp"].smooth_weight,
    ) == ("none", "second_order", 0.5)
    assert (v["sfmlearner"].weighting, v["sfmlearner"].exp_weight, v["sfmlearner"].normalize_disp) == (
        "explainability",
        0.2,
        False,
    )
    assert all(c.residual == "algebraic" for c in v.values())
    assert variant_config("ours", residual="sampson").residual == "sampson"
    with pytest.raises(WorkbenchError, match="unknown variant"):
        variant_config("monodepth2")
    with pytest.raises(WorkbenchError, match="unknown objective option"):
        variant_config("ours", ssim=True)
    with pytest.raises(ValueError, match="weighting"):
        ObjectiveConfig(weighting="mask")
    with pytest.raises(dataclasses.FrozenInstanceError):
        v["ours"].smooth_weight = 1.0  # type: ignore[misc]


def test_bad_inputs():
    tgt, src, disps, vec, E, E_valid, masks = random_inputs()
    T, K = pose_vec_to_mat(vec), make_K()
    with pytest.raises(ValueError, match="exp_masks"):
        objective_of_tensors(variant_config("sfmlearner"), tgt, src, disps, T, K, E, E_valid)
    with pytest.raises(ValueError, match="disps"):
        objective_of_tensors(variant_config("ours"), tgt, src, disps[:3], T, K, E, E_valid)
    with pytest.raises(ValueError, match="E_ts"):
        objective_of_tensors(variant_config("ours"), tgt, src, disps, T, K, E[:, :1], E_valid)
    with pytest.raises(ValueError, match="disps\\[1\\]"):
        objective_of_tensors(variant_config("ours"), tgt, src, [disps[0]] * 4, T, K, E, E_valid)


# ---------------------------------------------------------------------------------------------
# Direction: a static scene built by warping, so that GT depth and pose reconstruct the target
# exactly. (tests/test_objective_synth.py does the same on the synthetic driving world.)
# ---------------------------------------------------------------------------------------------


def static_scene(seed=0):
    g = torch.Generator().manual_seed(seed)
    K = make_K(1, f=60.0)
    # Smooth texture: upsampled noise. Source views of it; the target rebuilt from source 0.
    tex = F.interpolate(
        torch.rand(1, 3, H // 4, W // 4, generator=g) * 2 - 1,
        size=(H, W),
        mode="bilinear",
        align_corners=False,
    )
    v = torch.arange(H, dtype=torch.float32).reshape(1, 1, H, 1)
    depth = (4.0 + 8.0 * (1 - v / H)).expand(1, 1, H, W).clone()  # a slanted plane, far at the top
    depth = depth + torch.sin(torch.arange(W) / 7.0).reshape(1, 1, 1, W)
    poses = torch.tensor([[[0.0, 0.0, -0.3, 0.0, -0.01, 0.0], [0.0, 0.0, 0.3, 0.0, 0.01, 0.0]]])
    T = pose_vec_to_mat(poses)  # (1, 2, 4, 4) T_src_tgt
    # Source 1 is the texture; the target is source 1 warped; source 0 is the target seen from T0.
    tgt = inverse_warp(tex, depth, T[:, 1], K).warped
    src0 = tex.clone()
    warp0 = inverse_warp(src0, depth, T[:, 0], K)
    # Make source 0 agree with the target where it is seen: paint the target's colours there.
    u, vv = warp0.pixels[0, 0].round().long(), warp0.pixels[0, 1].round().long()
    ok = warp0.valid[0, 0] & (u >= 0) & (u < W) & (vv >= 0) & (vv < H)
    src0[0][:, vv[ok], u[ok]] = tgt[0][:, ok]
    src = torch.stack([src0, tex], 1)
    E = essential_from_pose(T.double()).float()
    return tgt, src, depth, T, K, E


def gt_objective(name, depth, tgt, src, T, K, E, gt_depth=None):
    """The objective of `name` with disparity 1 / depth and the ground-truth pose T. Variants with
    unit-mean disparity get the ground-truth pose in the normalised scale of gt_depth."""
    cfg = variant_config(name)
    disp = 1.0 / depth
    if cfg.normalize_disp:  # what the DispNet does; the GT pose is scaled to match the GT depth
        disp = disp / disp.mean(dim=(1, 2, 3), keepdim=True)
        m = (1.0 / (depth if gt_depth is None else gt_depth)).mean(dim=(1, 2, 3), keepdim=True)
        T = T.clone()
        T[..., :3, 3] = T[..., :3, 3] * m.reshape(-1, 1, 1)
    masks = [torch.full((1, S, H >> lvl, W >> lvl), 0.9) for lvl in range(4)]
    return objective_of_tensors(
        cfg,
        tgt,
        src,
        disp_pyramid(disp),
        T,
        K,
        E,
        torch.ones(1, S, dtype=torch.bool),
        masks,
        **flow_kw(cfg, src),
    )


@pytest.mark.parametrize("name", list(OBJECTIVE_PRESETS))
def test_ground_truth_beats_perturbed_depth(name):
    tgt, src, depth, T, K, E = static_scene()
    g = torch.Generator().manual_seed(3)
    base = gt_objective(name, depth, tgt, src, T, K, E)
    noise = torch.exp(0.3 * torch.randn(depth.shape, generator=g))
    bump = torch.ones_like(depth)
    bump[..., 8:24, 30:60] = 0.6  # a region brought closer
    perturbed_depths = [depth * noise, depth * bump, torch.full_like(depth, depth.mean().item())]
    if not variant_config(name).normalize_disp:  # a global scale is invisible after normalisation
        perturbed_depths.append(depth * 1.5)
    for perturbed in perturbed_depths:
        worse = gt_objective(name, perturbed, tgt, src, T, K, E, gt_depth=depth)
        assert base.total.item() < worse.total.item(), (name, base.total.item(), worse.total.item())
    # summed over the sources (eq. 3): under 0.05 per source
    assert base.terms["photometric/0"].item() < 0.05 * src.shape[1]


def test_objective_wrapper():
    tgt, src, disps, vec, E, E_valid, masks = random_inputs()
    cfg = variant_config("ours")
    a = Objective(cfg)(tgt, src, disps, pose_vec_to_mat(vec), make_K(), E, E_valid)
    b = objective_of_tensors(cfg, tgt, src, disps, pose_vec_to_mat(vec), make_K(), E, E_valid)
    torch.testing.assert_close(a.total, b.total)


def test_gradcheck_float64():
    """Analytic gradients of the whole objective (two scales, tiny images) match finite differences."""
    g = torch.Generator().manual_seed(5)
    b, s, h, w = 1, 2, 4, 8
    tgt = torch.rand(b, 3, h, w, generator=g, dtype=torch.float64) * 2 - 1
    src = torch.rand(b, s, 3, h, w, generator=g, dtype=torch.float64) * 2 - 1
    K = torch.tensor([[[6.0, 0.0, 3.5], [0.0, 6.0, 1.5], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    E = essential_from_pose(pose_vec_to_mat(torch.randn(b, s, 6, generator=g, dtype=torch.float64) * 0.1))
    E_valid = torch.ones(b, s, dtype=torch.bool)
    disp0 = (torch.rand(b, 1, h, w, generator=g, dtype=torch.float64) + 0.5).requires_grad_()
    vec = (torch.randn(b, s, 6, generator=g, dtype=torch.float64) * 0.02).requires_grad_()
    for name in ("ours", "sfmlearner-noexp"):
        cfg = variant_config(name, num_scales=2)

        def f(d0, v, cfg=cfg):
            disps = [d0, F.interpolate(d0, scale_factor=0.5, mode="area")]
            return objective_of_tensors(cfg, tgt, src, disps, pose_vec_to_mat(v), K, E, E_valid).total

        assert torch.autograd.gradcheck(f, (disp0, vec), eps=1e-6, atol=1e-4)


def test_coarse_intrinsics_scaled_changes_only_the_coarse_scales():
    # The ground truth fits the area-downsampled images under their own K ('half_pixel') better
    # than under SfmLearner-Pytorch's K (principal point divided too); scale 0 is the same K.
    tgt, src, depth, T, K, E = static_scene()
    masks = [torch.full((1, S, H >> lvl, W >> lvl), 0.9) for lvl in range(4)]
    out = {}
    for mode in ("half_pixel", "scaled"):
        cfg = dataclasses.replace(variant_config("sfmlearner-noexp"), coarse_intrinsics=mode)
        out[mode] = objective_of_tensors(
            cfg, tgt, src, disp_pyramid(1.0 / depth), T, K, E, torch.ones(1, S, dtype=torch.bool), masks
        ).terms
    torch.testing.assert_close(out["scaled"]["photometric/0"], out["half_pixel"]["photometric/0"])
    for lvl in (2, 3):
        assert out["half_pixel"][f"photometric/{lvl}"] < out["scaled"][f"photometric/{lvl}"], lvl


def test_coarse_intrinsics_rejects_an_unknown_mode():
    with pytest.raises(ValueError, match="coarse_intrinsics"):
        ObjectiveConfig(coarse_intrinsics="corner")
