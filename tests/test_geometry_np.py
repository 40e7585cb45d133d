"""The numpy twin (workbench.geometry_np) against the conventions module (workbench.geometry)
on random inputs, and the numpy-only functions by their properties."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from workbench import geometry as g
from workbench import geometry_np as gn


def random_pose_vecs(n: int, seed: int = 0, scale_t: float = 2.0, scale_r: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(-scale_t, scale_t, (n, 3)), rng.uniform(-scale_r, scale_r, (n, 3))], 1)


def make_K(H: int = 32, W: int = 96) -> np.ndarray:
    return np.array([[0.58 * W, 0.3, (W - 1) / 2 + 1.5], [0.0, 0.6 * W, (H - 1) / 2 - 2.0], [0.0, 0.0, 1.0]])


def t64(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.asarray(x, dtype=np.float64))


class TestAgainstTorch:
    @pytest.mark.parametrize("shape", [(3,), (5, 3), (2, 4, 3)])
    def test_euler_to_rotation(self, shape):
        a = np.random.default_rng(1).uniform(-3, 3, shape)
        np.testing.assert_allclose(gn.euler_to_rotation(a), g.euler_to_rotation(t64(a)).numpy(), atol=1e-14)

    def test_rotation_to_euler(self):
        R = g.euler_to_rotation(t64(random_pose_vecs(20, seed=2)[:, 3:])).numpy()
        np.testing.assert_allclose(gn.rotation_to_euler(R), g.rotation_to_euler(t64(R)).numpy(), atol=1e-14)

    def test_pose_vec_round_trip(self):
        vec = random_pose_vecs(20, seed=3)
        T = gn.pose_vec_to_mat(vec)
        np.testing.assert_allclose(T, g.pose_vec_to_mat(t64(vec)).numpy(), atol=1e-14)
        np.testing.assert_allclose(gn.mat_to_pose_vec(T), g.mat_to_pose_vec(t64(T)).numpy(), atol=1e-14)
        np.testing.assert_allclose(gn.mat_to_pose_vec(T), vec, atol=1e-12)

    def test_invert_and_relative_pose(self):
        Ta = gn.pose_vec_to_mat(random_pose_vecs(6, seed=4))
        Tb = gn.pose_vec_to_mat(random_pose_vecs(6, seed=5))
        np.testing.assert_allclose(gn.invert_pose(Ta), g.invert_pose(t64(Ta)).numpy(), atol=1e-14)
        np.testing.assert_allclose(gn.invert_pose(Ta) @ Ta, np.tile(np.eye(4), (6, 1, 1)), atol=1e-12)
        np.testing.assert_allclose(
            gn.relative_pose(Ta, Tb), g.relative_pose(t64(Ta), t64(Tb)).numpy(), atol=1e-12
        )

    def test_backproject_transform_project(self):
        H, W = 8, 20
        K = make_K(H, W)
        depth = np.random.default_rng(6).uniform(1, 50, (H, W))
        T = gn.pose_vec_to_mat(random_pose_vecs(1, seed=7, scale_t=0.5, scale_r=0.1)[0])
        pts_t = g.backproject(t64(depth)[None, None], t64(K)[None])  # (1, 3, H, W)
        moved_t = g.transform_points(t64(T)[None], pts_t)
        pix_t, z_t = g.project(moved_t, t64(K)[None])

        v, u = np.mgrid[0:H, 0:W]
        pts = gn.backproject_pixels(u.ravel(), v.ravel(), depth.ravel(), K)  # (HW, 3)
        np.testing.assert_allclose(pts, pts_t[0].reshape(3, -1).T.numpy(), atol=1e-12)
        moved = gn.transform_points(T, pts)
        np.testing.assert_allclose(moved, moved_t[0].reshape(3, -1).T.numpy(), atol=1e-12)
        pix, z = gn.project(moved, K)
        np.testing.assert_allclose(pix, pix_t[0].reshape(2, -1).T.numpy(), atol=1e-9)
        np.testing.assert_allclose(z, z_t[0, 0].ravel().numpy(), atol=1e-12)

    def test_project_behind_camera_is_finite(self):
        pix, z = gn.project(np.array([[1.0, 2.0, -3.0], [0.5, 0.5, 0.0]]), make_K())
        assert np.isfinite(pix).all() and (z <= 0).all()

    def test_to_normalized(self):
        K = make_K()
        pix = np.random.default_rng(8).uniform(0, 90, (4, 5, 2))
        want = g.to_normalized(t64(pix).permute(2, 0, 1)[None], t64(K)[None])[0].permute(1, 2, 0).numpy()
        np.testing.assert_allclose(gn.to_normalized(pix, K), want, atol=1e-14)

    def test_skew_and_essential(self):
        t = np.random.default_rng(9).normal(size=(7, 3))
        x = np.random.default_rng(10).normal(size=(7, 3))
        S = gn.skew(t)
        np.testing.assert_allclose(S, g.skew(t64(t)).numpy(), atol=0)
        np.testing.assert_allclose((S @ x[..., None])[..., 0], np.cross(t, x), atol=1e-14)
        T = gn.pose_vec_to_mat(random_pose_vecs(7, seed=11))
        E = gn.essential_from_pose(T)
        np.testing.assert_allclose(E, g.essential_from_pose(t64(T)).numpy(), atol=1e-14)
        np.testing.assert_allclose(np.linalg.norm(E, axis=(1, 2)), np.sqrt(2), atol=1e-12)
        assert not gn.normalize_essential(np.zeros((3, 3))).any()


class TestNumpyOnly:
    def test_rotvec_matches_single_axis_euler(self):
        for axis in range(3):
            w = np.zeros(3)
            w[axis] = 0.7
            np.testing.assert_allclose(gn.rotvec_to_rotation(w), gn.euler_to_rotation(w), atol=1e-14)
        np.testing.assert_array_equal(gn.rotvec_to_rotation(np.zeros(3)), np.eye(3))

    def test_quaternion_round_trip(self):
        R = gn.euler_to_rotation(np.random.default_rng(12).uniform(-3, 3, (50, 3)))
        q = gn.rotation_to_quaternion(R)
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1, atol=1e-12)
        assert (q[:, 3] >= 0).all()
        np.testing.assert_allclose(gn.quaternion_to_rotation(q), R, atol=1e-10)
        # about z by a: [0, 0, sin(a/2), cos(a/2)]
        a = 0.3
        np.testing.assert_allclose(
            gn.rotation_to_quaternion(gn.euler_to_rotation(np.array([0, 0, a]))),
            [0, 0, np.sin(a / 2), np.cos(a / 2)],
            atol=1e-14,
        )
        with pytest.raises(ValueError):
            gn.quaternion_to_rotation(np.zeros(4))

    @pytest.mark.parametrize("n", [3, 5])
    def test_snippet_conversion(self, n):
        T_world = gn.pose_vec_to_mat(random_pose_vecs(n, seed=13))
        tgt = n // 2
        T_src_tgt = np.stack([gn.relative_pose(T_world[tgt], T_world[i]) for i in range(n) if i != tgt])
        first = gn.snippet_from_src_tgt(T_src_tgt, tgt)
        np.testing.assert_allclose(first, gn.invert_pose(T_world[0])[None] @ T_world, atol=1e-12)
        np.testing.assert_allclose(gn.snippet_from_src_tgt(T_src_tgt), first, atol=0)  # default: middle
        np.testing.assert_allclose(gn.src_tgt_from_snippet(first, tgt), T_src_tgt, atol=1e-12)
