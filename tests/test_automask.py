"""monodepth2's auto-mask (losses.automask): static where the unwarped source fits at least as
well as the warp, on real rendered frames and by property."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from losses.automask import auto_mask_margin
from workbench.geometry import inverse_warp, pose_vec_to_mat


def auto_mask(*args, **kwargs) -> torch.Tensor:
    return auto_mask_margin(*args, **kwargs) >= 0


def _img(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(a).permute(2, 0, 1)[None].float() / 127.5 - 1.0  # [-1, 1]


def _warp(src: torch.Tensor, depth: torch.Tensor, pose: list[float], K: torch.Tensor):
    T = pose_vec_to_mat(torch.tensor([pose], dtype=torch.float32))
    w = inverse_warp(src, depth, T, K)
    return w.warped, w.valid


@pytest.fixture(scope="module")
def frames(synth_root):
    from workbench.data.folders import list_scenes

    scene = list_scenes(synth_root, "train")[0]
    i = 5
    depth = torch.from_numpy(np.maximum(scene.read_depth(i), 1.0))[None, None]
    K = torch.from_numpy(scene.K).float()[None]
    T_src_tgt = torch.linalg.inv(torch.from_numpy(scene.poses[i + 1])) @ torch.from_numpy(scene.poses[i])
    return scene, i, depth, K, T_src_tgt.float()[None]


class TestAutoMask:
    def test_no_camera_motion_is_static(self, frames):
        """Source = target (a camera standing still) and a warp by any predicted motion: every
        valid pixel is static."""
        scene, i, depth, K, _ = frames
        tgt = _img(scene.read_image(i))
        warped, valid = _warp(tgt, depth, [0.05, 0.0, 0.3, 0.0, 0.01, 0.0], K)
        mask = auto_mask(tgt, tgt[:, None], warped[:, None], valid[:, None])
        assert mask.shape == (1, 1, *tgt.shape[2:]) and mask.dtype == torch.bool
        assert mask[valid].all()

    def test_true_warp_of_a_moving_camera_is_mostly_not_static(self, frames):
        """The true depth and pose warp the next frame onto this one: static pixels are
        explained by the warp; objects that move with the camera are not."""
        scene, i, depth, K, T = frames
        tgt, src = _img(scene.read_image(i)), _img(scene.read_image(i + 1))
        w = inverse_warp(src, torch.from_numpy(scene.read_depth(i))[None, None].clamp(min=1e-3), T, K)
        mask = auto_mask(tgt, src[:, None], w.warped[:, None], w.valid[:, None])[0, 0].numpy()
        static = (scene.read_motion(i) == 0) & (scene.read_depth(i) > 0) & w.valid[0, 0].numpy()
        assert mask[static].mean() < 0.25, mask[static].mean()

    def test_per_source_and_min_over_sources(self):
        g = torch.Generator().manual_seed(0)
        B, S, H, W = 2, 2, 8, 12
        tgt = torch.rand(B, 3, H, W, generator=g)
        src = torch.rand(B, S, 3, H, W, generator=g)
        warped = torch.rand(B, S, 3, H, W, generator=g)
        per = auto_mask_margin(tgt, src, warped, per_source=True)
        assert per.shape == (B, S, 1, H, W)
        e_id = (tgt[:, None] - src).abs().mean(2, keepdim=True)
        e_w = (tgt[:, None] - warped).abs().mean(2, keepdim=True)
        torch.testing.assert_close(per, e_w - e_id)
        torch.testing.assert_close(auto_mask_margin(tgt, src, warped), e_w.min(1).values - e_id.min(1).values)

    def test_invalid_sources_take_no_part(self):
        B, S, H, W = 1, 2, 4, 4
        tgt = torch.zeros(B, 3, H, W)
        src = torch.stack([torch.zeros(B, 3, H, W), torch.ones(B, 3, H, W)], 1)  # source 0 = target
        warped = torch.full((B, S, 3, H, W), 0.5)
        valid = torch.ones(B, S, 1, H, W, dtype=torch.bool)
        assert auto_mask(tgt, src, warped, valid).all()
        valid[:, 0] = False  # only source 1 counts: the warp (error 0.5) beats identity (1.0)
        assert not auto_mask(tgt, src, warped, valid).any()
        valid[:] = False
        assert not auto_mask(tgt, src, warped, valid).any()
        assert torch.isinf(auto_mask_margin(tgt, src, warped, valid)).all()

    def test_shapes_are_checked(self):
        with pytest.raises(ValueError, match="warped: expected shape"):
            auto_mask(torch.zeros(1, 3, 4, 4), torch.zeros(1, 2, 3, 4, 4), torch.zeros(1, 1, 3, 4, 4))
