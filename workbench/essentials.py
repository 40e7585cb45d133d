"""The five-point inputs of the evaluation runs (moving-object AUC, ATDE of the five-point
algorithm): each scene's cache (``sfmwb essential``), loaded once, else an estimate on the fly."""

from __future__ import annotations

import cv2

from workbench.data.caches import EssentialCache, load_essential_cache
from workbench.data.folders import SceneData
from workbench.errors import WorkbenchError
from workbench.fivepoint_kernels import EssentialEstimate, estimate_essential

__all__ = ["SceneEssentialCaches", "estimate_or_none"]


class SceneEssentialCaches:
    """The five-point caches of the scenes of a run, for snippets of `length` frames at `stride`;
    each scene is looked up once, and :meth:`get` is None for a scene without one."""

    def __init__(self, length: int, stride: int):
        self.length = length
        self.stride = stride
        self._by_scene: dict[str, EssentialCache | None] = {}

    def get(self, scene: SceneData) -> EssentialCache | None:
        """The scene's EssentialCache, or None where it has no usable one."""
        if scene.name not in self._by_scene:
            try:
                self._by_scene[scene.name] = load_essential_cache(scene, self.length, self.stride)
            except WorkbenchError:
                self._by_scene[scene.name] = None
        return self._by_scene[scene.name]


def estimate_or_none(img_t, img_s, K) -> EssentialEstimate | None:
    """workbench.fivepoint_kernels.estimate_essential of (H, W, 3) uint8 target and source images
    and K (3, 3), or None where OpenCV itself fails on a pair (cv2.error inside findEssentialMat
    on near-degenerate input): the pair counts as unusable."""
    try:
        return estimate_essential(img_t, img_s, K)
    except cv2.error:
        return None
