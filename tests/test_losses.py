"""The loss terms one by one: photometric, epipolar residual and weight, smoothness, explainability."""

from __future__ import annotations

import math

import pytest
import torch

from losses.epipolar import (
    DEFAULT_MAX_RESIDUAL,
    algebraic_residual,
    epipolar_residual,
    epipolar_weight,
    sampson_residual,
)
from losses.explainability import explainability_regularizer
from losses.photometric import masked_mean, photometric_error, weighted_photometric_loss
from losses.smoothness import edge_aware_smoothness, second_order_smoothness
from workbench.geometry import (
    essential_from_pose,
    inverse_warp,
    pixel_grid,
    pose_vec_to_mat,
    to_normalized,
)

DT = torch.float64


def K_for(N, H, W, f=40.0):
    K = torch.tensor([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]], dtype=DT)
    return K.expand(N, 3, 3).clone()


def warped_coords(depth, T, K):
    """Normalised target and warped source coordinates of every pixel: (N, 3, H, W) each."""
    N, _, H, W = depth.shape
    grid = pixel_grid(H, W, DT)
    warp = inverse_warp(torch.zeros(N, 1, H, W, dtype=DT), depth, T, K, grid)
    return to_normalized(warp.pixels, K), to_normalized(grid[:2].expand(N, 2, H, W), K), warp


class TestPhotometric:
    def test_zero_for_identical_and_channel_mean(self):
        a = torch.rand(2, 3, 4, 5)
        assert photometric_error(a, a).abs().max() == 0
        b = a.clone()
        b[:, 0] += 0.3
        torch.testing.assert_close(photometric_error(a, b), torch.full((2, 1, 4, 5), 0.1))

    def test_masked_mean_excludes_invalid_even_if_not_finite(self):
        x = torch.tensor([1.0, 3.0, float("inf"), float("nan")]).reshape(1, 1, 2, 2).requires_grad_()
        mask = torch.tensor([True, True, False, False]).reshape(1, 1, 2, 2)
        m = masked_mean(x, mask)
        assert m.item() == 2.0
        m.backward()
        assert torch.isfinite(x.grad).all()
        assert masked_mean(x, torch.zeros_like(mask)).item() == 0.0

    def test_weight_multiplies(self):
        err = torch.ones(1, 1, 2, 2)
        w = torch.tensor([1.0, 2.0, 3.0, 4.0]).reshape(1, 1, 2, 2)
        valid = torch.tensor([True, True, True, False]).reshape(1, 1, 2, 2)
        assert weighted_photometric_loss(err, w, valid).item() == pytest.approx(2.0)
        assert weighted_photometric_loss(err, None, valid).item() == pytest.approx(1.0)

    def test_shape_mismatch(self):
        with pytest.raises(ValueError, match="warped"):
            photometric_error(torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 5))


class TestEpipolarResidual:
    @pytest.mark.parametrize("seed", [0, 1, 2])
    def test_zero_for_any_depth_when_pose_is_the_five_point_pose(self, seed):
        """Eq. 2 moves p_t along the predicted pose's epipolar line whatever the depth, so with
        E = [t]x R of that same pose the residual vanishes: the weight is exactly 1."""
        g = torch.Generator().manual_seed(seed)
        N, H, W = 3, 12, 20
        depth = 0.5 + 20 * torch.rand(N, 1, H, W, generator=g, dtype=DT)  # any depth
        vec = torch.cat(
            [torch.randn(N, 3, generator=g, dtype=DT) * 0.3, torch.randn(N, 3, generator=g, dtype=DT) * 0.05],
            1,
        )
        T = pose_vec_to_mat(vec)
        p_s, p_t, _ = warped_coords(depth, T, K_for(N, H, W))
        E = essential_from_pose(T)
        for kind in ("algebraic", "sampson"):
            r = epipolar_residual(p_s, p_t, E, kind)
            assert r.shape == (N, 1, H, W)
            assert r.max().item() < 1e-10

    def test_grows_as_the_pose_departs(self):
        N, H, W = 1, 16, 24
        depth = 2 + 10 * torch.rand(N, 1, H, W, dtype=DT)
        vec = torch.tensor([[0.05, 0.0, 0.8, 0.0, 0.02, 0.0]], dtype=DT)
        E = essential_from_pose(pose_vec_to_mat(vec))  # the five-point pose
        means = []
        for d in [0.0, 0.005, 0.01, 0.02, 0.04, 0.08]:
            off = vec + torch.tensor([[0.0, 0.0, 0.0, d, 0.0, d / 2]], dtype=DT)  # rotation departs
            p_s, p_t, _ = warped_coords(depth, pose_vec_to_mat(off), K_for(N, H, W))
            means.append(algebraic_residual(p_s, p_t, E).mean().item())
        assert means[0] < 1e-10
        assert all(b > a for a, b in zip(means, means[1:], strict=False)), means

    def test_scaling_of_e(self):
        p_s, p_t = torch.randn(2, 3, 4, 5, dtype=DT), torch.randn(2, 3, 4, 5, dtype=DT)
        E = torch.randn(2, 3, 3, dtype=DT)
        torch.testing.assert_close(algebraic_residual(p_s, p_t, 3 * E), 3 * algebraic_residual(p_s, p_t, E))
        torch.testing.assert_close(sampson_residual(p_s, p_t, 3 * E), sampson_residual(p_s, p_t, E))

    def test_sampson_is_the_point_line_distance_when_only_the_source_is_off(self):
        """For a source point off the line by delta (normalised units) and a target exactly on its
        line, Sampson <= point-line distance, and close to it for a small displacement."""
        T = pose_vec_to_mat(torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]], dtype=DT))  # sideways
        E = essential_from_pose(T)
        p_t = torch.tensor([0.1, 0.2, 1.0], dtype=DT).reshape(1, 3, 1, 1)
        p_s = torch.tensor([0.3, 0.2 + 0.01, 1.0], dtype=DT).reshape(1, 3, 1, 1)  # lines are horizontal
        d = sampson_residual(p_s, p_t, E).item()
        assert 0.5 * 0.01 < d <= 0.01 + 1e-12

    def test_far_off_the_image_stays_finite(self):
        p_s = torch.tensor([1e30, -1e30, 1.0]).reshape(1, 3, 1, 1).repeat(1, 1, 2, 2)
        p_t = torch.randn(1, 3, 2, 2)
        E = torch.randn(1, 3, 3)
        for kind in ("algebraic", "sampson"):
            assert torch.isfinite(epipolar_residual(p_s, p_t, E, kind)).all()
        with pytest.raises(ValueError, match="residual"):
            epipolar_residual(p_s, p_t, E, "geometric")

    def test_gradcheck(self):
        p_s = torch.randn(1, 3, 2, 3, dtype=DT, requires_grad=True)
        p_t = torch.randn(1, 3, 2, 3, dtype=DT)
        E = torch.randn(1, 3, 3, dtype=DT)
        assert torch.autograd.gradcheck(lambda x: algebraic_residual(x, p_t, E), (p_s,))
        assert torch.autograd.gradcheck(lambda x: sampson_residual(x, p_t, E), (p_s,))


