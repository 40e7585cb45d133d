"""The ground-truth depth of one frame as the app shows it: dense (a synthetic world, a depth
camera), sparse (a LiDAR scan projected into the image: KITTI's Velodyne, about a fifth of the
pixels of a 128x416 frame), absent for this frame (a sensor that reads every k-th frame: KITTI
raw's scans here exist for every third frame) or absent for the whole dataset.

A frame without a reading is never shown as a black or zero map: its tile says why there is
none. Sparse depth is shown with each reading spread over its 3x3 neighbours (display only; the
cloud and the metrics use the readings themselves)."""

from __future__ import annotations

import dataclasses

import numpy as np

from workbench.app import images as im
from workbench.data.folders import SceneData

__all__ = [
    "SPARSE_HOLES",
    "NO_SCAN",
    "NO_DEPTH",
    "FrameDepth",
    "frame_depth",
    "is_sparse",
    "spread_readings",
    "scan_rows",
]

SPARSE_HOLES = 0.02
"""Depth is a sparse scan when its holes (pixels without a reading between two readings, above
and below or left and right) number more than this fraction of its readings: KITTI's Velodyne
0.13 at 64x208 and 0.5 at 128x416 (at small sizes its lines merge, so a coverage test would
fail); a synthetic world's depth, 0 only in the sky, about 0.001."""
NO_SCAN = "no scan for this frame"
NO_DEPTH = "no ground-truth depth"


def is_sparse(depth: np.ndarray) -> bool:
    """depth (H, W), 0 / NaN = no reading -> whether it is a sparse scan (SPARSE_HOLES)."""
    has = np.nan_to_num(np.asarray(depth, np.float32)) > 0
    between = np.zeros_like(has)
    between[1:-1] |= has[:-2] & has[2:]
    between[:, 1:-1] |= has[:, :-2] & has[:, 2:]
    holes = int(np.count_nonzero(between & ~has))
    return holes > SPARSE_HOLES * max(int(np.count_nonzero(has)), 1)


def spread_readings(depth: np.ndarray) -> np.ndarray:
    """depth (H, W), 0 = none -> (H, W): each pixel without a reading takes the nearest (smallest)
    depth among its 3x3 neighbours' readings; pixels with a reading keep it. For display only."""
    import cv2

    d = np.nan_to_num(np.asarray(depth, np.float32))
    inv = np.where(d > 0, 1.0 / np.maximum(d, 1e-6), 0.0).astype(np.float32)
    grown = cv2.dilate(inv, np.ones((3, 3), np.uint8))  # the largest inverse depth = the nearest
    with np.errstate(divide="ignore"):
        spread = np.where(grown > 0, 1.0 / grown, 0.0).astype(np.float32)
    return np.where(d > 0, d, spread)


def scan_rows(depth: np.ndarray) -> tuple[int, int]:
    """The first and last row (inclusive) with a reading of depth (H, W); (0, -1) without any."""
    rows = np.flatnonzero((np.nan_to_num(np.asarray(depth)) > 0).any(1))
    return (int(rows[0]), int(rows[-1])) if rows.size else (0, -1)


@dataclasses.dataclass(frozen=True)
class FrameDepth:
    """depth: (H, W) float32 metres, 0 = no reading, or None with `note` saying why;
    sparse: the depth is a scan (:func:`is_sparse`)."""

    depth: np.ndarray | None
    sparse: bool = False
    note: str = ""

    @property
    def n_points(self) -> int:
        return 0 if self.depth is None else int(np.count_nonzero(np.nan_to_num(self.depth) > 0))

    def tile_image(self, rng: im.Range, height: int, width: int) -> tuple[np.ndarray, str]:
        """The tile's image (H, W, 3) uint8 (or a blank tile saying why there is none) and its
        label."""
        if self.depth is None:
            return im.blank_tile(height, width, self.note), "GT depth"
        if self.sparse:
            shown = im.colorize_depth(spread_readings(self.depth), rng)
            return shown, f"LiDAR depth: {self.n_points} points (3x3 for display)"
        return im.colorize_depth(self.depth, rng), f"GT depth ({rng.lo:.1f}-{rng.hi:.0f} m)"

    def prediction_region(self, shape: tuple[int, int]) -> np.ndarray:
        """(H, W) bool: where a predicted depth is shown as a cloud and compared with this one.
        Dense: where it has a surface (its zeros are sky, where a prediction means nothing);
        sparse: the rows the scan covers (it says nothing of what lies above them); none:
        everywhere."""
        if self.depth is None:
            return np.ones(shape, bool)
        if not self.sparse:
            return np.nan_to_num(self.depth) > 0
        lo, hi = scan_rows(self.depth)
        region = np.zeros(shape, bool)
        region[lo : hi + 1] = True
        return region


def frame_depth(scene: SceneData, i: int) -> FrameDepth:
    """The ground truth of frame i of `scene`: its depth file where it has one, else why not
    (the scene has depth for other frames only: NO_SCAN; for none: NO_DEPTH)."""
    if scene.has_depth_at(i):
        d = scene.read_depth(i)
        return FrameDepth(d, sparse=is_sparse(d))
    return FrameDepth(None, note=NO_SCAN if scene.has_depth else NO_DEPTH)
