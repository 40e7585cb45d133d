"""Epipolar residuals of warped pixels and the weight ``exp(residual)`` (paper eq. 7).

For a target pixel ``p_t`` warped to ``p_s`` by the predicted depth and pose, the algebraic
residual is ``r = |p~_s^T E_ts p~_t|`` in normalised coordinates (``p~ = K_l^-1 p`` with the K of
the scale), where E_ts comes from the five-point algorithm, never from the predicted pose.

What the residual measures. The warp (eq. 2) moves ``p_t`` along the epipolar line of the
*predicted* pose: whatever the depth, ``p~_s`` lies on the line ``E_pred p~_t``. So when the
predicted pose equals the five-point pose the residual is exactly zero for every depth (the
weight is 1 everywhere, and the loss is plain photometric); as the predicted pose departs from
the five-point pose, the warped pixels leave the five-point epipolar lines and the residual grows
(tests/test_losses_epipolar.py checks both). The weight ``exp(r)`` therefore does two things: its
gradient through ``p_s`` pulls the predicted pose (and depth) towards warps that respect the
five-point epipolar geometry, and it up-weights the photometric error of pixels that violate it.

What it cannot see. The residual measures only the component of a pixel's motion ACROSS its
epipolar line; motion ALONG the line is what a change of depth does to a static point. So an
object moving along the epipolar lines (a car ahead driving the same way as the camera, or one
coming straight at it: under forward ego-motion the lines run radially out of the focus of
expansion, and so does such a car's image motion) is indistinguishable from a static object at
another depth and gets no extra weight; only objects moving across the lines (crossing
pedestrians, cars in a turn or seen from the side) do (tests/test_fivepoint_synth.py measures it).

Bound. ``r`` is unbounded: a warp that lands far off the image, or a point that crosses behind
the camera, has huge normalised coordinates, and ``exp`` overflows float32 above ~88.7. Two
guards: normalised coordinates are clamped to ``[-NORMALIZED_BOUND, NORMALIZED_BOUND]`` (1000, a
ray 89.94 degrees off the axis, far outside any image; this keeps squares and products finite),
and the residual is clamped to ``max_residual`` (default 5, so ``w <= e^5 ~ 148``) before ``exp``.
Inside the image ``|p~| <= sqrt(1 + (W/2f)^2 + (H/2f)^2)`` and the largest singular value of E is
1, so ``r <= |p~_s| |p~_t|``: about 1.8 for KITTI at 128x416 and 1.5 for TUM, so the clamp never
bites on a valid pixel of a camera with a field of view under ~120 degrees; the objective counts
the valid pixels where it does (``epipolar_clip_fraction``). Above the bound the weight is
constant, so its gradient there is zero.

Sampson distance (an extension, not in the paper; ``residual="sampson"``): the first-order
geometric distance ``|x'^T E x| / sqrt((Ex)_1^2 + (Ex)_2^2 + (E^T x')_1^2 + (E^T x')_2^2)``, in
normalised units (``workbench.geometry.sampson_error``). It does not depend on where the epipole
is, which the algebraic residual does (its value is the point-line distance times the length of
the line's normal).
"""

from __future__ import annotations

from typing import Literal

import torch

from losses.config import DEFAULT_MAX_RESIDUAL
from workbench.geometry import check_shape, fundamental_from_essential, sampson_error

__all__ = [
    "NORMALIZED_BOUND",
    "DEFAULT_MAX_RESIDUAL",
    "algebraic_residual",
    "sampson_residual",
    "sampson_residual_pixels",
    "epipolar_residual",
    "epipolar_weight",
]

NORMALIZED_BOUND = 1000.0


def _flatten(p: torch.Tensor) -> torch.Tensor:
    return p.clamp(-NORMALIZED_BOUND, NORMALIZED_BOUND).reshape(p.shape[0], 3, -1)


