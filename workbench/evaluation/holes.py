"""Depth on moving objects: abs rel on moving vs static pixels, and the hole rate.

Objects that move with the camera have no parallax, so a self-supervised depth net explains them
best as infinitely far: "holes" (monodepth2, section 3.3). Per image, under the depth protocol of
workbench.depth_metrics (resize to the ground truth, valid pixels, one median scale
``median(gt) / median(pred)`` over all valid pixels, static and moving alike):

- ``abs_rel_moving`` / ``abs_rel_static``: mean ``|pred - gt| / gt`` over the valid moving /
  static pixels, the prediction clamped to ``[min_depth, max_depth]`` as the protocol does;
- ``hole_rate``: the fraction of valid moving pixels whose scaled (unclamped) prediction is more
  than ``HOLE_RATIO`` (1.5) times the true depth.

NaN where a set is empty. :func:`pool_moving_depth` pools images pixel-weighted.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from workbench.depth_metrics import DepthEvalConfig, median_scale, resize_depth, valid_mask

__all__ = ["HOLE_RATIO", "NO_CROP", "MovingDepthResult", "moving_depth_errors", "pool_moving_depth"]

HOLE_RATIO = 1.5
NO_CROP = DepthEvalConfig(crop="none")  # the synthetic world's protocol: no Eigen crop, 80 m cap


@dataclasses.dataclass(frozen=True)
class MovingDepthResult:
    """One image's (or a pool's) depth errors on moving and static pixels (see the module docstring)."""

    abs_rel_moving: float
    abs_rel_static: float
    hole_rate: float
    n_moving: int
    n_static: int
    n_holes: int
    scale: float

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _mean(x: np.ndarray) -> float:
    return float(np.mean(x)) if x.size else float("nan")


def moving_depth_errors(
    gt: np.ndarray,
    pred: np.ndarray,
    moving: np.ndarray,
    cfg: DepthEvalConfig = NO_CROP,
    hole_ratio: float = HOLE_RATIO,
) -> MovingDepthResult:
    """Errors of one prediction on its moving and static pixels.

    gt: (H, W) metres, 0 = none; pred: (h, w) depth (resized to (H, W); +inf allowed: a hole);
    moving: (H, W) bool (e.g. ``motion > 0``, or the pixels of one motion class). The static
    pixels are the valid ones not in `moving`.
    """
    gt = np.asarray(gt)
    moving = np.asarray(moving, bool)
    if moving.shape != gt.shape:
        raise ValueError(f"moving mask {moving.shape} differs from the ground truth {gt.shape}")
    pred_full = resize_depth(np.asarray(pred), gt.shape)
    valid = valid_mask(gt, cfg) & ~np.isnan(pred_full)
    g = gt.astype(np.float64)
    p = pred_full.astype(np.float64)
    scale = 1.0
    if cfg.median_scaling and valid.any():
        scale = median_scale(g[valid], p[valid])
    p = p * scale
    rel = np.abs(np.clip(p, cfg.min_depth, cfg.max_depth) - g) / np.where(valid, g, 1.0)
    mov, sta = valid & moving, valid & ~moving
    holes = int((p[mov] > hole_ratio * g[mov]).sum())
    n_mov = int(mov.sum())
    return MovingDepthResult(
        abs_rel_moving=_mean(rel[mov]),
        abs_rel_static=_mean(rel[sta]),
        hole_rate=holes / n_mov if n_mov else float("nan"),
        n_moving=n_mov,
        n_static=int(sta.sum()),
        n_holes=holes,
        scale=scale,
    )


def pool_moving_depth(results: Sequence[MovingDepthResult]) -> MovingDepthResult:
    """Pixel-weighted pool of several images' results (scale: the median of theirs)."""

    def weighted(key: str, count: str) -> float:
        n = sum(getattr(r, count) for r in results)
        total = sum(getattr(r, key) * getattr(r, count) for r in results if getattr(r, count))
        return total / n if n else float("nan")

    n_mov = sum(r.n_moving for r in results)
    holes = sum(r.n_holes for r in results)
    return MovingDepthResult(
        abs_rel_moving=weighted("abs_rel_moving", "n_moving"),
        abs_rel_static=weighted("abs_rel_static", "n_static"),
        hole_rate=holes / n_mov if n_mov else float("nan"),
        n_moving=n_mov,
        n_static=sum(r.n_static for r in results),
        n_holes=holes,
        scale=float(np.median([r.scale for r in results])) if results else float("nan"),
    )
