"""Predictions made from a dataset's ground truth (perturbed), in SfMLearner's format
(:mod:`workbench.evaluation.predictions`): models for the app's tests and its benchmark where
there is no trained one. The perturbation is seeded: the same call writes the same files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.atomic import atomic_directory
from workbench.data.folders import list_scenes
from workbench.data.snippets import snippet_targets, source_offsets
from workbench.evaluation.predictions import format_snippet
from workbench.geometry_np import snippet_from_src_tgt

__all__ = ["write_predictions_from_gt"]


def write_predictions_from_gt(
    data: Path,
    out: Path,
    depth_noise: float = 0.1,
    pose_noise: float = 0.01,
    scale: float = 0.3,
    seed: int = 0,
    length: int = 3,
    stride: int = 1,
    blob: bool = True,
) -> Path:
    """Write ``out/depth.npy``, ``frames.txt`` and ``poses/<scene>/%06d.txt`` for every scene of
    `data`: depth = gt * scale * (1 + noise), smooth multiplicative noise of relative size
    `depth_noise` (plus, with `blob`, one wrong blob per frame so failure cases differ), poses =
    ground-truth snippet poses with translation noise of relative size `pose_noise`, scaled by
    `scale` (monocular predictions are up to scale)."""
    import cv2
    import torch

    from workbench.geometry import euler_to_rotation, relative_pose

    rng = np.random.default_rng(seed)
    depths, rows = [], []
    offsets = source_offsets(length, stride)
    with atomic_directory(out, overwrite=True) as tmp:
        for scene in list_scenes(data):
            n = len(scene)
            for i in range(n):
                gt = scene.read_depth(i)
                H, W = gt.shape
                noise = cv2.resize(
                    rng.normal(0, depth_noise, (H // 8 + 1, W // 8 + 1)).astype(np.float32), (W, H)
                )
                d = np.where(gt > 0, gt, 80.0) * scale * np.exp(noise)
                if blob:
                    cy, cx = rng.integers(0, H), rng.integers(0, W)
                    yy, xx = np.mgrid[0:H, 0:W]
                    r = max(H, W) * rng.uniform(0.05, 0.2)
                    d = d * (
                        1 + rng.uniform(0.2, 1.0) * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * r * r))
                    )
                depths.append(d.astype(np.float32))
                rows.append(f"{scene.name} {scene.frame_stem(i)}\n")
            if scene.poses is None:
                continue
            P = torch.as_tensor(scene.poses)
            for t in snippet_targets(n, length, stride):
                T = np.stack([relative_pose(P[t], P[t + o]).numpy() for o in offsets])  # (S, 4, 4) T_src_tgt
                T[:, :3, 3] = T[:, :3, 3] * scale * (1 + rng.normal(0, pose_noise, (len(offsets), 1)))
                # a small rotation error, so that warps leave the epipolar lines a little
                T[:, :3, :3] = (
                    euler_to_rotation(
                        torch.as_tensor(rng.normal(0, pose_noise * 0.05, (len(offsets), 3)))
                    ).numpy()
                    @ T[:, :3, :3]
                )
                T_first = snippet_from_src_tgt(T)  # (L, 4, 4) T_first_i
                first = t + offsets[0]
                pdir = tmp / "poses" / scene.name
                pdir.mkdir(parents=True, exist_ok=True)
                stamps = [k * stride * 0.1 for k in range(len(T_first))]
                (pdir / f"{scene.frame_stem(first)}.txt").write_text(format_snippet(stamps, T_first))
        np.save(tmp / "depth.npy", np.stack(depths))
        (tmp / "frames.txt").write_text("".join(rows))
    return out
