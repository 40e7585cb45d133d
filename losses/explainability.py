"""SfMLearner's explainability regulariser: cross-entropy of the mask against the label 1.

Without it the mask would go to zero and explain every pixel away; with it, the mask drops only
pixels whose photometric error costs more than ``-log(mask)``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["explainability_regularizer"]


def explainability_regularizer(mask: torch.Tensor) -> torch.Tensor:
    """``mean(-log(mask))``, the binary cross-entropy against 1 (log clamped at -100 as torch does).

    mask: (N, ...) probabilities in (0, 1) -> scalar
    """
    return F.binary_cross_entropy(mask, torch.ones_like(mask))
