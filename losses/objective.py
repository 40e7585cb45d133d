"""The multi-scale objective of SfMLearner++ (paper eq. 8) and of the SfMLearner baseline.

Per scale l = 0..num_scales-1 (method.md section 3), with the target, the sources and K taken to
the disparity's size (``F.interpolate(mode="area")``, ``intrinsics_pyramid``):

    depth = 1 / disparity                         (disparities as the DispNet gives them: the
                                                   network applies the unit-mean normalisation
                                                   when ``normalize_disp`` is set)
    warp every source into the target             (workbench.geometry.inverse_warp, eq. 2)
    e_s(p)         = w_s(p) m_s(p) |I_t(p) - I^_s(p)|      (mean over colour channels)
                     w = exp(epipolar residual)   ('epipolar', eq. 7; 1 where E_valid is False)
                     w = explainability mask      ('explainability', SfMLearner)
                     w = 1                        ('none')
                     m = the moving-evidence factor (``moving_evidence``; 1 for 'none')
    photometric_l  = SUM over sources s of the mean over pixels of e_s(p)       ("sum", eq. 3)
                     "mean": that sum divided by S (as this project once did)
                     the mean over source s's valid pixels, or over all pixels with its invalid
                     ones counting 0 (``photometric_mean="all"``, SfmLearner-Pytorch)
                   = mean over pixels p of MIN over the sources s valid at p of e_s(p)   ("min")
                     (monodepth2's per-pixel minimum reprojection, Godard et al. ICCV 2019,
                     section 3.3: a pixel occluded or out of view in one source is scored by one
                     that sees it; the gradient reaches only the selected source at each pixel).
                     Pixels where no source is valid take no part; the mean is over the pixels
                     with a valid source, or over all pixels with the others counting 0 ("all").
                     A minimum over S sources has about 1/S of a sum's magnitude, so the same
                     smooth_weight weighs the smoothness about S times more against it.
    smoothness_l   = edge-aware 1st order (eq. 5) or SfMLearner's 2nd order, on the disparity
                     or on the depth (``smooth_target``, SfmLearner-Pytorch smooths depth)
    total = sum_l photometric_l + smooth_weight / smooth_decay^l * smoothness_l
                  [+ exp_weight * explainability_l,  'explainability' only]

Invalid pixels (landing outside the source or behind it) never add error: with the default
``photometric_mean="valid"`` they are also left out of the count.

Epipolar weight options beyond the paper's ``exp(|p~_s^T E p~_t|)`` (see losses.epipolar):
``residual="sampson_px"`` (Sampson distance in pixels of the scale), ``residual_temperature``
(w = exp(r / T)) and ``weight_norm="mean"`` (w divided by its detached mean over each image's
valid pixels, so the weighting moves emphasis between pixels without rescaling the loss).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F

from losses.automask import auto_mask_margin
from losses.config import ObjectiveConfig
from losses.epipolar import (
    epipolar_residual,
    epipolar_weight,
    sampson_residual_pixels,
)
from losses.explainability import explainability_regularizer
from losses.photometric import (
    masked_mean,
    min_over_valid_sources,
    per_source_masked_mean,
    photometric_error,
)
from losses.smoothness import edge_aware_smoothness, second_order_smoothness
from workbench.geometry import check_shape, intrinsics_pyramid, inverse_warp, pixel_grid, to_normalized

__all__ = [
    "ObjectiveConfig",
    "ObjectiveOutput",
    "compute_objective",
    "Objective",
    "TERM_KEYS",
    "MAP_KEYS",
    "WEIGHT_STAT_KEYS",
]

_MIN_DISP = 1e-6  # depth = 1 / max(disp, this): keeps depth finite for any input

MAP_KEYS = ("warped", "photometric_error", "epipolar_residual", "epipolar_weight", "valid", "src_pixels")
"""Maps every variant returns; 'explainability' is added where the variant has a mask."""


def TERM_KEYS(cfg: ObjectiveConfig) -> list[str]:
    """The keys of ``ObjectiveOutput.terms`` for a config."""
    keys = [f"{name}/{lvl}" for lvl in range(cfg.num_scales) for name in ("photometric", "smoothness")]
    if cfg.weighting == "explainability":
        keys += [f"explainability/{lvl}" for lvl in range(cfg.num_scales)]
    return keys + list(WEIGHT_STAT_KEYS)


WEIGHT_STAT_KEYS = (
    "epipolar_weight_mean",
    "epipolar_weight_max",
    "epipolar_clip_fraction",
    "epipolar_weight_p50",
    "epipolar_weight_p99",
    "epipolar_residual_p50",
    "epipolar_residual_p99",
    "epipolar_residual_max",
)
"""Weight statistics every run reports: mean / max / clip fraction of exp(min(r / T, bound)) over
the valid pixels of every scale (before ``weight_norm``); p50 / p99 of the weight applied (after
it) and of the residual at scale 0 over the valid pixels of pairs with an E (the residual is
computed for every variant)."""


class ObjectiveOutput(NamedTuple):
    """total: scalar (graph attached); terms: detached scalars (see TERM_KEYS); maps: detached
    scale-0 tensors, B batch, S sources: warped (B,S,3,H,W), photometric_error (B,S,1,H,W) (before
    weighting), epipolar_residual (B,S,1,H,W) (0 where E_valid is False), epipolar_weight
    (B,S,1,H,W) (the weight applied: 1 for variants without epipolar weighting), valid
    (B,S,1,H,W) bool, src_pixels (B,S,2,H,W) [u, v], explainability (B,S,1,H,W) if the variant
    has a mask."""

    total: torch.Tensor
    terms: dict[str, torch.Tensor]
    maps: dict[str, torch.Tensor]


def _area(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    return x if tuple(x.shape[-2:]) == size else F.interpolate(x, size=size, mode="area")


def compute_objective(
    outputs: Any, batch: Mapping[str, torch.Tensor], cfg: ObjectiveConfig
) -> ObjectiveOutput:
    """The objective of one batch and the networks' outputs on it (the trainer's, validation's
    and the diagnostics' one call, as monodepth2's ``compute_losses(inputs, outputs)``).

    outputs: anything with ``disps``, ``T_src_tgt`` and ``exp_masks`` (training.step.ModelOutputs);
    batch: the SnippetDataset batch (``tgt_img``, ``src_imgs``, ``K``, ``E_ts``, ``E_valid``, and
    ``flow_residual`` where the variant uses it). Shapes: :func:`objective_of_tensors`."""
    return objective_of_tensors(
        cfg,
        batch["tgt_img"],
        batch["src_imgs"],
        outputs.disps,
        outputs.T_src_tgt,
        batch["K"],
        batch["E_ts"],
        batch["E_valid"],
        outputs.exp_masks,
        flow_residual=batch.get("flow_residual"),
    )


def objective_of_tensors(
    cfg: ObjectiveConfig,
    tgt_img: torch.Tensor,
    src_imgs: torch.Tensor,
    disps: list[torch.Tensor],
    T_src_tgt: torch.Tensor,
    K: torch.Tensor,
    E_ts: torch.Tensor,
    E_valid: torch.Tensor,
    exp_masks: list[torch.Tensor] | None = None,
    flow_residual: torch.Tensor | None = None,
) -> ObjectiveOutput:
    """The objective of one batch.

    tgt_img: (B, 3, H, W) in [-1, 1]; src_imgs: (B, S, 3, H, W); disps: num_scales tensors
    (B, 1, H/2^l, W/2^l) of the target (positive); T_src_tgt: (B, S, 4, 4) predicted poses;
    K: (B, 3, 3) at scale 0; E_ts: (B, S, 3, 3) five-point E; E_valid: (B, S) bool;
    exp_masks: num_scales tensors (B, S, H/2^l, W/2^l) in (0, 1), 'explainability' only;
    flow_residual: (B, S, 1, H, W) Sampson px of the DIS flow to the five-point lines (0 where no
    E), for ``moving_evidence`` 'flow' (ours-flow).
    -> ObjectiveOutput(total, terms, maps); maps gain ``moving_factor`` (B, S, 1, H, W), the
    factor the moving evidence applied at scale 0, where the config uses it.
    """
    B, C, H, W = tgt_img.shape
    S = src_imgs.shape[1]
    check_shape("src_imgs", src_imgs, (B, S, C, H, W))
    check_shape("T_src_tgt", T_src_tgt, (B, S, 4, 4))
    check_shape("K", K, (B, 3, 3))
    check_shape("E_ts", E_ts, (B, S, 3, 3))
    check_shape("E_valid", E_valid, (B, S))
    if len(disps) != cfg.num_scales:
        raise ValueError(f"disps: expected {cfg.num_scales} scales, got {len(disps)}")
    for lvl, d in enumerate(disps):
        check_shape(f"disps[{lvl}]", d, (B, 1, H >> lvl, W >> lvl))
        if (H >> lvl) << lvl != H or (W >> lvl) << lvl != W:
            raise ValueError(f"image size {H}x{W} is not divisible by 2^{lvl} (scale {lvl})")
    use_exp = cfg.weighting == "explainability"
    if use_exp:
        if exp_masks is None or len(exp_masks) != cfg.num_scales:
            raise ValueError(f"weighting 'explainability' needs exp_masks, {cfg.num_scales} scales")
        for lvl, m in enumerate(exp_masks):
            check_shape(f"exp_masks[{lvl}]", m, (B, S, H >> lvl, W >> lvl))
    use_epi = cfg.weighting == "epipolar"
    use_flow = cfg.moving_evidence in ("flow", "flow+automask")
    use_auto = cfg.moving_evidence in ("automask", "flow+automask")
    flow_factor = None
    if use_flow:
        if flow_residual is None:
            raise ValueError("moving_evidence 'flow' needs flow_residual (the DIS flow cache: sfmwb flow)")
        check_shape("flow_residual", flow_residual, (B, S, 1, H, W))
        flow_factor = torch.exp(-flow_residual.detach().to(tgt_img.dtype) / cfg.flow_tau_px)
        flow_factor = flow_factor.reshape(B * S, 1, H, W)

    N = B * S
    Ks = intrinsics_pyramid(K, cfg.num_scales, half_pixel=cfg.coarse_intrinsics == "half_pixel")
    T = T_src_tgt.reshape(N, 4, 4)
    E = E_ts.reshape(N, 3, 3).to(tgt_img.dtype)
    E_ok = E_valid.reshape(N).bool()
    E = torch.where(E_ok.reshape(N, 1, 1), E, torch.zeros_like(E))
    E_ok4 = E_ok.reshape(N, 1, 1, 1)

    total = tgt_img.new_zeros(())
    terms: dict[str, torch.Tensor] = {}
    maps: dict[str, torch.Tensor] = {}
    # Weight statistics, kept as tensors (no host sync per step on a GPU).
    w_sum = tgt_img.new_zeros(())
    w_max = tgt_img.new_ones(())
    n_valid = tgt_img.new_zeros(())
    n_clip = tgt_img.new_zeros(())
    n_clip_base = tgt_img.new_zeros(())
    stats0: dict[str, torch.Tensor] = {}

    for lvl in range(cfg.num_scales):
        h, w = H >> lvl, W >> lvl
        tgt_l = _area(tgt_img, (h, w))  # (B, 3, h, w)
        src_l = _area(src_imgs.reshape(N, C, H, W), (h, w))  # (N, 3, h, w)
        K_l = Ks[lvl].repeat_interleave(S, 0)  # (N, 3, 3)
        disp = disps[lvl]  # (B, 1, h, w)
        depth = 1.0 / disp.clamp(min=_MIN_DISP)
        depth_n = depth.repeat_interleave(S, 0)  # (N, 1, h, w)
        tgt_n = tgt_l.repeat_interleave(S, 0)  # (N, 3, h, w)
        grid = pixel_grid(h, w, tgt_img.dtype, tgt_img.device)  # (3, h, w)

        warp = inverse_warp(src_l, depth_n, T, K_l, grid, padding_mode=cfg.padding_mode)
        valid = warp.valid  # (N, 1, h, w)
        err = photometric_error(tgt_n, warp.warped)  # (N, 1, h, w)

        # Epipolar residual of the warped pixels under the five-point E (computed at scale 0 for
        # the maps and statistics in every variant; at every scale where it weights the loss).
        residual = weight = None
        if use_epi or lvl == 0:
            with torch.set_grad_enabled(use_epi and torch.is_grad_enabled()):
                residual = _residual(cfg.residual, grid, warp.pixels, K_l, E)  # (N, 1, h, w)
                residual = torch.where(E_ok4, residual, torch.zeros_like(residual))
        if use_epi:
            weight, clipped = epipolar_weight(residual / cfg.residual_temperature, E_ok, cfg.max_residual)
            wv = torch.where(valid, weight.detach(), torch.zeros_like(weight))
            n_clip = n_clip + (clipped & valid).sum()
            n_clip_base = n_clip_base + (valid & E_ok4).sum()
            w_sum = w_sum + wv.sum()
            w_max = torch.maximum(w_max, wv.max())  # weights are >= 1, so invalid zeros never win
            n_valid = n_valid + valid.sum()
            if cfg.weight_norm == "mean":
                per_image = wv.sum((1, 2, 3)) / valid.sum((1, 2, 3)).clamp(min=1)  # (N,)
                weight = weight / per_image.clamp(min=1e-6).reshape(N, 1, 1, 1)
        elif use_exp:
            weight = exp_masks[lvl].reshape(N, 1, h, w)

        moving = None
        if use_flow:
            moving = _area(flow_factor, (h, w))
        if use_auto:
            with torch.no_grad():
                margin = auto_mask_margin(
                    tgt_l,
                    src_l.reshape(B, S, C, h, w),
                    warp.warped.reshape(B, S, C, h, w),
                    valid.reshape(B, S, 1, h, w),
                )  # (B, 1, h, w); >= 0: static relative to the camera
            keep = (margin < 0).to(err.dtype).repeat_interleave(S, 0)
            moving = keep if moving is None else moving * keep
        if moving is not None:
            weight = moving if weight is None else weight * moving

        weighted = err if weight is None else weight * err
        photo = _photometric_term(cfg, weighted.reshape(B, S, 1, h, w), valid.reshape(B, S, 1, h, w))
        smooth_map = disp if cfg.smooth_target == "disparity" else depth
        if cfg.smoothness == "edge_aware":
            smooth = edge_aware_smoothness(smooth_map, tgt_l)
        else:
            smooth = second_order_smoothness(smooth_map)
        total = total + photo + cfg.smooth_weight / cfg.smooth_decay**lvl * smooth
        terms[f"photometric/{lvl}"] = photo.detach()
        terms[f"smoothness/{lvl}"] = smooth.detach()
        if use_exp:
            reg = explainability_regularizer(exp_masks[lvl])
            total = total + cfg.exp_weight * reg
            terms[f"explainability/{lvl}"] = reg.detach()

        if lvl == 0:

            def bs(x):
                return x.detach().reshape(B, S, *x.shape[1:])

            applied = weight if use_epi else torch.ones_like(err)
            stats0 = _scale0_stats(residual.detach(), applied.detach(), valid & E_ok4)
            maps["warped"] = bs(warp.warped)
            maps["photometric_error"] = bs(err)
            maps["epipolar_residual"] = bs(residual)
            maps["epipolar_weight"] = bs(applied)
            maps["valid"] = bs(valid)
            maps["src_pixels"] = bs(warp.pixels)
            if use_exp:
                maps["explainability"] = exp_masks[0].detach().unsqueeze(2)  # (B, S, 1, H, W)
            if moving is not None:
                maps["moving_factor"] = bs(moving)

    one = tgt_img.new_ones(())
    # Over the valid pixels of every scale; the clip fraction over those of pairs with an E.
    terms["epipolar_weight_mean"] = torch.where(n_valid > 0, w_sum / n_valid.clamp(min=1), one)
    terms["epipolar_weight_max"] = w_max
    terms["epipolar_clip_fraction"] = n_clip / n_clip_base.clamp(min=1)
    terms.update(stats0)
    return ObjectiveOutput(total, terms, maps)


def _photometric_term(cfg: ObjectiveConfig, weighted: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """A scale's photometric term (module docstring) of the weighted errors ``w m |I_t - I^_s|``
    (B, S, 1, h, w) and the warps' validity (B, S, 1, h, w) bool -> scalar."""
    if cfg.source_reduction == "min":
        per_pixel, any_valid = min_over_valid_sources(weighted, valid)  # (B, 1, h, w) each
        return masked_mean(per_pixel, any_valid) if cfg.photometric_mean == "valid" else per_pixel.mean()
    count = valid if cfg.photometric_mean == "valid" else torch.ones_like(valid)
    per_source = per_source_masked_mean(weighted, valid, count)  # (S,)
    return per_source.sum() if cfg.source_reduction == "sum" else per_source.mean()


