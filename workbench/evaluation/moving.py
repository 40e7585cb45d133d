"""Moving objects: ROC AUC of a per-pixel score against the ground-truth motion mask.

Scores: the model's epipolar weight ``exp(|p~_s^T E p~_t|)`` (higher = violates the five-point
epipolar geometry = more likely moving), averaged over the snippet's sources where the warp is
valid, and SfMLearner's explainability mask inverted (``1 - mask``, averaged likewise).
Labels: motion id > 0. Pixels where no source gives a valid warp are left out.

Reported per frame and overall: ``auc_overall`` pools every scored pixel of every frame into one
ROC; ``auc_frame_mean`` averages the per-frame AUCs over frames that have both classes.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from workbench.evaluation.roc import roc_auc

__all__ = ["source_mean", "frame_auc", "MovingAccumulator", "snippet_score_maps"]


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


@dataclasses.dataclass
class MovingAccumulator:
    """Collects per-frame AUCs and the pooled pixels of one score map."""

    name: str
    frames: list[dict] = dataclasses.field(default_factory=list)
    _scores: list[np.ndarray] = dataclasses.field(default_factory=list, repr=False)
    _labels: list[np.ndarray] = dataclasses.field(default_factory=list, repr=False)

    def add(self, frame: str, score: np.ndarray, motion: np.ndarray, valid: np.ndarray) -> float:
        mask = np.asarray(valid, bool) & np.isfinite(score)
        s = score[mask].astype(np.float32)
        y = np.asarray(motion)[mask] > 0
        auc = roc_auc(s, y)
        self.frames.append({"frame": frame, "auc": auc, "moving_pixels": int(y.sum()), "pixels": int(y.size)})
        self._scores.append(s)
        self._labels.append(y)
        return auc

    def summary(self) -> dict:
        aucs = np.array([f["auc"] for f in self.frames], dtype=np.float64)
        ok = np.isfinite(aucs)
        overall = float("nan")
        if self._scores:
            overall = roc_auc(np.concatenate(self._scores), np.concatenate(self._labels))
        return {
            "auc_overall": overall,
            "auc_frame_mean": float(aucs[ok].mean()) if ok.any() else float("nan"),
            "n_frames": int(ok.sum()),
            "per_frame": self.frames,
        }


def snippet_score_maps(
    model, images: list[np.ndarray], K: np.ndarray, E: np.ndarray, E_valid: np.ndarray
) -> dict:
    """Run a loaded model (workbench.inference.LoadedModel) on one snippet and return its score maps.

    images: L (H, W, 3) uint8 RGB, target in the middle; K: (3, 3) at that size; E: (S, 3, 3)
    five-point essential matrices (normalised coordinates, so they hold at any image size);
    E_valid: (S,) bool -> {"epipolar_weight": (S, h, w), "valid": (S, h, w) bool,
    "explainability": (S, h, w) or absent} at the model's input size h x w.
    """
    import torch

    from losses.epipolar import DEFAULT_MAX_RESIDUAL, epipolar_weight
    from losses.objective import ObjectiveConfig, compute_objective
    from workbench.data.prepare import scaled_K
    from workbench.geometry import pose_vec_to_mat
    from workbench.inference import images_to_tensor

    h, w = model.height, model.width
    dev = model.device
    x = images_to_tensor(images, h, w).to(dev)  # (L, 3, h, w)
    mid = len(images) // 2
    tgt = x[mid : mid + 1]
    srcs = torch.cat([x[:mid], x[mid + 1 :]]).unsqueeze(0)  # (1, S, 3, h, w)
    S = srcs.shape[1]
    with torch.no_grad():
        disps = model.depth_net(tgt)
        out = model.pose_net(tgt, srcs)
        pose, exp_masks = out if isinstance(out, tuple) else (out, None)
        T = pose_vec_to_mat(pose)  # (1, S, 4, 4)
        Ks = torch.from_numpy(scaled_K(K, images[0].shape[:2], (h, w))).float().to(dev)[None]
        E_t = torch.from_numpy(np.asarray(E, np.float32)).to(dev)[None]
        Ev = torch.from_numpy(np.asarray(E_valid, bool)).to(dev)[None]
        cfg = ObjectiveConfig(
            weighting="explainability" if exp_masks is not None else "none", num_scales=len(disps)
        )
        res = compute_objective(
            cfg,
            tgt,
            srcs,
            list(disps),
            T,
            Ks,
            E_t,
            Ev,
            exp_masks=list(exp_masks) if exp_masks is not None else None,
        )
        residual = res.maps["epipolar_residual"][0]  # (S, 1, h, w)
        weight, _ = epipolar_weight(residual, Ev[0], DEFAULT_MAX_RESIDUAL)
    out_maps = {
        "epipolar_weight": weight[:, 0].cpu().numpy(),
        "valid": res.maps["valid"][0, :, 0].cpu().numpy(),
    }
    if "explainability" in res.maps:
        out_maps["explainability"] = res.maps["explainability"][0, :, 0].cpu().numpy()
    assert out_maps["epipolar_weight"].shape == (S, h, w)
    return out_maps
