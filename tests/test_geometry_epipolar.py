"""The one Sampson error (workbench.geometry and its numpy twin) by its properties and against each
other, the one clipping of image lines (geometry_np.clip_lines_to_image) and the app's drawing
of a line through it, and the compute kernels that use them (fivepoint_kernels, flow_kernels)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from workbench import geometry as g
from workbench import geometry_np as gn
from workbench.app.images import draw_line
from workbench.fivepoint_kernels import refine_pose
from workbench.flow_kernels import DIS_PRESETS, FlowConfig, flow_epipolar_residual

H, W = 32, 96
K = np.array([[60.0, 0.0, 47.5], [0.0, 60.0, 15.5], [0.0, 0.0, 1.0]])


def scene(n: int = 50, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Random static points seen by two cameras -> (E (3, 3), T_src_tgt (4, 4), x_tgt, x_src (n, 3))
    homogeneous normalised coordinates."""
    rng = np.random.default_rng(seed)
    T = gn.pose_vec_to_mat(np.r_[rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.1, 0.1, 3)])
    X_t = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(4, 10, n)]
    X_s = gn.transform_points(T, X_t)
    return gn.essential_from_pose(T), T, X_t / X_t[:, 2:], X_s / X_s[:, 2:]


class TestSampsonError:
    def test_zero_on_true_correspondences(self):
        E, _, x_t, x_s = scene()
        assert np.abs(gn.sampson_error(E, x_s, x_t)).max() < 1e-12

    @pytest.mark.parametrize("B", [1, 3])
    def test_torch_twin_agrees(self, B):
        rng = np.random.default_rng(B)
        M = rng.normal(size=(B, 3, 3))
        xs, xt = rng.normal(size=(B, 40, 3)), rng.normal(size=(B, 40, 3))
        want = gn.sampson_error(M, xs, xt)  # (B, 40), points row-major
        got = g.sampson_error(torch.from_numpy(M), torch.from_numpy(xs).mT, torch.from_numpy(xt).mT)
        assert got.shape == (B, 40)
        np.testing.assert_allclose(got.numpy(), want, rtol=1e-9, atol=1e-12)

    def test_signed_scale_free_and_symmetric(self):
        E, _, x_t, x_s = scene(seed=1)
        x_s = x_s + np.random.default_rng(2).normal(0, 0.01, x_s.shape) * [1, 1, 0]
        r = gn.sampson_error(E, x_s, x_t)
        assert (r > 0).any() and (r < 0).any()  # signed: the side of the line
        np.testing.assert_allclose(gn.sampson_error(-3.0 * E, x_s, x_t), -r, rtol=1e-12)
        np.testing.assert_allclose(gn.sampson_error(E.T, x_t, x_s), r, rtol=1e-12)  # roles swapped

    def test_pixels_under_F_are_f_times_normalised(self):
        """With fx = fy = f and one K for both views the pixel distance is f times the normalised one."""
        E, _, x_t, x_s = scene(seed=3)
        x_s = x_s + np.random.default_rng(4).normal(0, 0.01, x_s.shape) * [1, 1, 0]
        F = gn.fundamental_from_essential(E, K)
        px = gn.sampson_error(F, x_s @ K.T, x_t @ K.T)
        np.testing.assert_allclose(px, K[0, 0] * gn.sampson_error(E, x_s, x_t), rtol=1e-9)
        F_t = g.fundamental_from_essential(torch.from_numpy(E)[None], torch.from_numpy(K)[None])
        np.testing.assert_allclose(F_t[0].numpy(), F, rtol=1e-12)

    def test_zero_matrix_gives_zero_not_nan(self):
        x = np.random.default_rng(5).normal(size=(10, 3))
        assert np.all(gn.sampson_error(np.zeros((3, 3)), x, x) == 0)
        xt = torch.from_numpy(x).mT[None]
        M = torch.zeros(1, 3, 3, dtype=torch.float64, requires_grad=True)
        r = g.sampson_error(M, xt, xt)
        r.abs().sum().backward()
        assert torch.all(r == 0) and torch.isfinite(M.grad).all()

    def test_gradcheck(self):
        rng = np.random.default_rng(6)
        M = torch.from_numpy(rng.normal(size=(2, 3, 3))).requires_grad_()
        xs = torch.from_numpy(rng.normal(size=(2, 3, 7))).requires_grad_()
        xt = torch.from_numpy(rng.normal(size=(2, 3, 7))).requires_grad_()
        assert torch.autograd.gradcheck(g.sampson_error, (M, xs, xt))

    def test_shapes_are_checked(self):
        with pytest.raises(ValueError, match="M: expected shape"):
            g.sampson_error(torch.zeros(2, 3, 3), torch.zeros(1, 3, 4), torch.zeros(1, 3, 4))
        with pytest.raises(ValueError, match="x_tgt: expected shape"):
            g.sampson_error(torch.zeros(1, 3, 3), torch.zeros(1, 3, 4), torch.zeros(1, 3, 5))