def _residual(
    kind: str, grid: torch.Tensor, src_pixels: torch.Tensor, K: torch.Tensor, E: torch.Tensor
) -> torch.Tensor:
    """Residual of each target pixel's warp: grid (3, h, w) homogeneous target pixels,
    src_pixels (N, 2, h, w), K (N, 3, 3) of the scale, E (N, 3, 3) -> (N, 1, h, w)."""
    N, _, h, w = src_pixels.shape
    if kind == "sampson_px":
        ones = src_pixels.new_ones(N, 1, h, w)
        return sampson_residual_pixels(
            torch.cat([src_pixels, ones], 1), grid.unsqueeze(0).expand(N, 3, h, w), E, K
        )
    p_t = to_normalized(grid[:2].expand(N, 2, h, w), K)  # (N, 3, h, w)
    p_s = to_normalized(src_pixels, K)  # (N, 3, h, w)
    return epipolar_residual(p_s, p_t, E, kind)


_STAT_SAMPLE = 16384  # quantiles from about this many pixels (a fixed stride), cheap per step


def _scale0_stats(
    residual: torch.Tensor, weight: torch.Tensor, mask: torch.Tensor
) -> dict[str, torch.Tensor]:
    """p50/p99 of the applied weight and of the residual (and its max) over `mask`; all (N, 1, h, w).
    With no pixel in the mask (no usable E): weight 1, residual 0.

    The quantiles come from every k-th pixel (k from the image size, so the same pixels every
    step) that is in the mask: striding before masking keeps the boolean indexing and the sort
    small (they were ~5% of a 64x208 step); the max is over every masked pixel."""
    r_all, m_all = residual.float().flatten(), mask.flatten()
    if not bool(m_all.any()):
        z, o = residual.new_zeros(()), residual.new_ones(())
        return {
            "epipolar_weight_p50": o,
            "epipolar_weight_p99": o,
            "epipolar_residual_p50": z,
            "epipolar_residual_p99": z,
            "epipolar_residual_max": z,
        }
    step = max(1, r_all.numel() // _STAT_SAMPLE)
    m = m_all[::step]
    if not bool(m.any()):  # a mask too sparse for the stride: every masked pixel
        step, m = 1, m_all
    r, w = r_all[::step][m], weight.float().flatten()[::step][m]
    q = torch.tensor([0.5, 0.99], dtype=r.dtype, device=r.device)
    rq, wq = torch.quantile(r, q), torch.quantile(w, q)
    return {
        "epipolar_weight_p50": wq[0],
        "epipolar_weight_p99": wq[1],
        "epipolar_residual_p50": rq[0],
        "epipolar_residual_p99": rq[1],
        "epipolar_residual_max": torch.where(m_all, r_all, r_all.new_tensor(-float("inf"))).max(),
    }


class Objective:
    """Thin callable wrapper: ``Objective(cfg)(tgt_img, src_imgs, disps, T_src_tgt, K, E_ts, E_valid,
    exp_masks)`` is :func:`objective_of_tensors` with the config bound."""

    def __init__(self, cfg: ObjectiveConfig):
        self.cfg = cfg

    def __call__(self, *args, **kwargs) -> ObjectiveOutput:
        return objective_of_tensors(self.cfg, *args, **kwargs)
