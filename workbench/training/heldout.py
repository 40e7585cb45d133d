"""Held-out depth score during training: median-scaled depth metrics on ground-truth depth.

The number the learning studies compare (docs/results.md): every frame with a depth file (or
``max_frames`` evenly spaced ones; frames without one, e.g. between velodyne scans, are skipped
and not counted in ``images``) of the held-out scenes, the network's scale-0 depth resized to the ground
truth, median-scaled, ``0 < gt < 80`` m, no crop (a synthetic world has no car bonnet or sky
band to crop). The trainer's validation reports it when the val scenes carry ``depth/``;
benchmarks/learning.py and scripts/objective_study.py read it from there.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

__all__ = ["heldout_depth_score", "scenes_with_depth", "constant_depth_score"]


def scenes_with_depth(scenes: Sequence[Any]) -> list[Any]:
    """The scenes (workbench.data.folders.SceneData) that have ground-truth depth."""
    return [sc for sc in scenes if sc.has_depth]


def _frames(scenes: Sequence[Any], max_frames: int) -> list[tuple[Any, int]]:
    """(scene, frame) of every frame with a depth file (real sensors read a subset of frames),
    or `max_frames` evenly spaced ones of them."""
    items = [(sc, i) for sc in scenes for i in sc.depth_frames]
    if max_frames and len(items) > max_frames:
        keep = np.linspace(0, len(items) - 1, max_frames).round().astype(int)
        items = [items[k] for k in keep]
    return items


@torch.no_grad()
def heldout_depth_score(
    depth_net: torch.nn.Module,
    scenes: Sequence[Any],
    height: int,
    width: int,
    device: torch.device,
    max_frames: int = 0,
    batch_size: int = 8,
) -> dict[str, float]:
    """Score `depth_net` (in eval mode for the call) on the frames of `scenes`.

    -> {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3", "images", "disp_min",
    "disp_max"} (disparity range of the raw scale-0 output over the frames); {} when no frame
    has a valid ground-truth pixel.
    """
    from models.image_tensors import images_to_tensor
    from workbench.depth_metrics import DepthEvalConfig, evaluate_image, mean_metrics

    cfg = DepthEvalConfig(crop="none", max_depth=80.0)
    items = _frames(scenes, max_frames)
    was_training = depth_net.training
    depth_net.eval()
    results, lo, hi = [], float("inf"), float("-inf")
    try:
        for k in range(0, len(items), batch_size):
            chunk = items[k : k + batch_size]
            x = images_to_tensor([sc.read_image(i) for sc, i in chunk], height, width).to(device)
            disp = depth_net(x)[0][:, 0].float().cpu().numpy()  # (b, h, w)
            lo, hi = min(lo, float(disp.min())), max(hi, float(disp.max()))
            for (sc, i), d in zip(chunk, disp, strict=True):
                r = evaluate_image(sc.read_depth(i), 1.0 / np.maximum(d, 1e-6), cfg)
                if r is not None:
                    results.append(r)
    finally:
        depth_net.train(was_training)
    if not results:
        return {}
    return {**mean_metrics(results), "images": len(results), "disp_min": lo, "disp_max": hi}


def constant_depth_score(scenes: Sequence[Any]) -> float:
    """Abs rel of a constant depth on every frame of `scenes`, scored as heldout_depth_score
    scores a network (median scaling makes the constant's value irrelevant): the reference a
    learning curve is read against."""
    from workbench.depth_metrics import DepthEvalConfig, evaluate_image, mean_metrics

    cfg = DepthEvalConfig(crop="none", max_depth=80.0)
    res = [evaluate_image(sc.read_depth(i), np.ones((8, 8)), cfg) for sc in scenes for i in sc.depth_frames]
    return mean_metrics([r for r in res if r is not None])["abs_rel"]
