"""Moving objects: ROC AUC of a per-pixel score against the ground-truth motion mask.

Scores (made by ``workbench.diagnostics.maps``, which imports this module): the epipolar weight
``ours`` would give the model's warp, ``exp(min(|p~_s^T E p~_t|, bound))`` (higher = violates
the five-point epipolar geometry = more likely moving), for every variant, averaged over the
snippet's sources where the warp is valid; and SfMLearner's explainability mask inverted
(``1 - mask``, averaged likewise).
Labels: motion id > 0. Pixels where no source gives a valid warp are left out (for the
epipolar score: no source with a five-point E; a frame without one has no AUC).

Reported per frame and overall: ``auc_overall`` pools every scored pixel of every frame into one
ROC; ``auc_frame_mean`` averages the per-frame AUCs over frames that have both classes;
``roc`` is that pooled ROC curve, ``{fpr: [...], tpr: [...]}`` thinned to at most ``ROC_POINTS``
vertices (:func:`roc_curve`; empty lists without both classes), for plots. Per motion class
(:func:`class_against_static`, :func:`class_aucs`): that class's movers against the static
pixels, the other movers left out. The ROC AUC itself is numpy (no scikit-learn): ties get half
credit (the Mann-Whitney U statistic).
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = [
    "ROC_POINTS",
    "roc_auc",
    "roc_curve",
    "roc_auc_and_curve",
    "source_mean",
    "frame_auc",
    "class_against_static",
    "class_aucs",
    "frame_aucs",
    "at_size",
    "MovingAccumulator",
]

ROC_POINTS = 101


def _flat_scores_labels(scores, labels) -> tuple[np.ndarray, np.ndarray, int, int]:
    """scores, labels: any shape, same size -> (scores (N,) float64, labels (N,) bool, positives,
    negatives)."""
    s = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(labels).ravel().astype(bool)
    if s.shape != y.shape:
        raise ValueError(f"scores and labels differ in size: {s.size} vs {y.size}")
    n_pos = int(y.sum())
    return s, y, n_pos, y.size - n_pos


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve of `scores` for binary `labels` (higher score = more positive).

    scores, labels: any shape, same size. Ties get half credit (the Mann-Whitney U statistic,
    computed from average ranks). Returns NaN when one class is empty.
    """
    s, y, n_pos, n_neg = _flat_scores_labels(scores, labels)
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(s, kind="mergesort")
    sorted_s = s[order]
    ranks = np.empty(s.size, dtype=np.float64)
    # Average rank (1-based) over each run of tied scores.
    _, first, counts = np.unique(sorted_s, return_index=True, return_counts=True)
    avg = first + (counts + 1) / 2.0
    ranks[order] = np.repeat(avg, counts)
    u = ranks[y].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


