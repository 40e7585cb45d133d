"""Where in the image a depth map is wrong: its error in the left, centre and right third of the
columns, after one median scaling over the whole frame (``scripts/depth_by_image_third.py``).

A frame is scored as ``sfmwb eval depth`` scores it, without the crop: readings up to 80 m, the
prediction median-scaled over all of them and clamped to the cap. A ratio above 1 in a third
means that part of the scene is put too far relative to the rest of the frame.
"""

from __future__ import annotations

import numpy as np

from workbench.depth_metrics import DepthEvalConfig, compute_errors, median_scale, resize_depth, valid_mask
from workbench.errors import WorkbenchError

__all__ = ["THIRDS", "EVAL", "third_errors"]

THIRDS = ("left", "centre", "right")
# as `sfmwb eval depth` scores a frame (80 m cap, predictions clamped to it), without the crop
EVAL = DepthEvalConfig(max_depth=80.0, crop="none")


def third_errors(pred: np.ndarray, gt: np.ndarray) -> dict[str, dict[str, float]]:
    """pred (h, w) depth, resized to gt (H, W) metres (0 = no reading) -> per third of the columns
    {abs_rel, ratio (median of scaled pred / gt), n} after median scaling over the whole frame.
    A third without a reading is left out; WorkbenchError where the frame has none."""
    valid = valid_mask(gt, EVAL)
    if not valid.any():
        raise WorkbenchError("a depth file with no reading up to 80 m")
    pred = resize_depth(pred, gt.shape).astype(np.float64)
    scaled = np.clip(pred * median_scale(gt[valid], pred[valid]), EVAL.min_depth, EVAL.max_depth)
    W = gt.shape[1]
    out = {}
    for k, name in enumerate(THIRDS):
        m = valid.copy()
        m[:, : k * W // 3] = False
        m[:, (k + 1) * W // 3 :] = False
        if m.any():
            out[name] = {
                "abs_rel": compute_errors(gt[m], scaled[m])["abs_rel"],
                "ratio": float(np.median(scaled[m] / gt[m])),
                "n": int(m.sum()),
            }
    return out
