"""ROC AUC in numpy (no scikit-learn): the measure behind "epipolar weights find moving objects"."""

from __future__ import annotations

import numpy as np

__all__ = ["roc_auc", "roc_curve", "roc_auc_and_curve"]


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve of `scores` for binary `labels` (higher score = more positive).

    scores, labels: any shape, same size. Ties get half credit (the Mann-Whitney U statistic,
    computed from average ranks). Returns NaN when one class is empty.
    """
    s = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(labels).ravel().astype(bool)
    if s.shape != y.shape:
        raise ValueError(f"scores and labels differ in size: {s.size} vs {y.size}")
    n_pos = int(y.sum())
    n_neg = y.size - n_pos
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
    s = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(labels).ravel().astype(bool)
    if s.shape != y.shape:
        raise ValueError(f"scores and labels differ in size: {s.size} vs {y.size}")
    n_pos = int(y.sum())
    n_neg = y.size - n_pos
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
