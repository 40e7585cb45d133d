"""Memory layout of the networks on CPU: channels-last where oneDNN runs it faster.

Channels-last speeds up the convolutions at 1/8 of the input resolution and finer (few channels,
many pixels: 2-4x for the full-resolution disparity head) and slows down the deep ones (many
channels, a few pixels), so only a net's ``FINE_LAYERS`` take it; the forward hands the deep
layers contiguous tensors. benchmarks/train_step.py --layouts contiguous,channels_last measures
the step both ways.
"""

from __future__ import annotations

import torch
import torch.nn as nn

__all__ = ["fine_layers_channels_last"]


def fine_layers_channels_last(net: nn.Module) -> nn.Module:
    """Put the weights of `net`'s FINE_LAYERS (names of its children) in channels-last order, in
    place; -> `net`. A convolution with channels-last weights runs, and returns, channels-last."""
    names = getattr(net, "FINE_LAYERS", None)
    if names is None:
        raise TypeError(f"{type(net).__name__} names no FINE_LAYERS")
    for name in names:
        getattr(net, name).to(memory_format=torch.channels_last)
    return net
