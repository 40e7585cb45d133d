"""Disparity smoothness: the paper's edge-aware first order (eq. 5) and SfMLearner's second order."""

from __future__ import annotations

import torch

from workbench.geometry import check_shape

__all__ = ["gradient_x", "gradient_y", "edge_aware_smoothness", "second_order_smoothness"]


def gradient_x(x: torch.Tensor) -> torch.Tensor:
    """Forward difference along width. (N, C, H, W) -> (N, C, H, W-1)"""
    return x[..., :, 1:] - x[..., :, :-1]


def gradient_y(x: torch.Tensor) -> torch.Tensor:
    """Forward difference along height. (N, C, H, W) -> (N, C, H-1, W)"""
    return x[..., 1:, :] - x[..., :-1, :]


def _mean(x: torch.Tensor) -> torch.Tensor:
    """Mean that is 0 (not NaN) for an empty tensor: a map 1 or 2 pixels high has no second
    derivative along that axis."""
    return x.mean() if x.numel() else x.sum()


def edge_aware_smoothness(disp: torch.Tensor, img: torch.Tensor) -> torch.Tensor:
    """``mean |dx d| exp(-|dx I|) + mean |dy d| exp(-|dy I|)`` (eq. 5), the image gradient averaged
    over colour channels, on the inverse depth as given (unit-mean when the network normalises).

    disp: (N, 1, H, W), img: (N, C, H, W) -> scalar
    """
    N, _, H, W = disp.shape
    check_shape("img", img, (N, None, H, W))
    wx = torch.exp(-gradient_x(img).abs().mean(1, keepdim=True))
    wy = torch.exp(-gradient_y(img).abs().mean(1, keepdim=True))
    return _mean(gradient_x(disp).abs() * wx) + _mean(gradient_y(disp).abs() * wy)


def second_order_smoothness(disp: torch.Tensor) -> torch.Tensor:
    """SfMLearner's smoothness: mean absolute second derivatives of the disparity,
    ``|dxx| + |dxy| + |dyx| + |dyy|`` (each averaged on its own). disp: (N, 1, H, W) -> scalar"""
    if disp.dim() != 4 or disp.shape[1] != 1:
        raise ValueError(f"disp: expected shape (*, 1, *, *), got {tuple(disp.shape)}")
    dx, dy = gradient_x(disp), gradient_y(disp)
    return (
        _mean(gradient_x(dx).abs())
        + _mean(gradient_y(dx).abs())
        + _mean(gradient_x(dy).abs())
        + _mean(gradient_y(dy).abs())
    )
