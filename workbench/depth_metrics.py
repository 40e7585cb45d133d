"""Depth metrics under the Eigen protocol (method.md section 6).

Per image: the prediction is resized to the ground truth's size (bilinear), the valid pixels
are those with ``min_depth < gt < max_depth`` inside the crop, the prediction is scaled by
``median(gt) / median(pred)`` over them, clamped to ``[min_depth, max_depth]``, and the seven
metrics are computed there. The means over images are the reported numbers.

The clamp's upper bound is the cap: 80 m for the main table, 50 m for the capped one, as
SfMLearner's evaluation does (with the 80 m cap this is method.md's ``[1e-3, 80]``).

The Eigen crop, as fractions of the ground truth's height H and width W: rows
``[0.40810811 H, 0.99189189 H)``, columns ``[0.03594771 W, 0.96405229 W)``, each bound truncated
to an integer (monodepth2's ``astype(int32)``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

__all__ = [
    "METRIC_KEYS",
    "METRIC_TITLES",
    "EIGEN_CROP",
    "MIN_DEPTH",
    "DepthEvalConfig",
    "eigen_crop_mask",
    "valid_mask",
    "resize_depth",
    "compute_errors",
    "median_scale",
    "ImageDepthResult",
    "evaluate_image",
    "mean_metrics",
    "check_prediction",
]

# The paper's column order (Table 2).
METRIC_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
METRIC_TITLES = ("abs rel", "sq rel", "RMSE", "RMSE log", "d<1.25", "d<1.25^2", "d<1.25^3")
EIGEN_CROP = (0.40810811, 0.99189189, 0.03594771, 0.96405229)  # top, bottom, left, right fractions
MIN_DEPTH = 1e-3


@dataclasses.dataclass(frozen=True)
class DepthEvalConfig:
    """How one depth evaluation is run."""

    max_depth: float = 80.0
    """cap: ground truth at or beyond it is left out, predictions are clamped to it (80 or 50)."""
    min_depth: float = MIN_DEPTH
    """ground truth at or below it is left out; predictions are clamped up to it."""
    crop: str = "eigen"
    """'eigen' (KITTI) or 'none' (synthetic, TUM)."""
    median_scaling: bool = True
    """scale each prediction by median(gt) / median(pred) over the valid pixels."""


def eigen_crop_mask(height: int, width: int) -> np.ndarray:
    """(H, W) bool, True inside the Eigen crop."""
    top, bottom, left, right = EIGEN_CROP
    r0, r1 = int(top * height), int(bottom * height)
    c0, c1 = int(left * width), int(right * width)
    mask = np.zeros((height, width), dtype=bool)
    mask[r0:r1, c0:c1] = True
    return mask


def valid_mask(gt: np.ndarray, cfg: DepthEvalConfig) -> np.ndarray:
    """(H, W) bool: min_depth < gt < max_depth, inside the crop."""
    mask = (gt > cfg.min_depth) & (gt < cfg.max_depth)
    if cfg.crop == "eigen":
        mask &= eigen_crop_mask(*gt.shape)
    elif cfg.crop != "none":
        raise ValueError(f"crop must be 'eigen' or 'none', got {cfg.crop!r}")
    return mask


def resize_depth(pred: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Bilinear resize (half-pixel aligned, OpenCV) of pred (h, w) to size (H, W) -> (H, W) float32."""
    import cv2

    H, W = size
    if pred.shape == (H, W):
        return pred.astype(np.float32, copy=True)
    return cv2.resize(pred.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)


def compute_errors(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """The seven metrics over matching 1-D arrays of positive depths gt (N,), pred (N,)."""
    gt = np.asarray(gt, dtype=np.float64)
    pred = np.asarray(pred, dtype=np.float64)
    thresh = np.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return {
        "abs_rel": float(np.mean(np.abs(diff) / gt)),
        "sq_rel": float(np.mean(diff**2 / gt)),
        "rmse": float(np.sqrt(np.mean(diff**2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25**2)),
        "a3": float(np.mean(thresh < 1.25**3)),
    }


@dataclasses.dataclass(frozen=True)
class ImageDepthResult:
    """Metrics of one image; `scale` is the median-scaling ratio, `n_valid` the pixels scored."""

    metrics: dict[str, float]
    scale: float
    n_valid: int


def check_prediction(pred: np.ndarray, where: str) -> None:
    """Raise WorkbenchError unless pred is finite and positive everywhere (depth, not disparity)."""
    from workbench.errors import WorkbenchError

    if not np.all(np.isfinite(pred)):
        raise WorkbenchError(f"{where}: prediction holds NaN or infinite values")
    if np.any(pred <= 0):
        raise WorkbenchError(
            f"{where}: prediction holds zero or negative depths (expected depth in metres > 0)"
        )


def median_scale(gt: np.ndarray, pred: np.ndarray) -> float:
    """gt, pred: (N,) depths of the same valid pixels -> ``median(gt) / median(pred)``, the one
    scale a monocular prediction is given before it is scored."""
    return float(np.median(gt) / np.median(pred))


def evaluate_image(
    gt: np.ndarray, pred: np.ndarray, cfg: DepthEvalConfig = DepthEvalConfig()
) -> ImageDepthResult | None:
    """Score one prediction against its ground truth.

    gt: (H, W) metres, 0 = none; pred: (h, w) depth, resized to (H, W) -> result, or None when
    no ground-truth pixel is valid (the image is skipped and counted by the caller).
    """
    pred_full = resize_depth(pred, gt.shape)
    mask = valid_mask(gt, cfg)
    n = int(mask.sum())
    if n == 0:
        return None
    g = gt[mask].astype(np.float64)
    p = pred_full[mask].astype(np.float64)
    scale = 1.0
    if cfg.median_scaling:
        scale = median_scale(g, p)
        p = p * scale
    p = np.clip(p, cfg.min_depth, cfg.max_depth)
    return ImageDepthResult(metrics=compute_errors(g, p), scale=scale, n_valid=n)


def mean_metrics(results: Sequence[ImageDepthResult]) -> dict[str, float]:
    """Average each metric over images."""
    if not results:
        raise ValueError("no images to average")
    return {k: float(np.mean([r.metrics[k] for r in results])) for k in METRIC_KEYS}
