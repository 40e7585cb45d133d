"""Photometric reconstruction error (paper eq. 3), the masked means every term uses and the
per-pixel minimum over sources."""

from __future__ import annotations

import torch

from workbench.geometry import check_shape

__all__ = [
    "photometric_error",
    "masked_mean",
    "per_source_masked_mean",
    "min_over_valid_sources",
    "weighted_photometric_loss",
]


def photometric_error(target: torch.Tensor, warped: torch.Tensor) -> torch.Tensor:
    """Per-pixel L1 error averaged over colour channels, ``mean_c |I_t(p) - I^_s(p)|``.

    target, warped: (N, C, H, W) -> (N, 1, H, W)
    """
    check_shape("warped", warped, tuple(target.shape))
    return (target - warped).abs().mean(1, keepdim=True)


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of `x` over the pixels where `mask` is True (0 when there are none).

    x: (N, 1, H, W), mask: (N, 1, H, W) bool -> scalar. Pixels outside the mask contribute
    neither to the sum nor to the count, and no gradient (torch.where, not a product, so that a
    non-finite value there cannot turn into NaN).
    """
    check_shape("mask", mask, tuple(x.shape))
    zero = torch.zeros((), dtype=x.dtype, device=x.device)
    total = torch.where(mask, x, zero).sum()
    return total / mask.sum().clamp(min=1).to(x.dtype)


def per_source_masked_mean(x: torch.Tensor, valid: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
    """Per source view, the sum of `x` over its valid pixels (all images of the batch) divided by
    the number of pixels in `count`: ``count = valid`` is the mean over valid pixels,
    ``count`` all True counts invalid pixels as zeros (SfmLearner-Pytorch's mean).

    x: (B, S, 1, H, W), valid, count: (B, S, 1, H, W) bool -> (S,)
    """
    check_shape("valid", valid, tuple(x.shape))
    check_shape("count", count, tuple(x.shape))
    zero = torch.zeros((), dtype=x.dtype, device=x.device)
    total = torch.where(valid, x, zero).sum((0, 2, 3, 4))
    return total / count.sum((0, 2, 3, 4)).clamp(min=1).to(x.dtype)


def min_over_valid_sources(x: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per target pixel, the minimum of `x` over the sources whose warp is valid there: monodepth2's
    per-pixel minimum reprojection (Godard et al., ICCV 2019, section 3.3), so that a pixel
    occluded or out of view in one source is scored by a source that sees it.

    x: (B, S, 1, H, W), valid: (B, S, 1, H, W) bool -> (minimum (B, 1, H, W), 0 where no source is
    valid; any_valid (B, 1, H, W) bool). The gradient reaches only the selected source at each
    pixel (one of them on a tie), and none where no source is valid.
    """
    check_shape("valid", valid, tuple(x.shape))
    inf = torch.full((), float("inf"), dtype=x.dtype, device=x.device)
    best = torch.where(valid, x, inf).min(1).values  # (B, 1, H, W); inf where no source is valid
    any_valid = valid.any(1)
    return torch.where(any_valid, best, torch.zeros_like(best)), any_valid


def weighted_photometric_loss(
    error: torch.Tensor, weight: torch.Tensor | None, valid: torch.Tensor
) -> torch.Tensor:
    """``mean over valid pixels of w(p) * err(p)`` (eq. 3, with eq. 7's or the mask's weight).

    error: (N, 1, H, W), weight: (N, 1, H, W) or None (= 1), valid: (N, 1, H, W) bool -> scalar
    """
    return masked_mean(error if weight is None else weight * error, valid)
