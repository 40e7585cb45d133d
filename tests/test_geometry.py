"""Property tests of the conventions module (workbench.geometry)."""

import math

import pytest
import torch

from workbench import geometry as g

DTYPES = [torch.float32, torch.float64]


def make_K(B=1, H=32, W=96, dtype=torch.float64):
    K = torch.tensor(
        [[0.58 * W, 0.0, (W - 1) / 2], [0.0, 0.58 * W, (H - 1) / 2], [0.0, 0.0, 1.0]], dtype=dtype
    )
    return K.expand(B, 3, 3).clone()


def random_pose_vec(B, dtype, scale_t=0.5, scale_r=0.1, seed=0):
    gen = torch.Generator().manual_seed(seed)
    t = (torch.rand(B, 3, generator=gen, dtype=torch.float64) - 0.5) * 2 * scale_t
    r = (torch.rand(B, 3, generator=gen, dtype=torch.float64) - 0.5) * 2 * scale_r
    return torch.cat([t, r], 1).to(dtype)


class TestPoses:
    @pytest.mark.parametrize("dtype", DTYPES)
    @pytest.mark.parametrize("B", [1, 4])
    def test_vec_mat_vec_round_trip(self, dtype, B):
        vec = random_pose_vec(B, dtype, scale_r=1.0)
        back = g.mat_to_pose_vec(g.pose_vec_to_mat(vec))
        tol = 1e-5 if dtype == torch.float32 else 1e-12
        assert back.dtype == dtype
        torch.testing.assert_close(back, vec, atol=tol, rtol=0)

    def test_euler_order_is_x_then_y_then_z(self):
        a = torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64)
        Rx = g.euler_to_rotation(torch.tensor([a[0], 0, 0], dtype=torch.float64))
        Ry = g.euler_to_rotation(torch.tensor([0, a[1], 0], dtype=torch.float64))
        Rz = g.euler_to_rotation(torch.tensor([0, 0, a[2]], dtype=torch.float64))
        torch.testing.assert_close(g.euler_to_rotation(a), Rx @ Ry @ Rz)
        # A positive rz turns x towards y (right-handed rotation about z).
        torch.testing.assert_close(
            Rz[:, 0], torch.tensor([math.cos(a[2]), math.sin(a[2]), 0], dtype=torch.float64)
        )

    def test_pose_maps_target_points_to_source(self):
        vec = torch.tensor([[1.0, 2.0, 3.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
        T = g.pose_vec_to_mat(vec)
        X_t = torch.zeros(1, 3, 1, 1, dtype=torch.float64)
        X_s = g.transform_points(T, X_t)
        torch.testing.assert_close(X_s.flatten(), torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))

    def test_rotations_are_orthonormal(self):
        R = g.euler_to_rotation(random_pose_vec(8, torch.float64, scale_r=3.0)[:, 3:])
        torch.testing.assert_close(R @ R.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(8, 3, 3))
        torch.testing.assert_close(torch.linalg.det(R), torch.ones(8, dtype=torch.float64))

    def test_invert_and_relative_pose(self):
        T_world_a = g.pose_vec_to_mat(random_pose_vec(3, torch.float64, seed=1))
        T_world_b = g.pose_vec_to_mat(random_pose_vec(3, torch.float64, seed=2))
        eye = torch.eye(4, dtype=torch.float64).expand(3, 4, 4)
        torch.testing.assert_close(g.invert_pose(T_world_a) @ T_world_a, eye)
        T_b_a = g.relative_pose(T_world_a, T_world_b)
        torch.testing.assert_close(T_world_b @ T_b_a, T_world_a)


class TestProjection:
    @pytest.mark.parametrize("dtype", DTYPES)
    @pytest.mark.parametrize("B", [1, 3])
    def test_backproject_then_project_is_identity(self, dtype, B):
        H, W = 16, 40
        K = make_K(B, H, W, dtype)
        depth = torch.rand(B, 1, H, W, dtype=dtype) * 50 + 1
        pts = g.backproject(depth, K)
        assert pts.shape == (B, 3, H, W)
        pix, z = g.project(pts, K)
        grid = g.pixel_grid(H, W, dtype)[:2].expand(B, 2, H, W)
        tol = 2e-3 if dtype == torch.float32 else 1e-9
        torch.testing.assert_close(pix, grid, atol=tol, rtol=0)
        torch.testing.assert_close(z, depth)

    def test_principal_point_ray_is_optical_axis(self):
        K = make_K(1, 33, 97)  # odd size: the centre pixel is exactly the principal point
        depth = torch.full((1, 1, 33, 97), 7.0, dtype=torch.float64)
        pts = g.backproject(depth, K)
        torch.testing.assert_close(pts[0, :, 16, 48], torch.tensor([0.0, 0.0, 7.0], dtype=torch.float64))

    def test_camera_to_world(self):
        K = make_K(1, 8, 8)
        depth = torch.ones(1, 1, 8, 8, dtype=torch.float64)
        T = g.pose_vec_to_mat(torch.tensor([[0.0, 0.0, 5.0, 0, 0, 0]], dtype=torch.float64))
        pts = g.camera_to_world(depth, K, T)
        torch.testing.assert_close(pts[:, 2], torch.full((1, 8, 8), 6.0, dtype=torch.float64))


class TestWarp:
    @pytest.mark.parametrize("dtype", DTYPES)
    def test_zero_pose_is_identity_warp(self, dtype):
        B, H, W = 2, 12, 36
        src = torch.rand(B, 3, H, W, dtype=dtype)
        depth = torch.rand(B, 1, H, W, dtype=dtype) * 10 + 1
        T = torch.eye(4, dtype=dtype).expand(B, 4, 4)
        out = g.inverse_warp(src, depth, T, make_K(B, H, W, dtype))
        tol = 1e-4 if dtype == torch.float32 else 1e-10
        torch.testing.assert_close(out.warped, src, atol=tol, rtol=0)
        assert out.valid.all()
        assert out.warped.shape == (B, 3, H, W) and out.pixels.shape == (B, 2, H, W)
        assert out.valid.shape == (B, 1, H, W) and out.valid.dtype == torch.bool

    def test_sideways_shift_moves_pixels_by_disparity(self):
        # Camera moves so that target points appear shifted by fx * tx / Z pixels in the source.
        H, W = 10, 40
        K = make_K(1, H, W)
        Z, tx = 20.0, 2.0
        depth = torch.full((1, 1, H, W), Z, dtype=torch.float64)
        T = g.pose_vec_to_mat(torch.tensor([[tx, 0, 0, 0, 0, 0]], dtype=torch.float64))
        src = g.pixel_grid(H, W, torch.float64)[:1].unsqueeze(0)  # source image = its u coordinate
        out = g.inverse_warp(src, depth, T, K)
        shift = K[0, 0, 0].item() * tx / Z
        expected_u = g.pixel_grid(H, W, torch.float64)[0] + shift
        torch.testing.assert_close(out.pixels[0, 0], expected_u)
        valid = out.valid[0, 0]
        assert not valid[:, -1].any() and valid[:, 0].all()
        torch.testing.assert_close(out.warped[0, 0][valid], expected_u[valid])

    def test_points_behind_camera_are_invalid(self):
        H, W = 6, 6
        depth = torch.ones(1, 1, H, W, dtype=torch.float64)
        T = g.pose_vec_to_mat(torch.tensor([[0, 0, -5.0, 0, 0, 0]], dtype=torch.float64))
        out = g.inverse_warp(torch.rand(1, 3, H, W, dtype=torch.float64), depth, T, make_K(1, H, W))
        assert not out.valid.any()
        assert torch.isfinite(out.pixels).all() and torch.isfinite(out.warped).all()

    def test_gradcheck_float64(self):
        H, W = 5, 7
        K = make_K(1, H, W)
        src = torch.rand(1, 2, H, W, dtype=torch.float64, requires_grad=True)
        depth = (torch.rand(1, 1, H, W, dtype=torch.float64) * 3 + 5).requires_grad_()
        vec = torch.tensor([[0.05, -0.02, 0.1, 0.01, 0.02, -0.01]], dtype=torch.float64, requires_grad=True)

        def fn(src, depth, vec):
            return g.inverse_warp(src, depth, g.pose_vec_to_mat(vec), K).warped

        assert torch.autograd.gradcheck(fn, (src, depth, vec), eps=1e-6, atol=1e-5)


class TestEssential:
    @pytest.mark.parametrize("dtype", DTYPES)
    def test_constraint_holds_for_true_correspondences(self, dtype):
        B, H, W = 3, 16, 48
        K = make_K(B, H, W, dtype)
        T = g.pose_vec_to_mat(random_pose_vec(B, dtype, seed=3))
        depth = torch.rand(B, 1, H, W, dtype=dtype) * 30 + 2
        pts_s = g.transform_points(T, g.backproject(depth, K))
        pix_s, _ = g.project(pts_s, K)
        p_s = g.to_normalized(pix_s, K).reshape(B, 3, -1)
        p_t = g.to_normalized(g.pixel_grid(H, W, dtype)[:2].expand(B, 2, H, W), K).reshape(B, 3, -1)
        E = g.essential_from_pose(T)
        residual = torch.einsum("bin,bij,bjn->bn", p_s, E, p_t)
        tol = 1e-4 if dtype == torch.float32 else 1e-10
        assert residual.abs().max() < tol
        # Singular values (1, 1, 0): OpenCV's normalisation.
        sv = torch.linalg.svdvals(E)
        torch.testing.assert_close(
            sv, torch.tensor([1.0, 1.0, 0.0], dtype=dtype).expand(B, 3), atol=tol, rtol=0
        )

    def test_wrong_correspondences_violate_constraint(self):
        T = g.pose_vec_to_mat(torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.02, 0.0]], dtype=torch.float64))
        E = g.essential_from_pose(T)
        p_t = torch.tensor([0.2, 0.1, 1.0], dtype=torch.float64)
        p_s = torch.tensor([-0.3, 0.4, 1.0], dtype=torch.float64)
        assert abs(p_s @ E[0] @ p_t) > 1e-2

    def test_skew_is_cross_product(self):
        a, b = torch.randn(5, 3, dtype=torch.float64), torch.randn(5, 3, dtype=torch.float64)
        torch.testing.assert_close((g.skew(a) @ b.unsqueeze(-1)).squeeze(-1), torch.linalg.cross(a, b))


