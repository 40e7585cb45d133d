"""monodepth2's auto-mask (Godard et al., ICCV 2019, section 3.3, "auto-masking stationary pixels").

A pixel is **static relative to the camera** where the unwarped source already matches the target
at least as well as the warped source does: ``min_s e(I_t, I_s) <= min_s e(I_t, I^_s)``, with e
the photometric error of :func:`losses.photometric.photometric_error` (per-pixel L1 over colour
channels, on the networks' [-1, 1] images; monodepth2 uses 0.85 SSIM + 0.15 L1). Such pixels
are a camera standing still, a textureless region, or an object moving with the camera (the
"holes" of self-supervised depth); monodepth2 leaves them out of the photometric loss.

Ties count as static (the warp does no better than not warping; monodepth2 breaks them with
noise of 1e-5). Pixels whose warp left the source image (`valid` False) take no part in the
minimum; a pixel without any valid source is not static.

:func:`auto_mask_margin` gives ``min_s e(I^_s) - min_s e(I_s)``: the mask is ``margin >= 0``,
and the margin itself is a score for ROC curves.
"""

from __future__ import annotations

import torch

from losses.photometric import photometric_error
from workbench.geometry import check_shape

__all__ = ["auto_mask_margin"]


def auto_mask_margin(
    tgt_img: torch.Tensor,
    src_imgs: torch.Tensor,
    warped: torch.Tensor,
    valid: torch.Tensor | None = None,
    per_source: bool = False,
) -> torch.Tensor:
    """``warped error - identity error``: the auto-mask is ``margin >= 0`` (static relative to
    the camera), the margin a score.

    tgt_img: (B, C, H, W); src_imgs, warped: (B, S, C, H, W) (source views and their warps into
    the target); valid: optional (B, S, 1, H, W) bool. -> (B, 1, H, W) with the minimum over
    sources (monodepth2), or (B, S, 1, H, W) with `per_source`; -inf where no source is valid.
    """
    B, S, C, H, W = src_imgs.shape
    check_shape("tgt_img", tgt_img, (B, C, H, W))
    check_shape("warped", warped, (B, S, C, H, W))
    if valid is None:
        valid = torch.ones(B, S, 1, H, W, dtype=torch.bool, device=tgt_img.device)
    check_shape("valid", valid, (B, S, 1, H, W))
    tgt = tgt_img[:, None].expand(B, S, C, H, W).reshape(B * S, C, H, W)
    e_id = photometric_error(tgt, src_imgs.reshape(B * S, C, H, W)).reshape(B, S, 1, H, W)
    e_warp = photometric_error(tgt, warped.reshape(B * S, C, H, W)).reshape(B, S, 1, H, W)
    inf = torch.full((), float("inf"), dtype=e_id.dtype, device=e_id.device)
    e_id, e_warp = torch.where(valid, e_id, inf), torch.where(valid, e_warp, inf)
    if not per_source:
        e_id, e_warp = e_id.min(1).values, e_warp.min(1).values
        valid = valid.any(1)
    return torch.where(valid, e_warp - e_id, -inf)
