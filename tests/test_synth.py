"""The synthetic world (workbench.data.synth): ground truth checked against geometry, read back
from the files written, with the project's loaders and warp."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from workbench.data.folders import list_scenes, load_scene, read_split
from workbench.geometry import inverse_warp, pixel_grid, relative_pose


def _tensor_img(img: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(img).permute(2, 0, 1)[None].float() / 255.0


def _pairs(scene):
    """Per consecutive pair (t, t+1): target, source, target depth, motion, T_src_tgt, K, source depth."""
    K = torch.from_numpy(scene.K)[None].float()
    P = torch.from_numpy(scene.poses)
    for i in range(len(scene) - 1):
        yield (
            _tensor_img(scene.read_image(i)),
            _tensor_img(scene.read_image(i + 1)),
            torch.from_numpy(scene.read_depth(i))[None, None],
            torch.from_numpy(scene.read_motion(i))[None, None],
            relative_pose(P[i][None], P[i + 1][None]).float(),
            K,
            torch.from_numpy(scene.read_depth(i + 1))[None, None],
            i,
        )


class TestPhotometric:
    def test_static_pixels_match_moving_pixels_do_not(self, synth_root):
        static_all, static_visible, moving = [], [], []
        for scene in list_scenes(synth_root):
            for tgt, src, depth, motion, T, K, depth_src, _ in _pairs(scene):
                warp = inverse_warp(src, depth, T, K)
                err = (warp.warped - tgt).abs().mean(1, keepdim=True)  # (1, 1, H, W), images in [0, 1]
                # visible in the source: the point's depth in the source camera matches the
                # source's own depth where it lands (not hidden behind something there)
                z_src = (T[:, :3, :3] @ _backproject(depth, K) + T[:, :3, 3:])[:, 2].reshape(depth.shape)
                visible = (z_src - inverse_warp(depth_src, depth, T, K).warped).abs() < 0.03 * z_src
                static = warp.valid & (depth > 0) & (motion == 0)
                static_all.append(err[static])
                static_visible.append(err[static & visible])
                moving.append(err[warp.valid & (motion > 0)])
        static_all, static_visible, moving = (torch.cat(x) for x in (static_all, static_visible, moving))
        assert len(moving) > 1000, "the moving objects should be in view"
        assert static_all.mean() < 0.03
        assert static_visible.mean() < 0.03
        assert moving.mean() > 3 * static_visible.mean()
        assert moving.mean() > 3 * static_all.mean()

    def test_texture_is_strong(self, synth_root):
        """Photometric matching needs texture: plenty of gradient on surfaces, not flat colour."""
        scene = load_scene(synth_root / read_split(synth_root, "train")[0])
        img = scene.read_image(3).astype(np.float64) / 255
        depth = scene.read_depth(3)
        grad = np.abs(np.diff(img.mean(2), axis=1))
        surface = (depth[:, 1:] > 0) & (depth[:, :-1] > 0)
        assert np.median(grad[surface]) > 0.005  # about 1.3 grey levels between neighbours
        assert grad[surface].mean() > 0.015


def _backproject(depth, K):
    B, _, H, W = depth.shape
    grid = pixel_grid(H, W).reshape(1, 3, -1)
    return torch.linalg.inv(K) @ grid * depth.reshape(B, 1, -1)  # (B, 3, HW)


class TestFlow:
    def test_flow_agrees_with_warp_on_static_and_not_on_moving(self, synth_root):
        static_dev, moving_dev = [], []
        for scene in list_scenes(synth_root):
            H, W = scene.read_depth(0).shape
            grid = pixel_grid(H, W)[:2][None]
            for _tgt, src, depth, motion, T, K, _, i in _pairs(scene):
                flow = torch.from_numpy(scene.read_flow(i, "next")).permute(2, 0, 1)[None]
                warp = inverse_warp(src, depth, T, K)
                dev = (warp.pixels - grid - flow).norm(dim=1, keepdim=True)
                static_dev.append(dev[(depth > 0) & (motion == 0)])
                moving_dev.append(dev[motion > 0])
        static_dev, moving_dev = torch.cat(static_dev), torch.cat(moving_dev)
        assert static_dev.max() < 0.1
        assert moving_dev.mean() > 1.0

    def test_prev_flow_inverts_next_flow_on_static(self, synth_root):
        scene = list_scenes(synth_root, "train")[0]
        i = 4
        fwd = scene.read_flow(i, "next")
        back = scene.read_flow(i + 1, "prev")
        depth, motion = scene.read_depth(i), scene.read_motion(i)
        H, W = depth.shape
        v, u = np.mgrid[0:H, 0:W]
        tu, tv = np.round(u + fwd[..., 0]).astype(int), np.round(v + fwd[..., 1]).astype(int)
        inside = (depth > 0) & (motion == 0) & (tu >= 0) & (tu < W) & (tv >= 0) & (tv < H)
        # landing on the nearest pixel, the way back returns within about a pixel
        ret = fwd[inside] + back[tv[inside], tu[inside]]
        assert np.median(np.linalg.norm(ret, axis=1)) < 0.75

    def test_ends_have_no_flow_outside(self, synth_root):
        scene = list_scenes(synth_root, "train")[0]
        assert not scene.flow_path(0, "prev").exists()
        assert scene.flow_path(0, "next").exists()
        assert not scene.flow_path(len(scene) - 1, "next").exists()
        assert scene.flow_path(len(scene) - 1, "prev").exists()


class TestContents:
    def test_files_shapes_and_split(self, synth_root):
        assert read_split(synth_root, "train") == ["synth_000", "synth_001"]
        assert read_split(synth_root, "val") == ["synth_002"]
        for scene in list_scenes(synth_root):
            assert len(scene) == 12
            np.testing.assert_allclose(scene.K, [[0.58 * 208, 0, 103.5], [0, 0.58 * 208, 31.5], [0, 0, 1]])
            np.testing.assert_allclose(scene.poses[0], np.eye(4), atol=1e-12)
            img = scene.read_image(5)
            assert img.shape == (64, 208, 3) and img.dtype == np.uint8
            depth = scene.read_depth(5)
            assert depth.dtype == np.float32 and depth.shape == (64, 208)
            assert (depth == 0).any(), "there is sky"
            assert (depth[-1] > 0).all(), "the bottom row sees the road"
            assert 5.0 < depth[-1].min() < 8.0, "camera height 1.65 m and a 15 degree half field of view"
            ids = np.unique(np.concatenate([np.unique(scene.read_motion(i)) for i in range(len(scene))]))
            assert set(ids.tolist()) <= {0, 1, 2} and 0 in ids and len(ids) > 1
            flow = scene.read_flow(5, "next")
            assert flow.shape == (64, 208, 2) and flow.dtype == np.float32
            steps = np.linalg.norm(np.diff(scene.poses[:, :3, 3], axis=0), axis=1)
            assert steps.max() < 1.5

    def test_sky_has_no_depth_and_no_motion(self, synth_root):
        scene = list_scenes(synth_root, "train")[0]
        depth, motion = scene.read_depth(2), scene.read_motion(2)
        assert (motion[depth == 0] == 0).all()
        # the sky is at the top of the image: the top row is mostly sky or facades
        assert (depth[0] == 0).mean() > 0.05

    def test_camera_height_and_level(self, synth_root):
        """Back-projected bottom-centre pixel lies on the road 1.65 m below the camera."""
        scene = list_scenes(synth_root, "train")[0]
        depth = scene.read_depth(0)
        K = scene.K
        v = depth.shape[0] - 1
        u = depth.shape[1] // 2
        y = (v - K[1, 2]) / K[1, 1] * depth[v, u]
        assert abs(y - 1.65) < 0.02

    def test_ego_motion_stands_still_sometimes(self):
        """The ego speed profile is about 1 m/frame and has stretches where it is exactly zero."""
        from workbench.data.synth.world import build_scene

        stills, speeds = 0, []
        for k in range(4):
            layout = build_scene(np.random.default_rng([0, k]), 80, 0)
            T = layout.T_world_cam
            step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
            speeds.append(step)
            same = np.all(np.abs(np.diff(T, axis=0)) < 1e-12, axis=(1, 2))
            stills += int(same.sum())
        speeds = np.concatenate(speeds)
        assert stills >= 5
        assert 0.6 < np.median(speeds) < 1.3


class TestDeterminism:
    def test_same_seed_same_bytes(self, make_synth, tmp_path):
        a = make_synth(tmp_path / "a", scenes=2, frames=4, val_scenes=1, seed=3)
        b = make_synth(tmp_path / "b", scenes=2, frames=4, val_scenes=1, seed=3)
        c = make_synth(tmp_path / "c", scenes=2, frames=4, val_scenes=1, seed=4)
        files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
        files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
        assert files_a == files_b and len(files_a) > 20
        for rel in files_a:
            assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
        assert (a / "synth_000" / "000001.png").read_bytes() != (c / "synth_000" / "000001.png").read_bytes()
        assert not [p for p in a.rglob("*") if p.name.startswith(".")], "no temporary leftovers"


class TestRenderer:
    def test_moving_object_culling_is_exact(self):
        """Casting the moving objects only inside their projected boxes gives the same frame as
        casting every ray at them."""
        from workbench.data.synth import SynthConfig, render_scene

        scene = render_scene(SynthConfig(scenes=1, frames=12, height=64, width=208, moving=3, seed=1), 0)
        r = scene.renderer
        seen = 0
        for i in range(0, 12, 3):
            T = scene.layout.T_world_cam[i]
            dirs = (r.dirs_cam @ T[:3, :3].T).astype(np.float32)
            origins = np.broadcast_to(T[:3, 3].astype(np.float32), dirs.shape)
            full = r.cast(origins, dirs, i)
            culled = r.cast(origins, dirs, i, r._moving_pixels(i))
            np.testing.assert_array_equal(full.t, culled.t)
            np.testing.assert_array_equal(full.obj, culled.obj)
            seen += int((full.obj > 0).sum())
        assert seen > 100

    def test_intrinsics_are_kitti_like(self):
        from workbench.data.synth.render import intrinsics

        K = intrinsics(128, 416)
        assert K[0, 0] == K[1, 1] == pytest.approx(0.58 * 416)
        assert (K[0, 2], K[1, 2]) == (207.5, 63.5)


@pytest.mark.parametrize("mix, ego_turn", [(None, 0.0), ("every kind twice", 12.0)])
def test_camera_never_inside_a_moving_object(mix, ego_turn):
    """Over long scenes, no moving object's box ever contains the camera (crossing people and
    cars are timed to clear the ego lane, cars in the ego lane stay ahead), also with every kind
    of the motion mix and a turning camera."""
    from workbench.data.synth.world import MOTION_KINDS, build_scene

    mix = None if mix is None else {kind: 2 for kind in MOTION_KINDS}
    for k in range(6):
        layout = build_scene(np.random.default_rng([2, k]), 100, 6, mix, ego_turn_deg=ego_turn)
        cams = layout.T_world_cam[:, :3, 3]
        for obj in layout.moving:
            pts = obj.soup.tris.reshape(-1, 3)
            lo, hi = pts.min(0) - 0.3, pts.max(0) + 0.3
            local = np.einsum("nji,nj->ni", obj.poses[:, :3, :3], cams - obj.poses[:, :3, 3])
            inside = np.all((local > lo) & (local < hi), axis=1)
            assert not inside.any(), (k, obj.kind, np.flatnonzero(inside))