class TestClipLinesToImage:
    def test_a_row_and_a_column_span_the_image(self):
        seg, hit = gn.clip_lines_to_image(np.array([[0.0, 1.0, -10.0], [1.0, 0.0, -20.0]]), H, W)
        assert hit.tolist() == [True, True]
        np.testing.assert_allclose(seg[0], [[0, 10], [W - 1, 10]])
        np.testing.assert_allclose(seg[1], [[20, 0], [20, H - 1]])

    def test_a_diagonal_through_a_corner(self):
        seg, hit = gn.clip_lines_to_image(np.array([1.0, -1.0, 0.0]), H, W)  # u = v
        assert hit[0]
        np.testing.assert_allclose(seg[0], [[0, 0], [H - 1, H - 1]])

    def test_missing_nan_and_degenerate_lines_have_no_segment(self):
        lines = np.array([[0.0, 1.0, 5.0], [np.nan, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0]])
        seg, hit = gn.clip_lines_to_image(lines, H, W)
        assert hit.tolist() == [False, False, False, True]  # v = -5, NaN, 0 = 1, u + v = 0
        assert np.isnan(seg[:3]).all()
        np.testing.assert_allclose(seg[3], [[0, 0], [0, 0]])  # touches the corner only

    def test_random_lines_end_on_the_border_and_cover_the_inside(self):
        rng = np.random.default_rng(7)
        ang = rng.uniform(0, np.pi, 200)
        through = rng.uniform([-20, -20], [W + 20, H + 20], (200, 2))
        lines = np.c_[np.sin(ang), -np.cos(ang), -(np.sin(ang) * through[:, 0] - np.cos(ang) * through[:, 1])]
        seg, hit = gn.clip_lines_to_image(lines, H, W)
        assert 50 < hit.sum() < 200
        for line, s, h in zip(lines, seg, hit, strict=True):
            # points of the line inside the image, sampled along it
            d = np.array([line[1], -line[0]])
            p0 = -line[2] * line[:2]  # the foot of the origin (|normal| = 1)
            pts = p0 + np.linspace(-400, 400, 40001)[:, None] * d
            inside = pts[(pts[:, 0] >= 0) & (pts[:, 0] <= W - 1) & (pts[:, 1] >= 0) & (pts[:, 1] <= H - 1)]
            if not h:
                assert len(inside) <= 1
                continue
            np.testing.assert_allclose(s @ line[:2] + line[2], 0, atol=1e-9)  # on the line
            assert (s >= -1e-6).all() and (s[:, 0] <= W - 1 + 1e-6).all() and (s[:, 1] <= H - 1 + 1e-6).all()
            t = (inside - p0) @ d
            ts = np.sort((s - p0) @ d)
            assert ts[0] <= t.min() + 1e-9 and t.max() <= ts[1] + 1e-9  # nothing inside is left out
            assert t.max() - t.min() >= ts[1] - ts[0] - 0.05  # nothing outside added (step 0.02)


class TestDrawLine:
    def test_draws_the_clipped_line_and_nothing_for_a_miss(self):
        img = np.zeros((H, W, 3), np.uint8)
        draw_line(img, np.array([0.0, 1.0, -10.0]), (255, 255, 255))
        rows = np.flatnonzero(img.any(axis=(1, 2)))  # anti-aliased: row 10 and a trace beside it
        assert set(rows) <= {9, 10, 11} and img.sum(axis=(1, 2)).argmax() == 10
        assert img[10].any(axis=1).all()  # end to end
        blank = np.zeros((H, W, 3), np.uint8)
        draw_line(blank, np.array([0.0, 1.0, 5.0]), (255, 255, 255))  # v = -5: outside
        assert not blank.any()


class TestKernelsUseTheOneSampson:
    def test_flow_residual_is_the_pixel_sampson_distance(self):
        E, T, _, _ = scene(seed=8)
        flow = np.random.default_rng(9).normal(0, 2, (H, W, 2)).astype(np.float32)
        p_t = gn.pixel_grid(H, W).reshape(-1, 3)
        p_s = p_t + np.c_[flow.reshape(-1, 2), np.zeros(H * W)]
        want = np.abs(gn.sampson_error(gn.fundamental_from_essential(E, K), p_s, p_t)).reshape(H, W)
        np.testing.assert_allclose(flow_epipolar_residual(flow, E, K), want, rtol=1e-6)
        assert FlowConfig().preset in DIS_PRESETS

    def test_refine_pose_drives_the_sampson_error_down(self):
        E, T, x_t, x_s = scene(seed=10)
        R0 = gn.rotvec_to_rotation(np.array([0.01, -0.02, 0.015])) @ T[:3, :3]
        t0 = T[:3, 3] + np.array([0.05, -0.05, 0.02])
        before = np.abs(gn.sampson_error(gn.skew(t0) @ R0, x_s, x_t)).mean()
        R, t = refine_pose(R0, t0, x_t, x_s)
        after = np.abs(gn.sampson_error(gn.skew(t) @ R, x_s, x_t)).mean()
        assert after < 1e-6 < before
        np.testing.assert_allclose(t, T[:3, 3] / np.linalg.norm(T[:3, 3]), atol=1e-4)
