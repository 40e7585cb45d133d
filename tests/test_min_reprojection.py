"""monodepth2's per-pixel minimum reprojection (``source_reduction="min"``): the reduction itself
by hand, the objective against a direct per-pixel computation, where its gradient goes, its
combination with every weighting and the auto-mask, the config's refusal and `sfmwb train`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from losses import ObjectiveConfig, objective_of_tensors
from losses.automask import auto_mask_margin
from losses.photometric import min_over_valid_sources
from workbench.cli import main
from workbench.geometry import essential_from_pose, inverse_warp, pose_vec_to_mat
from workbench.training.config import TrainConfig

B, S, H, W = 2, 2, 16, 48
F_PX = 30.0


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _K(b=B):
    K = torch.tensor([[F_PX, 0.0, (W - 1) / 2], [0.0, F_PX, (H - 1) / 2], [0.0, 0.0, 1.0]])
    return K.expand(b, 3, 3).clone()


def _cfg(**kw) -> ObjectiveConfig:
    return ObjectiveConfig(**{"weighting": "none", "normalize_disp": False, **kw})


def _run(cfg, tgt, src, disps, T, E=None, E_valid=None, masks=None, flow_residual=None):
    b, s = src.shape[:2]
    E = torch.zeros(b, s, 3, 3) if E is None else E
    E_valid = torch.zeros(b, s, dtype=torch.bool) if E_valid is None else E_valid
    return objective_of_tensors(
        cfg, tgt, src, disps, T, _K(b), E, E_valid, masks, flow_residual=flow_residual
    )


def _pyramid(disp0, n):
    return [torch.nn.functional.interpolate(disp0, scale_factor=0.5**lvl, mode="area") for lvl in range(n)]


def _identity(b=B, s=S):
    return torch.eye(4).expand(b, s, 4, 4).clone()


class TestMinOverValidSources:
    def test_hand_values_with_one_and_no_valid_source(self):
        # 1 x 4 pixels, 2 sources: both valid, both valid (tie-free), only source 1, none
        x = torch.tensor([[3.0, 1.0, 7.0, 5.0], [2.0, 4.0, 9.0, 6.0]]).reshape(1, 2, 1, 1, 4)
        valid = torch.tensor([[True, True, False, False], [True, True, True, False]]).reshape(1, 2, 1, 1, 4)
        best, any_valid = min_over_valid_sources(x, valid)
        assert best.flatten().tolist() == [2.0, 1.0, 9.0, 0.0]
        assert any_valid.flatten().tolist() == [True, True, True, False]

    def test_gradient_reaches_only_the_selected_source(self):
        x = torch.tensor([[3.0, 1.0, 7.0, 5.0], [2.0, 4.0, 9.0, 6.0]]).reshape(1, 2, 1, 1, 4)
        x.requires_grad_(True)
        valid = torch.tensor([[True, True, False, False], [True, True, True, False]]).reshape(1, 2, 1, 1, 4)
        best, _ = min_over_valid_sources(x, valid)
        best.sum().backward()
        assert x.grad.reshape(2, 4).tolist() == [[0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 1.0, 0.0]]

    def test_refuses_a_mask_of_another_shape(self):
        with pytest.raises(ValueError, match="valid"):
            min_over_valid_sources(torch.zeros(1, 2, 1, 3, 3), torch.ones(1, 2, 1, 3, 4, dtype=torch.bool))


def test_a_copy_of_the_target_under_identity_pose_makes_the_min_term_zero():
    g = torch.Generator().manual_seed(0)
    tgt = torch.rand(B, 3, H, W, generator=g) * 2 - 1
    noise = torch.rand(B, 3, H, W, generator=g) * 2 - 1
    src = torch.stack([tgt, noise], 1)  # source 0: the target itself; source 1: noise
    disps = _pyramid(torch.rand(B, 1, H, W, generator=g) + 0.3, 4)
    out_min = _run(_cfg(source_reduction="min"), tgt, src, disps, _identity())
    out_sum = _run(_cfg(source_reduction="sum"), tgt, src, disps, _identity())
    assert bool(out_min.maps["valid"].all())
    assert float(out_min.terms["photometric/0"]) < 1e-5
    assert all(float(out_min.terms[f"photometric/{lvl}"]) < 1e-5 for lvl in range(4))
    # the sum carries the noise source's whole error (about 2/3 for two uniform images in [-1, 1])
    assert float(out_sum.terms["photometric/0"]) > 0.3
    # the smoothness does not depend on the reduction
    assert torch.equal(out_min.terms["smoothness/0"], out_sum.terms["smoothness/0"])


def _sideways(shifts_px, b=B):
    """Poses moving each source sideways so that, at depth 1, source s sees the target's pixel u
    at u + shifts_px[s]: pixels near the right border leave one source, or both."""
    vec = torch.zeros(b, len(shifts_px), 6)
    vec[..., 0] = torch.tensor(shifts_px) / F_PX
    return pose_vec_to_mat(vec)


@pytest.mark.parametrize("photometric_mean", ["valid", "all"])
def test_min_against_a_direct_per_pixel_computation(photometric_mean):
    g = torch.Generator().manual_seed(1)
    tgt = torch.rand(B, 3, H, W, generator=g) * 2 - 1
    src = torch.rand(B, S, 3, H, W, generator=g) * 2 - 1
    disp = torch.ones(B, 1, H, W)  # depth 1: a shift of exactly shifts_px
    T = _sideways([10.0, 30.0])
    masks = [torch.rand(B, S, H, W, generator=g) * 0.8 + 0.1]  # explainability weights the errors
    cfg = _cfg(
        weighting="explainability", num_scales=1, source_reduction="min", photometric_mean=photometric_mean
    )
    out = _run(cfg, tgt, src, [disp], T, masks=masks)

    # the reference: every warp on its own, then per pixel the minimum over the valid sources
    tgt_np = tgt.numpy()
    per_src_err, per_src_valid = [], []
    for s in range(S):
        warp = inverse_warp(src[:, s], 1.0 / disp, T[:, s], _K())
        err = np.abs(tgt_np - warp.warped.numpy()).mean(1)  # (B, H, W)
        per_src_err.append(masks[0][:, s].numpy() * err)
        per_src_valid.append(warp.valid[:, 0].numpy())
    err, valid = np.stack(per_src_err, 1), np.stack(per_src_valid, 1)  # (B, S, H, W)
    n_valid = valid.sum(1)
    assert (n_valid == 1).any() and (n_valid == 0).any() and (n_valid == 2).any()
    per_pixel = np.where(valid, err, np.inf).min(1)  # (B, H, W)
    some = n_valid > 0
    total = per_pixel[some].sum()
    want = total / some.sum() if photometric_mean == "valid" else total / some.size
    assert float(out.terms["photometric/0"]) == pytest.approx(want, rel=1e-5)
    # where only source 0 sees the pixel, its error is the one taken, whatever source 1's is
    only0 = valid[:, 0] & ~valid[:, 1]
    assert only0.any() and np.allclose(per_pixel[only0], err[:, 0][only0])
    np.testing.assert_array_equal(out.maps["valid"][:, :, 0].numpy(), valid)


def _two_region_sources(seed=2):
    """A target and two sources, each a copy of it plus a constant: source 0 is close (+0.1) on
    the left half and far (+0.5) on the right, source 1 the other way round."""
    g = torch.Generator().manual_seed(seed)
    tgt = torch.rand(1, 3, H, W, generator=g) * 2 - 1
    left = torch.zeros(1, 1, H, W)
    left[..., : W // 2] = 1.0
    src0 = tgt + 0.1 * left + 0.5 * (1 - left)
    src1 = tgt + 0.5 * left + 0.1 * (1 - left)
    return tgt, torch.stack([src0, src1], 1), left[0, 0].bool()


def test_gradient_reaches_only_the_source_selected_at_each_pixel():
    tgt, src, left = _two_region_sources()
    disp = torch.full((1, 1, H, W), 0.5)
    grads = {}
    for reduction in ("min", "sum"):
        src_g = src.clone().requires_grad_(True)
        out = _run(_cfg(num_scales=1, source_reduction=reduction), tgt, src_g, [disp], _identity(1))
        out.total.backward()
        grads[reduction] = src_g.grad.abs().sum(2)[0]  # (S, H, W)
    # away from the border between the halves (bilinear round-off may touch a neighbour)
    inner_left, inner_right = torch.zeros(H, W, dtype=torch.bool), torch.zeros(H, W, dtype=torch.bool)
    inner_left[:, : W // 2 - 2] = True
    inner_right[:, W // 2 + 2 :] = True
    g = grads["min"]
    assert bool((g[0][inner_left] > 0).all()) and bool((g[1][inner_left] == 0).all())
    assert bool((g[1][inner_right] > 0).all()) and bool((g[0][inner_right] == 0).all())
    # the sum sends gradient to both sources everywhere
    assert bool((grads["sum"][:, inner_left | inner_right] > 0).all())
    assert left[:, : W // 2].all()  # the regions are what the assertions above assume


def _static_region_inputs(seed=3):
    """Sources equal to the target in a static block (a camera-fixed object: the unwarped source
    explains it, so the auto-mask leaves it out) and noise elsewhere, under a small sideways pose."""
    g = torch.Generator().manual_seed(seed)
    tgt = torch.rand(B, 3, H, W, generator=g) * 2 - 1
    src = torch.rand(B, S, 3, H, W, generator=g) * 2 - 1
    block = torch.zeros(H, W, dtype=torch.bool)
    block[4:12, 8:24] = True
    src[:, :, :, block] = tgt[:, None][:, :, :, block].expand(B, S, 3, -1)
    vec = torch.zeros(B, S, 6)
    vec[..., 0] = torch.tensor([2.5, -1.5]) / F_PX  # depth ~1: about 2.5 and 1.5 px
    vec[..., 3:] = torch.randn(B, S, 3, generator=g) * 0.002
    T = pose_vec_to_mat(vec)
    E = essential_from_pose(pose_vec_to_mat(vec + 0.01 * torch.randn(B, S, 6, generator=g)))
    masks = [torch.rand(B, S, H, W, generator=g) * 0.8 + 0.1]
    disp = torch.rand(B, 1, H, W, generator=g) * 0.4 + 0.8
    return tgt, src, disp, T, E, masks, block


@pytest.mark.parametrize("weighting", ["none", "epipolar", "explainability"])
def test_auto_mask_with_min_masked_pixels_take_no_gradient(weighting):
    tgt, src, disp, T, E, masks, block = _static_region_inputs()
    cfg = _cfg(
        weighting=weighting,
        num_scales=1,
        source_reduction="min",
        moving_evidence="automask",
        smooth_weight=0.0,
    )
    disp_g = disp.clone().requires_grad_(True)
    out = _run(cfg, tgt, src, [disp_g], T, E=E, E_valid=torch.ones(B, S, dtype=torch.bool), masks=masks)
    out.total.backward()
    with torch.no_grad():
        margin = auto_mask_margin(tgt, src, out.maps["warped"], out.maps["valid"])  # (B, 1, H, W)
    masked = margin >= 0
    factor = out.maps["moving_factor"]  # (B, S, 1, H, W), the same for every source
    assert torch.equal(factor[:, 0] == 0, masked) and torch.equal(factor[:, 1] == 0, masked)
    assert bool(masked[:, 0][:, block].all())  # the static block is left out
    assert bool((~masked).any())
    grad = disp_g.grad
    assert bool(torch.isfinite(grad).all())
    # depth at a pixel moves only that pixel's warp (one scale, no smoothness): a masked pixel's
    # error is multiplied by 0, so its depth gets no gradient; pixels kept do
    assert bool((grad[masked] == 0).all())
    assert bool((grad[~masked & out.maps["valid"].any(1)] != 0).any())
    if weighting == "none":  # and the term is the min of the kept errors over the valid sources
        err = out.maps["photometric_error"] * factor
        valid = out.maps["valid"]
        per_pixel = torch.where(valid, err, torch.full_like(err, float("inf"))).min(1).values
        some = valid.any(1)
        want = per_pixel[some].sum() / some.sum()
        assert float(out.terms["photometric/0"]) == pytest.approx(float(want), rel=1e-6)


@pytest.mark.parametrize("weighting", ["none", "epipolar", "explainability"])
@pytest.mark.parametrize("moving", ["none", "flow", "automask", "flow+automask"])
def test_min_with_every_weighting_and_moving_evidence_is_below_the_mean_and_the_sum(weighting, moving):
    tgt, src, disp, T, E, masks, _ = _static_region_inputs(seed=4)
    disps = _pyramid(disp, 2)
    masks = _pyramid(masks[0], 2)
    E_valid = torch.tensor([[True, False], [True, True]])
    g = torch.Generator().manual_seed(5)
    flow = torch.rand(B, S, 1, H, W, generator=g) * 3.0
    terms = {}
    for reduction in ("min", "mean", "sum"):
        cfg = _cfg(
            weighting=weighting,
            num_scales=2,
            moving_evidence=moving,
            source_reduction=reduction,
            photometric_mean="all",
        )
        disps_g = [d.clone().requires_grad_(True) for d in disps]
        out = _run(cfg, tgt, src, disps_g, T, E=E, E_valid=E_valid, masks=masks, flow_residual=flow)
        out.total.backward()
        assert bool(torch.isfinite(out.total)) and all(bool(torch.isfinite(d.grad).all()) for d in disps_g)
        terms[reduction] = [float(out.terms[f"photometric/{lvl}"]) for lvl in range(2)]
    # over all pixels, the mean of per-pixel minima is at most the mean over sources (a sum / S)
    for lvl in range(2):
        assert 0 < terms["min"][lvl] < terms["mean"][lvl] < terms["sum"][lvl]


def test_the_config_refuses_an_unknown_reduction():
    with pytest.raises(
        ValueError, match=r"source_reduction must be one of \('sum', 'mean', 'min'\), got 'max'"
    ):
        ObjectiveConfig(source_reduction="max")
    assert ObjectiveConfig(source_reduction="min").as_dict()["source_reduction"] == "min"


def test_train_refuses_an_unknown_reduction_before_writing(make_synth, tmp_path, tiny_train_argv, capsys):
    data = make_synth(tmp_path / "data", scenes=2, frames=6, height=32, width=96, val_scenes=1)
    out = tmp_path / "run"
    argv = tiny_train_argv(data, out, "--steps", "2", "--variant", "norm-only")
    assert main([*argv, "--objective", "source_reduction=max"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "source_reduction" in err[0] and "'max'" in err[0] and "'min'" in err[0]
    assert not out.exists()  # refused while reading the options: no run folder


def test_train_with_min_reprojection_records_it(make_synth, tmp_path, tiny_train_argv):
    data = make_synth(tmp_path / "data", scenes=2, frames=6, height=32, width=96, val_scenes=1)
    out = tmp_path / "run"
    argv = tiny_train_argv(data, out, "--steps", "2", "--val-every", "2", "--variant", "norm-only")
    argv += ["--objective", "source_reduction=min", "--objective", "moving_evidence=automask"]
    assert main(argv) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["objective_config"]["source_reduction"] == "min"
    assert saved["objective_config"]["moving_evidence"] == "automask"
    assert TrainConfig.from_dict(saved).objective_config.source_reduction == "min"  # loads back
    assert (out / "last.pt").is_file()
    steps = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    losses = [r["loss"] for r in steps if r.get("event") == "step"]
    assert len(losses) == 2 and all(np.isfinite(losses))
