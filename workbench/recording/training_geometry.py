"""The training recorder's pure numpy helpers: the grid of target pixels whose epipolar lines it
draws, those lines clipped to the source image, the target's place in a snippet, the scale that
fits predicted to ground-truth translations, and the colours of the grid's pixels.

Re-exported by :mod:`workbench.recording.training` (``grid_pixels``, ``epipolar_line_segments``,
``target_index_in_snippet``); no Rerun import here.
"""

from __future__ import annotations

import numpy as np

from workbench.geometry_np import clip_lines_to_image, fundamental_from_essential

__all__ = ["grid_pixels", "epipolar_line_segments", "target_index_in_snippet", "fit_scale", "grid_colors"]


def grid_pixels(height: int, width: int, rows: int, cols: int) -> np.ndarray:
    """A regular grid of integer target pixels, away from the border.

    -> (rows * cols, 2) int64 [u, v], row-major
    """
    vs = np.rint(np.linspace(0, height - 1, rows + 2)[1:-1]).astype(np.int64)
    us = np.rint(np.linspace(0, width - 1, cols + 2)[1:-1]).astype(np.int64)
    uu, vv = np.meshgrid(us, vs)
    return np.stack([uu.ravel(), vv.ravel()], 1)


def epipolar_line_segments(E: np.ndarray, K: np.ndarray, pix_t: np.ndarray, height: int, width: int) -> list:
    """Epipolar lines in the source image of target pixels, clipped to the image.

    E: (3, 3) with ``p~_s^T E p~_t = 0``; K: (3, 3) (same for both views); pix_t: (N, 2) [u, v]
    -> list of N arrays, each (2, 2) [[u0, v0], [u1, v1]] or (0, 2) where the line misses the image.
    In pixels the line of p_t is ``l = K^-T E K^-1 p_t``: ``l . [u, v, 1] = 0``.
    """
    F = fundamental_from_essential(E, K)
    homog = np.concatenate([pix_t.astype(np.float64), np.ones((len(pix_t), 1))], 1)
    lines = homog @ F.T  # (N, 3) [a, b, c]
    segments, hit = clip_lines_to_image(lines, height, width)
    return [
        seg.astype(np.float32) if ok else np.zeros((0, 2), np.float32)
        for seg, ok in zip(segments, hit, strict=True)
    ]


def target_index_in_snippet(num_sources: int) -> int:
    """Position of the target among the snippet's frames in temporal order: sources
    ``0..S//2-1`` come before it, ``S//2..S-1`` after (the centred snippets of SfMLearner)."""
    return num_sources // 2


def fit_scale(pred_t: np.ndarray, gt_t: np.ndarray) -> float:
    """Least-squares s with s * pred_t ~ gt_t. pred_t, gt_t: (S, 3) -> float (1 if degenerate)."""
    from workbench.geometry_np import least_squares_scale

    s = least_squares_scale(pred_t, gt_t, min_denominator=np.nextafter(1e-12, 0.0))  # den >= 1e-12
    return s if s is not None and np.isfinite(s) and s > 1e-9 else 1.0


_PALETTE = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180],
     [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212], [0, 128, 128], [220, 190, 255],
     [170, 110, 40], [255, 250, 200], [128, 0, 0], [170, 255, 195], [128, 128, 0], [255, 215, 180],
     [0, 0, 128], [128, 128, 128]],
    np.uint8,
)  # fmt: skip


def grid_colors(n: int) -> np.ndarray:
    """(n, 3) uint8 colours, one a grid pixel (a fixed palette, repeated)."""
    return _PALETTE[np.arange(n) % len(_PALETTE)]
