"""Weight initialisation shared by the networks (SfMLearner's: Xavier-uniform weights, zero biases)."""

from __future__ import annotations

import torch.nn as nn

__all__ = ["xavier_init"]


def xavier_init(module: nn.Module) -> None:
    """Xavier-uniform weights and zero biases for every (transposed) convolution in `module`."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
