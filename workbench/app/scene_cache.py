"""What the app computes once per scene (display ranges, trajectories, frustum size) and once
for all models (the colour range of the epipolar weights)."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Sequence

import numpy as np

from workbench.app import images as im
from workbench.app.dataset_root import Dataset
from workbench.app.inputs import AppModel
from workbench.app.scene import GT_NAME, align_scale, chain_trajectory, scale_trajectory

__all__ = ["SceneCache", "SceneCaches", "weight_range", "log10_weight"]


@dataclasses.dataclass
class SceneCache:
    """depth_range: the colour range of depth; trajectories: name -> (N, 4, 4) T_world_cam
    (models median-aligned to the ground truth); scale: frustum and point size (metres);
    depth_scales: name -> the median over the frames with ground truth of each frame's median
    scale (the scale of a frame without ground truth: a sensor reads every k-th frame only)."""

    depth_range: im.Range
    trajectories: dict[str, np.ndarray]
    scale: float
    depth_scales: dict[str, float] = dataclasses.field(default_factory=dict)

    def depth_scale(self, name: str, scales: np.ndarray, i: int) -> tuple[float, bool]:
        """Model `name`'s depth scale at frame i from its per-frame scales (N,) -> (scale, whether
        it is the frame's own); the scene's median scale where the frame has none, else 1."""
        own = float(scales[i])
        if np.isfinite(own):
            return own, True
        return self.depth_scales.get(name, 1.0), False


def _build(dataset: Dataset, models: Sequence[AppModel], offsets: Sequence[int], name: str) -> SceneCache:
    scene = dataset.scene(name)
    n = len(scene)
    sample = np.unique(np.linspace(0, n - 1, min(n, 12)).astype(int))
    depths = []
    with_depth = scene.depth_frames
    if with_depth:
        pick = np.unique(np.linspace(0, len(with_depth) - 1, min(len(with_depth), 12)).astype(int))
        depths = [scene.read_depth(with_depth[k]) for k in pick]
    else:
        for m in models:
            p = m.scene(name)
            if p is not None:
                depths = [np.asarray(p.depth[i]) for i in sample if p.has_depth[i]]
                break
    vals = (
        np.concatenate([d[np.isfinite(d) & (d > 1e-3)].ravel() for d in depths]) if depths else np.array([])
    )
    if vals.size:
        lo, hi = np.percentile(vals, [2, 98])
        rng = im.Range(float(max(lo, 1e-2)), float(max(hi, lo * 1.5)), "turbo")
        scale = float(np.median(vals)) * 0.06
    else:
        rng, scale = im.Range(1.0, 80.0, "turbo"), 0.5
    trajs = {}
    gt = scene.poses
    for m in models:
        p = m.scene(name)
        if p is None or not np.isfinite(p.T_src_tgt).any():
            continue
        T = chain_trajectory(p.T_src_tgt, offsets, anchor=None)
        s = align_scale(T, gt, offsets)
        T = scale_trajectory(T, s, offsets, None)
        if gt is not None:
            T = gt[0] @ T
        trajs[m.name] = T
    if gt is not None:
        trajs[GT_NAME] = gt
    return SceneCache(rng, trajs, max(scale, 0.05), _median_scales(models, name))


def _median_scales(models: Sequence[AppModel], name: str) -> dict[str, float]:
    """name -> the median of a model's per-frame median scales on scene `name` (where any)."""
    out = {}
    for m in models:
        p = m.scene(name)
        scales = None if p is None else np.asarray(p.metrics.get("scale", []), np.float64)
        if scales is not None and np.isfinite(scales).any():
            out[m.name] = float(np.nanmedian(scales))
    return out


class SceneCaches:
    """Scene name -> SceneCache, built on first use (thread-safe)."""

    def __init__(self, dataset: Dataset, models: Sequence[AppModel], offsets: Sequence[int]):
        self.dataset, self.models, self.offsets = dataset, list(models), list(offsets)
        self._cache: dict[str, SceneCache] = {}
        self._lock = threading.Lock()

    def __getitem__(self, name: str) -> SceneCache:
        with self._lock:
            if name not in self._cache:
                self._cache[name] = _build(self.dataset, self.models, self.offsets, name)
            return self._cache[name]


def log10_weight(log_w: np.ndarray) -> np.ndarray:
    """log10 of log w = r, the bounded residual behind a weight w = exp(r) (floored at 1e-7; NaN
    stays NaN): the weights sit just above 1 almost everywhere, so a linear map would show black."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log10(np.maximum(np.asarray(log_w, np.float32), 1e-7))


def weight_range(models: Sequence[AppModel]) -> im.Range:
    """One colour range for every model's epipolar weights (applied, and what ``ours`` would
    apply), on log10 of log w, from the 5th to the 99.5th percentile of a sample of frames."""
    vals = []
    for m in models:
        for p in m.predictions.values():
            if p.maps is None:
                continue
            for arr in (p.maps.ours_log_weight, p.maps.applied_log_weight):
                if arr is not None:
                    idx = np.unique(np.linspace(0, len(arr) - 1, 8).astype(int))
                    r = log10_weight(arr[idx])
                    vals.append(r[np.isfinite(r)])
    v = np.concatenate(vals) if vals else np.array([])
    lo, hi = (float(x) for x in np.percentile(v, [5, 99.5])) if v.size else (-4.0, -1.0)
    return im.Range(lo, max(hi, lo + 0.5), "inferno")
