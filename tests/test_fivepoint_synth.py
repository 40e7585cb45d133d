"""The five-point step on the synthetic driving world, where every pixel's true correspondence is
known (flow/), and so are the moving objects (motion/).

Why objects moving along the epipolar lines cannot be told apart: the residual
``|p~_s^T E p~_t|`` only measures how far a pixel's match is from the epipolar line of its target
pixel, i.e. the component of its motion ACROSS the line. A static point can sit at any depth, and
its match slides ALONG the line as the depth changes; so an object whose own motion keeps its
image on that line (a car ahead driving the same way as the camera, or one coming straight
towards it: for forward ego-motion the epipolar lines run radially out of the focus of expansion,
and so does the image motion of such a car) looks exactly like a static object at another depth.
No two-view constraint can separate them; only depth (or more views) can. The test therefore
labels as moving the objects whose true correspondences leave the true epipolar lines (median
distance over 1.5 px), leaves the along-the-line ones out, and checks that the five-point E's
residual ranks those pixels above the static ones.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from workbench.data.folders import load_scene
from workbench.diagnostics.moving import roc_auc
from workbench.fivepoint import compute_pairs
from workbench.fivepoint_kernels import STATUS_DEGENERATE, STATUS_OK, estimate_essential

pytest.importorskip("workbench.data.synth")

H, W = 128, 416


def rotation_error_deg(R_a, R_b):
    return float(np.degrees(np.arccos(np.clip((np.trace(R_a.T @ R_b) - 1) / 2, -1, 1))))


def direction_error_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def skew(t):
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])


def correspondences(scene, i):
    """True correspondences of frame i to i+1 from the flow: normalised x_t, x_s (H*W, 3), depth,
    motion ids (H*W,)."""
    flow = scene.read_flow(i, "next")
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    K_inv = np.linalg.inv(scene.K)
    x_t = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ K_inv.T
    x_s = np.stack([u + flow[..., 0], v + flow[..., 1], np.ones_like(u)], -1).reshape(-1, 3) @ K_inv.T
    return x_t, x_s, scene.read_depth(i).ravel(), scene.read_motion(i).ravel()


def gt_pose(scene, i, j):
    return np.linalg.inv(scene.poses[j]) @ scene.poses[i]  # T_src_tgt, target i, source j


@pytest.fixture(scope="module")
def static_scene(make_synth, module_tmp):
    root = make_synth(
        module_tmp.mktemp("static"),
        scenes=1,
        frames=5,
        height=H,
        width=W,
        moving=0,
        seed=2,
        val_scenes=0,
    )
    return load_scene(next(p for p in root.iterdir() if (p / "cam.txt").is_file()))


@pytest.fixture(scope="module")
def moving_scene(make_synth, module_tmp):
    root = make_synth(
        module_tmp.mktemp("moving"),
        scenes=1,
        frames=6,
        height=H,
        width=W,
        moving=6,
        seed=1,
        val_scenes=0,
    )
    return load_scene(next(p for p in root.iterdir() if (p / "cam.txt").is_file()))


def test_static_scene_e_agrees_with_ground_truth(static_scene):
    scene = static_scene
    f = float(np.sqrt(scene.K[0, 0] * scene.K[1, 1]))
    for i in range(len(scene) - 1):
        est = estimate_essential(scene.read_image(i), scene.read_image(i + 1), scene.K)
        assert est.status == STATUS_OK, (i, est)
        T = gt_pose(scene, i, i + 1)
        assert rotation_error_deg(est.R, T[:3, :3]) < 0.5
        assert direction_error_deg(est.t, T[:3, 3]) < 5.0
        x_t, x_s, depth, _ = correspondences(scene, i)
        surface = depth > 0  # sky has no parallax to test
        r_five = np.abs(np.einsum("ni,ij,nj->n", x_s, est.E, x_t))[surface]
        E_gt = skew(T[:3, 3] / np.linalg.norm(T[:3, 3])) @ T[:3, :3]
        E_gt *= np.sqrt(2) / np.linalg.norm(E_gt)
        r_gt = np.abs(np.einsum("ni,ij,nj->n", x_s, E_gt, x_t))[surface]
        assert np.median(r_gt) < 1e-6  # the flow is exact
        # Near zero: median well under half a pixel (in normalised units, 0.5 / f).
        print(f"pair {i}: median five-point residual {np.median(r_five) * f:.3f} px-equivalent")
        assert np.median(r_five) < 0.5 / f, (i, np.median(r_five) * f)


def test_pairs_without_camera_motion_are_flagged_degenerate(static_scene, tmp_path):
    """A camera standing still (the same frame three times, as at a red light): never a confident E."""
    still = tmp_path / "still"
    still.mkdir()
    shutil.copy(static_scene.path / "cam.txt", still / "cam.txt")
    for k in range(3):
        shutil.copy(static_scene.image_paths[2], still / f"{k:06d}.png")
    scene = load_scene(still)
    estimates, warnings = compute_pairs(scene, [(1, 0), (1, 2)])
    assert not warnings
    for est in estimates:
        assert est.status == STATUS_DEGENERATE
        assert np.all(est.E == 0)


def test_moving_objects_across_epipolar_lines_stand_out(moving_scene):
    """ROC AUC >= 0.85 of the five-point residual: pixels of objects that move across the epipolar
    lines (positives) against static pixels (negatives), over all consecutive pairs of the scene."""
    scene = moving_scene
    f = float(np.sqrt(scene.K[0, 0] * scene.K[1, 1]))
    scores, labels, along = [], [], 0
    for i in range(len(scene) - 1):
        est = estimate_essential(scene.read_image(i), scene.read_image(i + 1), scene.K)
        assert est.status == STATUS_OK
        x_t, x_s, depth, motion = correspondences(scene, i)
        residual = np.abs(np.einsum("ni,ij,nj->n", x_s, est.E, x_t))
        T = gt_pose(scene, i, i + 1)
        lines = x_t @ (skew(T[:3, 3]) @ T[:3, :3]).T  # true epipolar lines in the source
        dist_px = np.abs((x_s * lines).sum(1)) / np.linalg.norm(lines[:, :2], axis=1) * f
        positive = np.zeros_like(motion, dtype=bool)
        for k in np.unique(motion[motion > 0]):
            obj = motion == k
            if np.median(dist_px[obj]) > 1.5:
                positive |= obj
            else:
                along += 1  # moves along its epipolar lines: indistinguishable, left out
        static = (motion == 0) & (depth > 0)
        keep = static | positive
        scores.append(residual[keep])
        labels.append(positive[keep])
    labels = np.concatenate(labels)
    assert labels.sum() > 500, "the scene should have objects moving across the epipolar lines"
    assert along > 0, "and some moving along them"
    auc = roc_auc(np.concatenate(scores), labels)
    print(
        f"moving-object ROC AUC {auc:.3f} ({int(labels.sum())} positive pixels, "
        f"{along} along-the-line objects left out)"
    )
    assert auc >= 0.85, auc