def algebraic_residual(p_src: torch.Tensor, p_tgt: torch.Tensor, E: torch.Tensor) -> torch.Tensor:
    """``|p~_s^T E p~_t|`` per pixel.

    p_src, p_tgt: (N, 3, H, W) homogeneous normalised coordinates, E: (N, 3, 3) -> (N, 1, H, W)
    """
    N, _, H, W = p_src.shape
    check_shape("p_tgt", p_tgt, (N, 3, H, W))
    check_shape("E", E, (N, 3, 3))
    Ep = E @ _flatten(p_tgt)  # (N, 3, HW): the epipolar line of each target pixel in the source
    return (_flatten(p_src) * Ep).sum(1).abs().reshape(N, 1, H, W)


def sampson_residual(p_src: torch.Tensor, p_tgt: torch.Tensor, E: torch.Tensor) -> torch.Tensor:
    """Sampson distance (first-order geometric error) per pixel, normalised units.

    p_src, p_tgt: (N, 3, H, W), E: (N, 3, 3) -> (N, 1, H, W)
    """
    N, _, H, W = p_src.shape
    check_shape("p_tgt", p_tgt, (N, 3, H, W))
    check_shape("E", E, (N, 3, 3))
    return sampson_error(E, _flatten(p_src), _flatten(p_tgt)).abs().reshape(N, 1, H, W)


_PIXEL_BOUND = 1e5  # |pixel coordinate| clamp: squares stay finite in float32


def sampson_residual_pixels(
    ph_src: torch.Tensor, ph_tgt: torch.Tensor, E: torch.Tensor, K: torch.Tensor
) -> torch.Tensor:
    """Sampson distance in pixels under the fundamental matrix ``F = K^-T E K^-1``.

    ph_src, ph_tgt: (N, 3, H, W) homogeneous pixel coordinates [u, v, 1]; E, K: (N, 3, 3)
    -> (N, 1, H, W). With fx = fy = f it equals f times :func:`sampson_residual`.
    """
    N, _, H, W = ph_src.shape
    check_shape("ph_tgt", ph_tgt, (N, 3, H, W))
    check_shape("E", E, (N, 3, 3))
    F = fundamental_from_essential(E, K)  # (N, 3, 3); checks K's shape
    xs = ph_src.clamp(-_PIXEL_BOUND, _PIXEL_BOUND).reshape(N, 3, -1)
    xt = ph_tgt.clamp(-_PIXEL_BOUND, _PIXEL_BOUND).reshape(N, 3, -1)
    return sampson_error(F, xs, xt).abs().reshape(N, 1, H, W)


def epipolar_residual(
    p_src: torch.Tensor,
    p_tgt: torch.Tensor,
    E: torch.Tensor,
    kind: Literal["algebraic", "sampson"] = "algebraic",
) -> torch.Tensor:
    """Dispatch on `kind`. Shapes as :func:`algebraic_residual`."""
    if kind == "algebraic":
        return algebraic_residual(p_src, p_tgt, E)
    if kind == "sampson":
        return sampson_residual(p_src, p_tgt, E)
    raise ValueError(f"residual must be 'algebraic' or 'sampson', got {kind!r}")


def epipolar_weight(
    residual: torch.Tensor, E_valid: torch.Tensor, max_residual: float = DEFAULT_MAX_RESIDUAL
) -> tuple[torch.Tensor, torch.Tensor]:
    """``w = exp(min(r, max_residual))``, and 1 for pairs without a usable E.

    residual: (N, 1, H, W), E_valid: (N,) bool
    -> (weight (N, 1, H, W), clipped (N, 1, H, W) bool: where the bound bit, on pairs with an E)
    """
    N = residual.shape[0]
    check_shape("E_valid", E_valid, (N,))
    ev = E_valid.reshape(N, 1, 1, 1)
    clipped = (residual > max_residual) & ev
    w = torch.exp(residual.clamp(max=max_residual))
    return torch.where(ev, w, torch.ones_like(w)), clipped
