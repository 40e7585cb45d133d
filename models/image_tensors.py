"""What the networks take: RGB images as (N, 3, H, W) float32 in [-1, 1] at the model's size.

One function for every caller that feeds a network outside the training batches (inference, the
held-out score, benchmarks), so that they cannot disagree on the resize or the value range.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from workbench.data.resize import resize_image
from workbench.errors import WorkbenchError

__all__ = ["images_to_tensor"]


def images_to_tensor(images: Sequence[np.ndarray], height: int, width: int) -> torch.Tensor:
    """List of (H, W, 3) uint8 RGB -> (N, 3, height, width) float32 in [-1, 1] (resize_image: area when
    shrinking, bilinear otherwise)."""
    out = []
    for i, img in enumerate(images):
        img = np.asarray(img)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise WorkbenchError(f"image {i}: expected (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
        img = resize_image(img, height, width)
        out.append(torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1))
    return torch.stack(out).float() / 127.5 - 1.0
