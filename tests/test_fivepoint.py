"""The five-point step on real images: KITTI odometry 06 and TUM fr3 office (../shared/data)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from workbench.data.folders import read_image, read_poses_file
from workbench.errors import WorkbenchError
from workbench.fivepoint_kernels import (
    STATUS_DEGENERATE,
    STATUS_OK,
    STATUS_TOO_FEW_MATCHES,
    FivePointConfig,
    estimate_essential,
    project_to_essential,
)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
KITTI = DATA / "kitti_odom_06"
TUM = DATA / "tum_fr3_office"
K_KITTI = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])

needs_kitti = pytest.mark.skipif(not KITTI.is_dir(), reason=f"{KITTI} absent (real KITTI sample)")
needs_tum = pytest.mark.skipif(not TUM.is_dir(), reason=f"{TUM} absent (real TUM sample)")


def rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def direction_error_deg(t_a: np.ndarray, t_b: np.ndarray) -> float:
    c = t_a @ t_b / (np.linalg.norm(t_a) * np.linalg.norm(t_b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def T_src_tgt(T_world_tgt: np.ndarray, T_world_src: np.ndarray) -> np.ndarray:
    return np.linalg.inv(T_world_src) @ T_world_tgt


def kitti(i: int) -> np.ndarray:
    return read_image(KITTI / "image_2" / f"{i:06d}.png")


@needs_kitti
@pytest.mark.parametrize("tgt,src", [(12, 13), (13, 14), (12, 14)])
def test_kitti_pose_matches_ground_truth(tgt, src):
    poses = read_poses_file(KITTI / "poses" / "06.txt")
    gt = T_src_tgt(poses[tgt], poses[src])
    est = estimate_essential(kitti(tgt), kitti(src), K_KITTI)
    assert est.status == STATUS_OK, est
    assert est.inliers > 200
    assert rotation_error_deg(est.R, gt[:3, :3]) < 0.5
    assert direction_error_deg(est.t, gt[:3, 3]) < 3.0
    # E = [t]x R up to sign, singular values (1, 1, 0).
    np.testing.assert_allclose(np.linalg.svd(est.E)[1], [1.0, 1.0, 0.0], atol=1e-9)
    t = est.t
    E_pose = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ est.R
    E_pose = project_to_essential(E_pose)
    assert min(np.abs(est.E - E_pose).max(), np.abs(est.E + E_pose).max()) < 1e-6


@needs_kitti
def test_kitti_target_points_first_convention():
    """p~_s^T E p~_t = 0 for the ground-truth pose's E: E from target->source, not the reverse."""
    poses = read_poses_file(KITTI / "poses" / "06.txt")
    est = estimate_essential(kitti(13), kitti(12), K_KITTI)
    gt = T_src_tgt(poses[13], poses[12])
    assert rotation_error_deg(est.R, gt[:3, :3]) < 0.5
    assert direction_error_deg(est.t, gt[:3, 3]) < 3.0  # not -t, not R^T


@needs_kitti
def test_identical_images_are_degenerate_not_a_confident_e():
    img = kitti(12)
    est = estimate_essential(img, img.copy(), K_KITTI)
    assert est.status == STATUS_DEGENERATE
    assert not est.ok and np.all(est.E == 0)
    assert est.median_motion_px < 0.75


@needs_kitti
def test_pure_rotation_is_degenerate():
    """A rotated view (an image warped by K R K^-1) has motion but no parallax: t is unobservable."""
    import cv2

    img = kitti(12)
    a = np.radians(1.5)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    H = K_KITTI @ R @ np.linalg.inv(K_KITTI)
    rotated = cv2.warpPerspective(img, H, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR)
    est = estimate_essential(img, rotated, K_KITTI)
    assert est.median_motion_px > 5.0
    assert est.status == STATUS_DEGENERATE, est


def test_textureless_images_have_too_few_matches():
    flat = np.full((64, 208, 3), 128, np.uint8)
    est = estimate_essential(flat, flat, K_KITTI)
    assert est.status == STATUS_TOO_FEW_MATCHES and est.matches == 0


def test_bad_arrays_raise_clear_errors():
    img = np.zeros((32, 96, 3), np.uint8)
    with pytest.raises(WorkbenchError, match="uint8"):
        estimate_essential(img.astype(np.float32), img, K_KITTI)
    with pytest.raises(WorkbenchError, match="K"):
        estimate_essential(img, img, np.eye(4))


@needs_tum
def test_tum_rotation_with_stride_at_least_5():
    """Frames 0.17-0.27 s apart (stride 5-8 at 30 Hz): rotation within 2 degrees of groundtruth.txt.
    Uses workbench.data.tum for the association (nearest timestamp, 0.02 s)."""
    from workbench.data.tum import intrinsics_for, load_tum

    seq = load_tum(TUM)
    K = intrinsics_for(TUM)
    np.testing.assert_allclose(K, [[535.4, 0, 320.1], [0, 539.2, 247.6], [0, 0, 1]])
    with_pose = np.flatnonzero(seq.has_pose)
    pairs = [(a, a + s) for a in with_pose for s in (5, 8) if a + s < len(seq) and seq.has_pose[a + s]]
    assert len(pairs) >= 10
    checked = 0
    for a, b in pairs[::2]:
        est = estimate_essential(read_image(seq.rgb_paths[a]), read_image(seq.rgb_paths[b]), K)
        if not est.ok:
            continue  # sub-pixel motion is flagged degenerate: allowed, never a wrong E
        gt = T_src_tgt(seq.poses[a], seq.poses[b])
        assert rotation_error_deg(est.R, gt[:3, :3]) < 2.0, (a, b)
        checked += 1
    assert checked >= len(pairs[::2]) // 2


def test_config_is_frozen():
    cfg = FivePointConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.ratio = 0.5  # type: ignore[misc]
