"""Ground truth of what an epipolar test can see (``<scene>/epipolar/``, beside ``motion/``).

For a target frame i and a source j = i +- 1, every pixel's true correspondence is
``p_s = p_t + flow`` (the ground-truth flow: rendered depth, ground-truth poses and, on a moving
object, the object's own motion). Its **epipolar distance** is the distance in pixels of p_s
from the true epipolar line ``l = F p_t`` in the source, ``F = K^-T E K^-1``,
``E = [t]x R`` of the ground-truth ``T_src_tgt``:

    distance = |l . p_s| / sqrt(l_1^2 + l_2^2)

It is ~0 for every static pixel (float error) and, on a moving object, the part of its image
motion that no epipolar test (five-point, Sampson, the paper's weight) can ever explain by depth.

Each moving object seen in frame i gets a **motion class** from the medians over its pixels:

- ``across`` (1): median epipolar distance above ``ACROSS_PX`` (1 px): an epipolar test can see it;
- ``with-camera`` (3): otherwise, when its median motion relative to a point at infinity,
  ``|p_s - H p_t|`` with ``H = K R K^-1`` (the rotation-only image motion), is below
  ``INFINITY_PX`` (0.5 px): it moves with the camera, and looks like the sky (a "hole" in
  self-supervised depth);
- ``along`` (2): otherwise: it moves along its epipolar lines, indistinguishable from a static
  object at another depth;
- ``none`` (0): the camera did not move between the two frames (|t| < ``MIN_BASELINE_M``): there
  is no epipolar geometry; distances are NaN.

File ``epipolar/%06d_{next,prev}.npz`` (frame i, source i+1 / i-1; absent where the flow is):
``distance (H, W) float32`` (NaN where the flow is NaN or there is no baseline), ``ids (M,)
int32`` moving-object ids (as in ``motion/``) seen in frame i, ``classes (M,) int8``,
``median_distance (M,) float32``, ``median_infinity (M,) float32`` (px), ``pixels (M,) int32``.
Read with :meth:`workbench.data.folders.SceneData.read_epipolar`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from workbench.atomic import load_npz_arrays
from workbench.errors import WorkbenchError
from workbench.geometry_np import essential_from_pose, fundamental_from_essential, pixel_grid

__all__ = [
    "ACROSS_PX",
    "INFINITY_PX",
    "MIN_BASELINE_M",
    "CLASS_NONE",
    "CLASS_ACROSS",
    "CLASS_ALONG",
    "CLASS_WITH_CAMERA",
    "CLASS_NAMES",
    "EpipolarTruth",
    "compute_epipolar_truth",
    "write_epipolar_truth",
    "read_epipolar_truth",
]

ACROSS_PX = 1.0
INFINITY_PX = 0.5
MIN_BASELINE_M = 1e-3

CLASS_NONE, CLASS_ACROSS, CLASS_ALONG, CLASS_WITH_CAMERA = 0, 1, 2, 3
CLASS_NAMES = {0: "none", 1: "across", 2: "along", 3: "with-camera"}
_KEYS = ("distance", "ids", "classes", "median_distance", "median_infinity", "pixels")


@dataclasses.dataclass(frozen=True)
class EpipolarTruth:
    """One (target, source) pair's epipolar ground truth (see the module docstring).

    distance: (H, W) float32 px; ids, classes, median_distance, median_infinity, pixels: (M,)
    """

    distance: np.ndarray
    ids: np.ndarray
    classes: np.ndarray
    median_distance: np.ndarray
    median_infinity: np.ndarray
    pixels: np.ndarray

    def class_of(self, object_id: int) -> int:
        """The class of a moving-object id (CLASS_NONE for one not seen)."""
        hit = np.flatnonzero(self.ids == int(object_id))
        return int(self.classes[hit[0]]) if len(hit) else CLASS_NONE

    def class_map(self, motion: np.ndarray) -> np.ndarray:
        """Per-pixel class of the moving pixels, 0 elsewhere. motion: (H, W) ids -> (H, W) int8."""
        lut = np.zeros(int(max(motion.max(initial=0), self.ids.max(initial=0))) + 1, np.int8)
        lut[self.ids] = self.classes
        return lut[np.asarray(motion, np.int64)]


def compute_epipolar_truth(
    flow: np.ndarray, motion: np.ndarray, T_src_tgt: np.ndarray, K: np.ndarray
) -> EpipolarTruth:
    """The epipolar ground truth of one pair.

    flow: (H, W, 2) float [du, dv] target -> source (NaN allowed); motion: (H, W) moving-object
    ids of the target; T_src_tgt: (4, 4) ground-truth target-to-source pose; K: (3, 3).
    """
    H, W = motion.shape
    if flow.shape != (H, W, 2):
        raise ValueError(f"flow must be ({H}, {W}, 2) like the motion mask, got {flow.shape}")
    T = np.asarray(T_src_tgt, np.float64)
    p_t = pixel_grid(H, W)  # (H, W, 3)
    p_s = p_t.copy()
    p_s[..., :2] += flow
    Hinf = K @ T[:3, :3] @ np.linalg.inv(K)  # image motion of a point at infinity
    q = p_t @ Hinf.T
    infinity = np.linalg.norm(p_s[..., :2] - q[..., :2] / q[..., 2:3], axis=-1)
    if np.linalg.norm(T[:3, 3]) < MIN_BASELINE_M:
        distance = np.full((H, W), np.nan)
    else:
        line = p_t @ fundamental_from_essential(essential_from_pose(T), K).T  # (H, W, 3) in the source
        distance = np.abs((line * p_s).sum(-1)) / np.hypot(line[..., 0], line[..., 1])
    ids, classes, med_d, med_inf, count = [], [], [], [], []
    for k in np.unique(motion[motion > 0]):
        sel = (motion == k) & np.isfinite(infinity)
        if not sel.any():
            continue
        d_k = float(np.median(distance[sel])) if np.isfinite(distance[sel]).any() else float("nan")
        i_k = float(np.median(infinity[sel]))
        if not np.isfinite(d_k):
            cls = CLASS_NONE
        elif d_k > ACROSS_PX:
            cls = CLASS_ACROSS
        elif i_k < INFINITY_PX:
            cls = CLASS_WITH_CAMERA
        else:
            cls = CLASS_ALONG
        ids.append(int(k))
        classes.append(cls)
        med_d.append(d_k)
        med_inf.append(i_k)
        count.append(int(sel.sum()))
    return EpipolarTruth(
        distance.astype(np.float32),
        np.asarray(ids, np.int32),
        np.asarray(classes, np.int8),
        np.asarray(med_d, np.float32),
        np.asarray(med_inf, np.float32),
        np.asarray(count, np.int32),
    )


def write_epipolar_truth(path: Path, truth: EpipolarTruth) -> None:
    """Write one pair's file (the scene writer does, inside the scene's atomic folder)."""
    np.savez(Path(path), **{k: getattr(truth, k) for k in _KEYS})


def read_epipolar_truth(path: Path) -> EpipolarTruth:
    """Read one ``epipolar/*.npz``; WorkbenchError naming the file when it is missing, damaged
    or not such a file."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(
            f"{path}: epipolar ground truth missing (written by `sfmwb synth` beside motion/; "
            "regenerate the dataset)"
        )
    arrays = load_npz_arrays(path, _KEYS, "epipolar ground-truth file")
    M = len(arrays["ids"])
    if arrays["distance"].ndim != 2 or any(arrays[k].shape != (M,) for k in _KEYS[1:]):
        raise WorkbenchError(f"{path}: inconsistent array shapes in epipolar ground truth")
    return EpipolarTruth(**arrays)