class TestEpipolarWeight:
    def test_exp_bound_and_invalid_pairs(self):
        r = torch.tensor([0.0, 1.0, 4.0, 50.0, 1e30]).reshape(1, 1, 1, 5).repeat(2, 1, 1, 1)
        valid = torch.tensor([True, False])
        w, clipped = epipolar_weight(r, valid)
        torch.testing.assert_close(w[0, 0, 0, :3], torch.exp(r[0, 0, 0, :3]))
        assert w[0, 0, 0, 3].item() == pytest.approx(math.exp(DEFAULT_MAX_RESIDUAL))
        assert torch.isfinite(w).all() and w.max().item() <= math.exp(DEFAULT_MAX_RESIDUAL) * (1 + 1e-6)
        assert clipped[0].flatten().tolist() == [False, False, False, True, True]
        assert (w[1] == 1).all() and not clipped[1].any()  # no usable E: weight 1, nothing clipped

    def test_gradient_is_zero_above_the_bound(self):
        r = torch.tensor([1.0, 9.0]).reshape(1, 1, 1, 2).requires_grad_()
        w, _ = epipolar_weight(r, torch.tensor([True]), max_residual=5.0)
        w.sum().backward()
        assert r.grad[0, 0, 0, 0].item() == pytest.approx(math.e)
        assert r.grad[0, 0, 0, 1].item() == 0.0


class TestSmoothness:
    def test_constant_is_smooth(self):
        d = torch.full((2, 1, 8, 8), 0.7)
        img = torch.rand(2, 3, 8, 8)
        assert edge_aware_smoothness(d, img).item() == 0.0
        assert second_order_smoothness(d).item() == 0.0

    def test_ramp_first_vs_second_order(self):
        x = torch.arange(8.0).reshape(1, 1, 1, 8).expand(1, 1, 8, 8)
        img = torch.zeros(1, 3, 8, 8)
        assert edge_aware_smoothness(0.1 * x, img).item() == pytest.approx(0.1 * 1.0 * 7 / 7, rel=1e-5)
        assert second_order_smoothness(0.1 * x).item() == pytest.approx(0.0, abs=1e-6)

    def test_image_edges_discount_disparity_edges(self):
        d = torch.zeros(1, 1, 8, 8)
        d[..., 4:] = 1.0
        flat = torch.zeros(1, 3, 8, 8)
        edge = torch.zeros(1, 3, 8, 8)
        edge[..., 4:] = 2.0  # an image edge in the same place (images in [-1, 1])
        assert edge_aware_smoothness(d, edge).item() < 0.2 * edge_aware_smoothness(d, flat).item()

    def test_gradcheck(self):
        d = (torch.rand(1, 1, 5, 6, dtype=DT) + 0.1).requires_grad_()
        img = torch.rand(1, 3, 5, 6, dtype=DT)
        assert torch.autograd.gradcheck(lambda x: edge_aware_smoothness(x, img), (d,))
        assert torch.autograd.gradcheck(second_order_smoothness, (d,))


class TestExplainability:
    def test_cross_entropy_against_one(self):
        assert explainability_regularizer(torch.ones(2, 2, 4, 4)).item() == pytest.approx(0.0)
        assert explainability_regularizer(torch.full((2, 2, 4, 4), 0.5)).item() == pytest.approx(math.log(2))
        m = torch.zeros(1, 1, 2, 2, requires_grad=True)
        reg = explainability_regularizer(m)
        reg.backward()
        assert torch.isfinite(reg) and torch.isfinite(m.grad).all()


def test_smoothness_of_maps_too_small_for_second_derivatives_is_finite():
    d = torch.rand(1, 1, 2, 4, requires_grad=True)
    loss = second_order_smoothness(d) + edge_aware_smoothness(d[..., :1, :], torch.rand(1, 3, 1, 4))
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(d.grad).all()