def _vertices(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The full ROC curve (fpr, tpr), one vertex per distinct score from (0, 0) to (1, 1), or None
    where one class is empty."""
    s, y, n_pos, n_neg = _flat_scores_labels(scores, labels)
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(-s, kind="mergesort")
    s_desc, y_desc = s[order], y[order]
    last_of_run = np.r_[s_desc[1:] != s_desc[:-1], True]  # a threshold between distinct scores
    return (
        np.r_[0.0, np.cumsum(~y_desc)[last_of_run] / n_neg],
        np.r_[0.0, np.cumsum(y_desc)[last_of_run] / n_pos],
    )


def _thin(fpr: np.ndarray, tpr: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    # by the length along the curve (fpr + tpr runs 0 to 2 on every ROC), so that vertical and
    # horizontal runs keep vertices alike: the first vertex at or past each even step, and the end
    along = fpr + tpr
    steps = np.searchsorted(along, np.linspace(0.0, 2.0, points - 1)[1:], side="left")
    keep = np.unique(np.r_[0, np.minimum(steps, len(fpr) - 1), len(fpr) - 1])
    return fpr[keep], tpr[keep]


def roc_curve(scores: np.ndarray, labels: np.ndarray, points: int = 101) -> tuple[np.ndarray, np.ndarray]:
    """The ROC curve of `scores` for binary `labels`, thinned for a report or a plot.

    scores, labels: any shape, same size -> (fpr, tpr), each (<= points,) float64 from (0, 0) to
    (1, 1): one vertex per distinct score (a tie is one diagonal step, as roc_auc credits it half),
    kept where the length along the curve (fpr + tpr) first reaches each of ``points - 1`` even
    steps, and the last. The trapezoid area of the full curve is :func:`roc_auc`; the thinned
    curve is for plots (quote roc_auc). Empty arrays where one class is empty.
    """
    return roc_auc_and_curve(scores, labels, points)[1]


def roc_auc_and_curve(
    scores: np.ndarray, labels: np.ndarray, points: int = 101
) -> tuple[float, tuple[np.ndarray, np.ndarray]]:
    """(:func:`roc_auc`, :func:`roc_curve`) from one sort of the scores: the AUC is the trapezoid
    area of the full curve (equal to the rank statistic, ties at half credit)."""
    if points < 2:
        raise ValueError(f"points must be at least 2, got {points}")
    v = _vertices(scores, labels)
    if v is None:
        return float("nan"), (np.zeros(0), np.zeros(0))
    fpr, tpr = v
    return float(np.trapezoid(tpr, fpr)), _thin(fpr, tpr, points)


def source_mean(maps: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """maps, valid: (S, H, W) -> (mean over valid sources (H, W), any-valid (H, W) bool)."""
    maps = np.asarray(maps, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    n = valid.sum(0)
    total = np.where(valid, maps, 0.0).sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, total / np.maximum(n, 1), np.nan)
    return mean, n > 0


def frame_auc(score: np.ndarray, motion: np.ndarray, valid: np.ndarray | None = None) -> float:
    """score (H, W), motion ids (H, W), valid (H, W) bool -> AUC (NaN when a class is empty)."""
    mask = np.isfinite(score) if valid is None else (np.asarray(valid, bool) & np.isfinite(score))
    return roc_auc(score[mask], np.asarray(motion)[mask] > 0)


def class_against_static(
    motion: np.ndarray, classes: np.ndarray, code: int, valid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The labels and the pixels of one motion class's test: motion ids, classes (codes of
    workbench.data.epipolar_truth), valid: (H, W) -> (labels (H, W) int32, 1 on the class;
    keep (H, W) bool: valid pixels of the class or static, the other movers left out)."""
    in_cls = np.asarray(classes) == code
    return in_cls.astype(np.int32), np.asarray(valid, bool) & ((np.asarray(motion) == 0) | in_cls)


def class_aucs(score: np.ndarray, ok: np.ndarray, motion: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """score, ok, motion ids, classes: (h, w) -> (3,) AUC of each motion class (codes 1, 2, 3:
    across, along, with-camera): that class's pixels against the static ones (id 0), the other
    movers left out; NaN where the frame has no pixel of the class (or no static pixel)."""
    from workbench.diagnostics.sources import MOTION_CLASSES

    out = np.full(len(MOTION_CLASSES), np.nan)
    for code in range(1, len(MOTION_CLASSES) + 1):
        labels, keep = class_against_static(motion, classes, code, ok)
        if labels.any():
            out[code - 1] = frame_auc(score, labels, keep)
    return out


def frame_aucs(diag, motion: np.ndarray) -> dict[str, np.ndarray]:
    """Moving-object AUC of each score of each item of `diag` (a workbench.diagnostics.Diagnostics):
    motion (B, H, W) ids (0 = static) at the maps' size -> {score name: (B,) float64, NaN where a
    frame lacks a class}."""
    motion = np.asarray(motion)
    out: dict[str, list[float]] = {}
    for b in range(motion.shape[0]):
        for name, (score, ok) in diag.moving_scores(b).items():
            out.setdefault(name, []).append(frame_auc(score, motion[b], ok))
    return {k: np.array(v, np.float64) for k, v in out.items()}


def at_size(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A per-pixel map (labels, masks or scores) at another size, nearest neighbour (same array
    when the size is already right; a float64 map goes through float32)."""
    from workbench.data.resize import resize_nearest

    a = np.asarray(a)
    if a.shape == tuple(shape):
        return a
    return resize_nearest(a, shape[0], shape[1])


@dataclasses.dataclass
class MovingAccumulator:
    """Collects per-frame AUCs and the pooled pixels of one score map."""

    name: str
    frames: list[dict] = dataclasses.field(default_factory=list)
    _scores: list[np.ndarray] = dataclasses.field(default_factory=list, repr=False)
    _labels: list[np.ndarray] = dataclasses.field(default_factory=list, repr=False)

    def add(self, frame: str, score: np.ndarray, motion: np.ndarray, valid: np.ndarray) -> float:
        mask = np.asarray(valid, bool) & np.isfinite(score)
        y = np.asarray(motion)[mask] > 0
        auc = frame_auc(score, motion, valid)  # in float64, as the recorder and the app take it
        s = score[mask].astype(np.float32)  # the pooled pixels: float32 to halve their memory
        self.frames.append({"frame": frame, "auc": auc, "moving_pixels": int(y.sum()), "pixels": int(y.size)})
        self._scores.append(s)
        self._labels.append(y)
        return auc

    def summary(self) -> dict:
        aucs = np.array([f["auc"] for f in self.frames], dtype=np.float64)
        ok = np.isfinite(aucs)
        overall = float("nan")
        roc: dict[str, list[float]] = {"fpr": [], "tpr": []}
        if self._scores:
            scores, labels = np.concatenate(self._scores), np.concatenate(self._labels)
            overall, (fpr, tpr) = roc_auc_and_curve(scores, labels, ROC_POINTS)  # one sort of the pixels
            roc = {"fpr": [round(float(v), 5) for v in fpr], "tpr": [round(float(v), 5) for v in tpr]}
        return {
            "auc_overall": overall,
            "roc": roc,
            "auc_frame_mean": float(aucs[ok].mean()) if ok.any() else float("nan"),
            "n_frames": int(ok.sum()),
            "per_frame": self.frames,
        }
