"""Pose evaluation: snippet ATE and ATDE (method.md section 6).

Snippet ATE. Every pose of an n-frame snippet is expressed relative to the snippet's first
frame; the predicted positions are shifted so that the first ones coincide, one scale
``s = sum(gt . pred) / sum(pred . pred)`` is fitted over the snippet, and

- ``ate`` (SfMLearner's number, reported for comparability): ``sqrt(sum_i ||s pred_i - gt_i||^2) / n``
  (not an RMSE: the square root is of the sum, and the first pose always has zero error),
- ``ate_rmse`` (the true RMSE): ``sqrt(sum_i ||s pred_i - gt_i||^2 / n)``.

ATDE. For each (target, source) pair, the angle in radians between the predicted and the true
translation direction of ``T_src_tgt``, with no scale; the same for the five-point algorithm.

Predicted snippets come as SfMLearner's ``T_first_i`` (camera i to the snippet's first camera);
their files are read and written by :mod:`workbench.evaluation.predictions`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from workbench.geometry_np import invert_pose, src_tgt_from_snippet

__all__ = [
    "snippet_positions",
    "snippet_ate",
    "translation_angle",
    "SnippetResult",
    "evaluate_snippet",
    "summarize",
    "chain_snippets",
]


def snippet_positions(T_world_cam: np.ndarray) -> np.ndarray:
    """Positions of a snippet's cameras in the first camera's frame.

    T_world_cam: (n, 4, 4) camera-to-world (or camera-to-anything) -> (n, 3); row 0 is zero.
    """
    T_first = invert_pose(T_world_cam[0])[None] @ T_world_cam
    return T_first[:, :3, 3]


def snippet_ate(gt_xyz: np.ndarray, pred_xyz: np.ndarray) -> tuple[float, float, float]:
    """gt_xyz, pred_xyz: (n, 3) positions relative to the first frame -> (ate, ate_rmse, scale).

    The predicted first position is moved onto the true one, one least-squares scale is fitted,
    then ``ate = sqrt(sum e^2) / n`` (SfMLearner) and ``ate_rmse = sqrt(sum e^2 / n)``.
    """
    gt = np.asarray(gt_xyz, dtype=np.float64)
    pred = np.asarray(pred_xyz, dtype=np.float64)
    if gt.shape != pred.shape or gt.ndim != 2 or gt.shape[1] != 3:
        raise ValueError(f"gt and pred must both be (n, 3), got {gt.shape} and {pred.shape}")
    pred = pred + (gt[0] - pred[0])[None]
    denom = float(np.sum(pred**2))
    scale = float(np.sum(gt * pred) / denom) if denom > 0 else 0.0
    sq = float(np.sum((scale * pred - gt) ** 2))
    n = gt.shape[0]
    return float(np.sqrt(sq) / n), float(np.sqrt(sq / n)), scale


def translation_angle(t_pred: np.ndarray, t_gt: np.ndarray) -> np.ndarray:
    """Angle (radians, in [0, pi]) between translation directions. t_pred, t_gt: (..., 3) -> (...).
    NaN where either vector is zero (no direction)."""
    a = np.asarray(t_pred, dtype=np.float64)
    b = np.asarray(t_gt, dtype=np.float64)
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(a * b, -1) / (na * nb)
    ang = np.arccos(np.clip(cos, -1.0, 1.0))
    return np.where((na > 0) & (nb > 0), ang, np.nan)


@dataclasses.dataclass(frozen=True)
class SnippetResult:
    """One snippet: its scene and frames (first..last), the target's position in it, and the numbers.

    atde: per source (n-1,) radians for the network (NaN where not predicted);
    atde_five_point: per source, NaN where the five-point algorithm gave nothing usable.
    """

    scene: str
    frames: tuple[int, ...]
    target_index: int
    ate: float
    ate_rmse: float
    scale: float
    atde: tuple[float, ...]
    atde_five_point: tuple[float, ...]

    def to_json(self) -> dict:
        def clean(v):
            return None if not np.isfinite(v) else float(v)

        return {
            "scene": self.scene,
            "frames": list(self.frames),
            "target_index": self.target_index,
            "ate": clean(self.ate),
            "ate_rmse": clean(self.ate_rmse),
            "scale": clean(self.scale),
            "atde": [clean(v) for v in self.atde],
            "atde_five_point": [clean(v) for v in self.atde_five_point],
        }


def evaluate_snippet(
    scene: str,
    frames: Sequence[int],
    T_world_gt: np.ndarray,
    T_first_pred: np.ndarray | None,
    target_index: int,
    five_point_t: np.ndarray | None = None,
) -> SnippetResult:
    """Score one snippet.

    T_world_gt: (n, 4, 4) true camera-to-world poses; T_first_pred: (n, 4, 4) predicted poses
    relative to the first frame, or None (five-point only); five_point_t: (n-1, 3) the five-point
    T_src_tgt translations per source (NaN rows where unusable), or None.
    """
    n = len(frames)
    if T_world_gt.shape != (n, 4, 4):
        raise ValueError(f"T_world_gt must be ({n}, 4, 4), got {T_world_gt.shape}")
    gt_src_tgt = src_tgt_from_snippet(invert_pose(T_world_gt[0])[None] @ T_world_gt, target_index)
    nan = np.full(n - 1, np.nan)
    if T_first_pred is not None:
        if T_first_pred.shape != (n, 4, 4):
            raise ValueError(f"T_first_pred must be ({n}, 4, 4), got {T_first_pred.shape}")
        ate, rmse, scale = snippet_ate(snippet_positions(T_world_gt), T_first_pred[:, :3, 3])
        pred_src_tgt = src_tgt_from_snippet(T_first_pred, target_index)
        atde = translation_angle(pred_src_tgt[:, :3, 3], gt_src_tgt[:, :3, 3])
    else:
        ate = rmse = scale = float("nan")
        atde = nan
    fp = nan if five_point_t is None else translation_angle(five_point_t, gt_src_tgt[:, :3, 3])
    return SnippetResult(
        scene=scene,
        frames=tuple(int(f) for f in frames),
        target_index=target_index,
        ate=ate,
        ate_rmse=rmse,
        scale=scale,
        atde=tuple(float(v) for v in atde),
        atde_five_point=tuple(float(v) for v in fp),
    )


def _nanmean(values: list[float]) -> float | None:
    v = np.array(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else None


def _nanstd(values: list[float]) -> float | None:
    v = np.array(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.std()) if v.size else None


def summarize(results: Sequence[SnippetResult]) -> dict:
    """Means over snippets (ATE, its std, true RMSE) and over pairs (ATDE of network and five-point).
    A mean with nothing to average is None. ``atde_mean`` / ``atde_five_point_mean`` average every
    pair each one has (the five-point algorithm has only its ok pairs); ``atde_common_mean`` /
    ``atde_five_point_common_mean`` average the same pairs, those both have (``n_pairs_common``):
    the comparison to report."""
    atde = [a for r in results for a in r.atde]
    atde_fp = [a for r in results for a in r.atde_five_point]
    both = [(a, b) for a, b in zip(atde, atde_fp, strict=True) if np.isfinite(a) and np.isfinite(b)]
    return {
        "ate_mean": _nanmean([r.ate for r in results]),
        "ate_std": _nanstd([r.ate for r in results]),
        "ate_rmse_mean": _nanmean([r.ate_rmse for r in results]),
        "ate_rmse_std": _nanstd([r.ate_rmse for r in results]),
        "atde_mean": _nanmean(atde),
        "atde_std": _nanstd(atde),
        "atde_five_point_mean": _nanmean(atde_fp),
        "atde_five_point_std": _nanstd(atde_fp),
        "n_snippets": len(results),
        "n_pairs": int(np.isfinite(np.array(atde, dtype=float)).sum()) if atde else 0,
        "n_pairs_five_point": int(np.isfinite(np.array(atde_fp, dtype=float)).sum()) if atde_fp else 0,
        "atde_common_mean": _nanmean([a for a, _ in both]),
        "atde_five_point_common_mean": _nanmean([b for _, b in both]),
        "n_pairs_common": len(both),
    }


def chain_snippets(
    T_first_pred: Sequence[np.ndarray], scales: Sequence[float], T_world_gt0: np.ndarray | None = None
) -> np.ndarray:
    """Chain consecutive snippets (each starting one frame after the previous) into a trajectory.

    T_first_pred: per snippet (n, 4, 4) poses relative to its first frame; scales: each snippet's
    ATE scale (aligns it to the ground truth's metric scale); T_world_gt0: (4, 4) where the chain
    starts (identity if None) -> camera centres (len + 1, 3): the first frame of every snippet,
    then the second frame of the last.
    """
    T = np.eye(4) if T_world_gt0 is None else np.asarray(T_world_gt0, dtype=np.float64).copy()
    out = [T[:3, 3].copy()]
    for Tp, s in zip(T_first_pred, scales, strict=True):
        step = np.array(Tp[1], dtype=np.float64)  # the snippet's second camera in its first camera's frame
        step[:3, 3] *= s if np.isfinite(s) else 1.0
        T = T @ step
        out.append(T[:3, 3].copy())
    return np.stack(out)
