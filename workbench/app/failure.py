"""Per-frame metrics and the failure-case rankings of the app.

Depth metrics follow the Eigen protocol of method.md section 6 per frame (valid ground truth in
(1e-3, cap), prediction median-scaled to the ground truth and clamped to [1e-3, cap]); the
moving-object AUC (how well the weight ``ours`` would give each model's warp separates
moving-object pixels from the rest) comes with the maps of ``workbench.diagnostics``, taken
the way ``sfmwb eval depth --moving`` takes it, and per motion class (across the epipolar
lines, along them, with the camera: each class's movers against the static pixels) where a
synthetic world has ``epipolar/`` ground truth; the point-cloud comparison is
``workbench.evaluation.pointcloud.compare_clouds``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from workbench.data.folders import SceneData
from workbench.diagnostics import MOTION_CLASSES  # across, along, with-camera: auc_by_class's columns

__all__ = [
    "DEPTH_CAP",
    "depth_frame_metrics",
    "frame_metrics",
    "RankedFrame",
    "rank_by_error",
    "rank_by_difference",
    "rank_by_auc",
    "rank_by_class_auc",
    "rank_by_hole_rate",
    "RANKINGS",
    "MOTION_RANKINGS",
    "NO_MOTION_MASKS",
    "rank_frames",
]

DEPTH_CAP = 80.0
CLASS_AUC_KEYS = tuple(f"auc_{c}" for c in MOTION_CLASSES)  # auc_across, auc_along, auc_with-camera
METRIC_NAMES = ("abs_rel", "sq_rel", "rmse", "a1", "scale", "auc", *CLASS_AUC_KEYS)


def depth_frame_metrics(pred: np.ndarray, gt: np.ndarray, cap: float = DEPTH_CAP) -> dict[str, float]:
    """pred, gt: (H, W) depth (gt 0 = none) -> abs_rel, sq_rel, rmse, a1 and the median scale
    median(gt)/median(pred), by ``workbench.depth_metrics.evaluate_image`` (no crop: the app
    shows any dataset); NaN where no pixel is valid."""
    from workbench.depth_metrics import DepthEvalConfig, evaluate_image

    pred = np.asarray(pred, np.float32)
    ok = np.isfinite(pred) & (pred > 0)
    nan = {k: float("nan") for k in ("abs_rel", "sq_rel", "rmse", "a1", "scale")}
    if not ok.any():
        return nan
    # pixels without a usable prediction are left out through the ground truth
    gt = np.where(ok, gt, 0.0).astype(np.float32)
    pred = np.where(ok, pred, 1.0)
    r = evaluate_image(gt, pred, DepthEvalConfig(max_depth=cap, crop="none"))
    if r is None:
        return nan
    return {
        "abs_rel": r.metrics["abs_rel"],
        "sq_rel": r.metrics["sq_rel"],
        "rmse": r.metrics["rmse"],
        "a1": r.metrics["a1"],
        "scale": r.scale,
    }


def frame_metrics(
    scene: SceneData,
    depth: np.ndarray,
    has_depth: np.ndarray,
    auc: np.ndarray | None,
    progress: Callable | None = None,
    auc_by_class: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Every frame's metrics of one model on one scene.

    depth: (N, H, W), has_depth: (N,) bool, auc: (N,) moving-object AUCs (workbench.app.scene_maps,
    taken from the diagnostics) or None, auc_by_class: (N, 3) the same per motion class
    (``SceneMaps.auc_by_class``) or None
    -> dict of (N,) float64 arrays (METRIC_NAMES: auc_across, auc_along, auc_with-camera from the
    columns of auc_by_class), NaN where there is no ground truth or prediction.
    """
    n = len(scene)
    out = {k: np.full(n, np.nan) for k in METRIC_NAMES}
    if auc is not None:
        out["auc"] = np.asarray(auc, np.float64).copy()
    if auc_by_class is not None:
        by_class = np.asarray(auc_by_class, np.float64)
        for j, key in enumerate(CLASS_AUC_KEYS):
            out[key] = by_class[:, j].copy()
    if not scene.has_depth:
        return out
    bar = progress(f"per-frame metrics {scene.name}", n) if progress else None
    for i in range(n):
        if has_depth[i] and scene.depth_path(i).is_file():
            for k, v in depth_frame_metrics(np.asarray(depth[i]), scene.read_depth(i)).items():
                out[k][i] = v
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    return out


@dataclasses.dataclass(frozen=True)
class RankedFrame:
    frame: int
    value: float
    label: str


def _ranked(values: np.ndarray, descending: bool, top: int, fmt: str) -> list[RankedFrame]:
    idx = np.flatnonzero(np.isfinite(values))
    order = idx[np.argsort(values[idx], kind="stable")]
    if descending:
        order = order[::-1]
    return [
        RankedFrame(int(i), float(values[i]), fmt.format(i=int(i), v=float(values[i]))) for i in order[:top]
    ]


def rank_by_error(
    metrics: dict[str, np.ndarray], metric: str = "abs_rel", top: int = 20
) -> list[RankedFrame]:
    """Frames with the largest error first (for a1, the smallest accuracy first)."""
    higher_is_worse = metric != "a1"
    return _ranked(metrics[metric], higher_is_worse, top, "frame {i}: " + metric + " {v:.3f}")


