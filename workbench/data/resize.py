"""Images and intrinsics at another size, as preparation writes them and evaluation reads them.

Every resize is half-pixel aligned (OpenCV's ``INTER_AREA`` / ``INTER_LINEAR`` / ``INTER_NEAREST``),
the alignment :func:`workbench.geometry.scale_intrinsics` assumes, so ``scaled_K`` is the K of
the resized image.
"""

from __future__ import annotations

import numpy as np

__all__ = ["resize_image", "resize_nearest", "resize_depth_nearest", "scaled_K"]


def resize_image(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """An image (H0, W0, 3) uint8, or a smooth map (H0, W0) float -> (height, width[, 3]) in its
    dtype; area averaging when shrinking, bilinear otherwise (both half-pixel aligned, matching
    :func:`workbench.geometry.scale_intrinsics`); the same array when the size is already right.
    The one smooth resize of images (labels and depths: :func:`resize_nearest`)."""
    import cv2

    if img.shape[:2] == (height, width):
        return img
    shrink = height < img.shape[0] and width < img.shape[1]
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def resize_nearest(a: np.ndarray, height: int, width: int) -> np.ndarray:
    """A per-pixel map (labels, masks, depths or scores) (H0, W0) -> (height, width), nearest
    neighbour, in its own dtype (through float32, which holds every label below 2^24 exactly);
    the same array when the size is already right. The one nearest-neighbour resize."""
    import cv2

    a = np.asarray(a)
    if a.shape[:2] == (height, width):
        return a
    return cv2.resize(a.astype(np.float32), (width, height), interpolation=cv2.INTER_NEAREST).astype(a.dtype)


def resize_depth_nearest(depth: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H0, W0) metres -> (height, width) float32 by nearest neighbour (no mixing of depths across edges)."""
    return resize_nearest(np.asarray(depth, dtype=np.float32), height, width)


def scaled_K(K: np.ndarray, src_size: tuple[int, int], dst_size: tuple[int, int]) -> np.ndarray:
    """K (3, 3) of an image of src_size (H, W) after resizing to dst_size (H, W) -> (3, 3) float64."""
    import torch

    from workbench.geometry import scale_intrinsics

    sy = dst_size[0] / src_size[0]
    sx = dst_size[1] / src_size[1]
    return scale_intrinsics(torch.from_numpy(np.asarray(K, dtype=np.float64)), sx, sy).numpy()
