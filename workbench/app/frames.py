"""The dataset's frames as the renders read them: a small cache of decoded images (playing reads
each frame three times: as a later target's source, as the target, as an earlier target's
source) and the reduced frames the frustums show."""

from __future__ import annotations

import numpy as np

from workbench.data.folders import SceneData
from workbench.memo import BoundedCache

__all__ = ["FrameCache"]

THUMB_WIDTH = 208  # a quarter of the JPEG work of a 416-wide frame in every frustum


class FrameCache:
    """The `size` frames read last (workbench.memo.BoundedCache: the render thread and the
    point-cloud worker share it)."""

    def __init__(self, size: int = 24):
        self.size = size
        self._images = BoundedCache(size)

    def read(self, scene: SceneData, i: int) -> np.ndarray:
        """Frame i (H, W, 3) uint8, read-only."""

        def load() -> np.ndarray:
            img = scene.read_image(i)
            img.setflags(write=False)
            return img

        return self._images.get_or_make((scene.name, i), load)

    def thumbnail(self, scene: SceneData, i: int) -> np.ndarray:
        """Frame i at most THUMB_WIDTH pixels wide."""
        import cv2

        img = self.read(scene, i)
        f = THUMB_WIDTH / img.shape[1]
        if f >= 1:
            return img
        h = max(1, int(round(img.shape[0] * f)))
        return cv2.resize(img, (THUMB_WIDTH, h), interpolation=cv2.INTER_AREA)
