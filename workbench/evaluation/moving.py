"""Moving objects: ROC AUC of a per-pixel score against the ground-truth motion mask.

Scores (made by ``workbench.diagnostics``, which imports this module): the epipolar weight
``ours`` would give the model's warp, ``exp(min(|p~_s^T E p~_t|, bound))`` (higher = violates
the five-point epipolar geometry = more likely moving), for every variant, averaged over the
snippet's sources where the warp is valid; and SfMLearner's explainability mask inverted
(``1 - mask``, averaged likewise).
Labels: motion id > 0. Pixels where no source gives a valid warp are left out (for the
epipolar score: no source with a five-point E; a frame without one has no AUC).

Reported per frame and overall: ``auc_overall`` pools every scored pixel of every frame into one
ROC; ``auc_frame_mean`` averages the per-frame AUCs over frames that have both classes;
``roc`` is that pooled ROC curve, ``{fpr: [...], tpr: [...]}`` thinned to at most ``ROC_POINTS``
vertices (``workbench.evaluation.roc.roc_curve``; empty lists without both classes), for plots.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from workbench.evaluation.roc import roc_auc, roc_auc_and_curve

__all__ = ["ROC_POINTS", "source_mean", "frame_auc", "class_against_static", "MovingAccumulator"]

ROC_POINTS = 101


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