class TestIntrinsics:
    def test_resize_maps_pixel_centres(self):
        # Downsampling by 2 (half-pixel aligned): original pixels 0 and 1 average to new pixel 0,
        # whose centre is at original u = 0.5.
        K = make_K(1, 32, 96)
        K2 = g.scale_intrinsics(K, 0.5, 0.5)
        X = torch.tensor([[1.0], [0.5], [10.0]], dtype=torch.float64)
        u = (K[0] @ X)[:, 0] / 10.0
        u2 = (K2[0] @ X)[:, 0] / 10.0
        torch.testing.assert_close(u2[:2], (u[:2] + 0.5) * 0.5 - 0.5)

    def test_crop_shifts_principal_point(self):
        K = make_K(1)
        Kc = g.crop_intrinsics(K, 10, 4)
        assert Kc[0, 0, 2] == K[0, 0, 2] - 10 and Kc[0, 1, 2] == K[0, 1, 2] - 4
        assert Kc[0, 0, 0] == K[0, 0, 0]

    def test_pyramid(self):
        K = make_K(2)
        Ks = g.intrinsics_pyramid(K, 4)
        assert len(Ks) == 4
        torch.testing.assert_close(Ks[0], K)
        torch.testing.assert_close(Ks[3][:, 0, 0], K[:, 0, 0] / 8)
        torch.testing.assert_close(Ks[2][:, 0, 2], (K[:, 0, 2] + 0.5) / 4 - 0.5)

    def test_pyramid_scaled_divides_the_principal_point_too(self):
        # SfmLearner-Pytorch's coarse K: the first two rows divided by 2^l, no half-pixel shift.
        K = make_K(2)
        Ks = g.intrinsics_pyramid(K, 4, half_pixel=False)
        torch.testing.assert_close(Ks[0], K)
        for lvl in range(4):
            torch.testing.assert_close(Ks[lvl][:, :2, :], K[:, :2, :] / 2**lvl)
            torch.testing.assert_close(Ks[lvl][:, 2, :], K[:, 2, :])
        shift = Ks[3][:, 0, 2] - g.intrinsics_pyramid(K, 4)[3][:, 0, 2]
        torch.testing.assert_close(shift, torch.full_like(shift, 0.5 - 0.5 / 8))


def test_check_shape_names_the_tensor():
    with pytest.raises(ValueError, match="depth: expected shape"):
        g.backproject(torch.ones(1, 2, 4, 4), make_K(1, dtype=torch.float32))