def rank_by_difference(
    ours: dict[str, np.ndarray],
    theirs: dict[str, np.ndarray],
    metric: str = "abs_rel",
    top: int = 20,
    wins: bool = False,
) -> list[RankedFrame]:
    """Frames where `ours` loses most to `theirs` (largest ours - theirs error) or, with
    `wins`, where it wins most (most negative)."""
    diff = np.asarray(ours[metric]) - np.asarray(theirs[metric])
    if metric == "a1":
        diff = -diff
    return _ranked(diff, not wins, top, "frame {i}: " + metric + " diff {v:+.3f}")


def rank_by_auc(metrics: dict[str, np.ndarray], top: int = 20) -> list[RankedFrame]:
    """Frames where the epipolar weight separates moving objects worst (lowest AUC) first."""
    return _ranked(metrics["auc"], False, top, "frame {i}: moving-object AUC {v:.3f}")


def rank_by_class_auc(metrics: dict[str, np.ndarray], motion_class: str, top: int = 20) -> list[RankedFrame]:
    """Frames where the epipolar weight separates the movers of one motion class (across, along,
    with-camera) from the static pixels worst (lowest AUC) first; none without that metric."""
    values = metrics.get(f"auc_{motion_class}")
    if values is None:
        return []
    fmt = "frame {i}: AUC " + motion_class + " {v:.3f}"
    return _ranked(np.asarray(values, np.float64), False, top, fmt)


def rank_by_hole_rate(metrics: dict[str, np.ndarray], top: int = 20) -> list[RankedFrame]:
    """Frames with the most holes first: the fraction of moving pixels whose median-scaled depth is
    over 1.5x the truth (``hole_rate``, from an eval report's ``moving.depth.per_frame``)."""
    values = metrics.get("hole_rate")
    if values is None:
        return []
    return _ranked(np.asarray(values, np.float64), True, top, "frame {i}: hole rate {v:.3f}")


CLASS_RANKINGS = {  # ranking -> motion class (MOTION_CLASSES)
    "lowest AUC: across the lines": "across",
    "lowest AUC: along the lines": "along",
    "lowest AUC: with the camera": "with-camera",
}
RANKINGS = (
    "largest error",
    "loses most to",
    "wins most over",
    "lowest moving-object AUC",
    *CLASS_RANKINGS,
    "highest hole rate",
)
MOTION_RANKINGS = ("lowest moving-object AUC", *CLASS_RANKINGS, "highest hole rate")
"""The rankings that need ground-truth motion masks (an AUC of moving pixels, or holes in them)."""
NO_MOTION_MASKS = "no motion masks in this dataset"
"""What the app says wherever a value needs motion masks the dataset lacks (a real drive)."""


def rank_frames(
    ranking: str, pa, pb, name_a: str, name_b: str, top: int, has_motion: bool = True
) -> tuple[list[RankedFrame], str]:
    """The failure panel's list: `ranking` (one of RANKINGS) of model a's ScenePredictions `pa`
    (against model b's `pb`, None where there is none or it is a itself) -> (ranked frames, a
    markdown note saying what is ranked or why nothing is). has_motion: whether the dataset has
    motion masks; without them the MOTION_RANKINGS rank nothing and say so (whatever values a
    report or cache holds: an AUC without moving pixels means nothing)."""
    if pa is None:
        return [], "_no predictions of this model for this sequence_"
    if ranking in MOTION_RANKINGS and not has_motion:
        return [], f"_{NO_MOTION_MASKS}: nothing to rank by {ranking.split(':')[0]}_"
    if ranking == "largest error":
        ranked, note = rank_by_error(pa.metrics, top=top), ""
    elif ranking in ("loses most to", "wins most over"):
        if pb is None:
            return [], "_choose two different models_"
        ranked = rank_by_difference(pa.metrics, pb.metrics, top=top, wins=ranking == "wins most over")
        note = f"abs rel of **{name_a}** minus **{name_b}**"
    elif ranking in CLASS_RANKINGS:
        cls = CLASS_RANKINGS[ranking]
        ranked = rank_by_class_auc(pa.metrics, cls, top=top)
        if ranked:
            note = ""
        elif pa.maps is not None and pa.maps.auc_by_class is not None:
            note = f"_no frame of this sequence has {cls} movers (and static pixels) with a valid warp_"
        else:
            note = "_no motion classes (needs a synthetic world with epipolar/ ground truth)_"
    elif ranking == "highest hole rate":
        ranked = rank_by_hole_rate(pa.metrics, top=top)
        note = "" if ranked else "_no hole rate (needs `--eval` with an `sfmwb eval depth --moving` report)_"
    else:
        ranked = rank_by_auc(pa.metrics, top=top)
        note = "" if ranked else "_no moving-object AUC (needs ground-truth motion masks and a five-point E)_"
    return ranked, note or ("" if ranked else "_no ground truth to rank by_")


def cloud_metrics(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """Chamfer and ICP RMSE (metres) of a predicted cloud against the ground-truth cloud of the
    same frame, both (M, 3) in the camera frame, as ``sfmwb eval`` computes them."""
    from workbench.evaluation.pointcloud import compare_clouds

    return compare_clouds(np.asarray(pred, np.float64), np.asarray(gt, np.float64))
