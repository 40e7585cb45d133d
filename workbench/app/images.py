"""Pure image helpers of the app: colour maps with fixed ranges, labelled tiles, the montage.

Every map the app shows goes through :func:`colorize_range` with a range chosen once per scene (depth)
or once for the whole app (errors, weights), so the same colour means the same value in every
model's column.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from workbench.geometry_np import clip_lines_to_image

__all__ = [
    "MODEL_COLORS",
    "Range",
    "colorize_range",
    "colorize_depth",
    "colorize_ids",
    "MOTION_CLASS_COLORS",
    "colorize_classes",
    "draw_legend",
    "label_tile",
    "blank_tile",
    "montage",
    "draw_marker",
    "draw_line",
]

# One colour per model, in command-line order (trajectories, frustums, markers); ground truth is white.
MODEL_COLORS: tuple[tuple[int, int, int], ...] = (
    (255, 127, 14),
    (31, 119, 180),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
)
GT_COLOR = (240, 240, 240)
_NAN_RGB = np.array([40, 40, 40], np.uint8)  # no value (sky, no prediction, invalid warp)

_CMAPS = {
    "turbo": cv2.COLORMAP_TURBO,
    "magma": cv2.COLORMAP_MAGMA,
    "viridis": cv2.COLORMAP_VIRIDIS,
    "inferno": cv2.COLORMAP_INFERNO,
}
_LUTS: dict[str, np.ndarray] = {}


def _lut(name: str) -> np.ndarray:
    """(256, 3) uint8 RGB lookup table of an OpenCV colour map."""
    if name not in _LUTS:
        ramp = np.arange(256, dtype=np.uint8).reshape(256, 1)
        bgr = cv2.applyColorMap(ramp, _CMAPS[name]).reshape(256, 3)
        _LUTS[name] = np.ascontiguousarray(bgr[:, ::-1])
    return _LUTS[name]


@dataclasses.dataclass(frozen=True)
class Range:
    """A fixed value range of a colour map: values at `lo` get the first colour, at `hi` the last."""

    lo: float
    hi: float
    cmap: str = "turbo"


def colorize_range(values: np.ndarray, rng: Range) -> np.ndarray:
    """values: (H, W) float (NaN = no value) -> (H, W, 3) uint8 RGB, clipped to the range."""
    v = np.asarray(values, dtype=np.float32)
    span = max(rng.hi - rng.lo, 1e-12)
    scaled = (v - np.float32(rng.lo)) * np.float32(255.0 / span)
    finite = np.isfinite(scaled)
    np.clip(scaled, 0, 255, out=scaled)
    idx = np.nan_to_num(scaled, nan=0.0).astype(np.uint8)
    if idx.ndim == 1:
        idx = idx[None]
    out = cv2.cvtColor(cv2.applyColorMap(idx, _CMAPS[rng.cmap]), cv2.COLOR_BGR2RGB).reshape(v.shape + (3,))
    if not finite.all():
        out[~finite] = _NAN_RGB
    return out


def colorize_depth(depth: np.ndarray, rng: Range) -> np.ndarray:
    """depth: (H, W) metres (0 or NaN = none) -> RGB, coloured by inverse depth so near things
    stand out; `rng` holds the depth range in metres (lo = near)."""
    d = np.asarray(depth, dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.float32(1.0) / d
    inv[~(d > 0)] = np.nan
    return colorize_range(inv, Range(1.0 / rng.hi, 1.0 / rng.lo, rng.cmap))


def colorize_ids(ids: np.ndarray) -> np.ndarray:
    """Moving-object ids (H, W), 0 = static -> RGB: static dark, each object its own colour."""
    ids = np.asarray(ids)
    out = np.full(ids.shape + (3,), 30, np.uint8)
    palette = np.array(MODEL_COLORS[::-1] + ((255, 255, 0), (0, 255, 255)), np.uint8)
    moving = ids > 0
    out[moving] = palette[(ids[moving] - 1) % len(palette)]
    return out


# workbench.diagnostics.MOTION_CLASSES (codes 1, 2, 3): across the epipolar lines (an epipolar
# test can see it), along them (it cannot), with the camera (image motion like a point at infinity)
MOTION_CLASS_COLORS: dict[str, tuple[int, int, int]] = {
    "across": (230, 60, 60),
    "along": (250, 200, 40),
    "with-camera": (70, 150, 255),
}


def colorize_classes(classes: np.ndarray) -> np.ndarray:
    """Motion classes (H, W) (0 static, 1 across, 2 along, 3 with-camera) -> RGB, static dark."""
    classes = np.asarray(classes)
    out = np.full(classes.shape + (3,), 30, np.uint8)
    for code, rgb in enumerate(MOTION_CLASS_COLORS.values(), start=1):
        out[classes == code] = rgb
    return out


def draw_legend(img: np.ndarray, items: dict[str, tuple[int, int, int]]) -> None:
    """Coloured boxes with their names along the bottom of `img` (H, W, 3) uint8, in place."""
    H = img.shape[0]
    x = 4
    for name, rgb in items.items():
        cv2.rectangle(img, (x, H - 13), (x + 9, H - 4), tuple(int(c) for c in rgb), -1)
        cv2.putText(
            img, name, (x + 12, H - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (235, 235, 235), 1, cv2.LINE_AA
        )
        x += 18 + 7 * len(name)


def _fit(img: np.ndarray, height: int, width: int) -> np.ndarray:
    if img.shape[:2] == (height, width):
        return img
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)


def label_tile(img: np.ndarray, text: str, height: int, width: int, strip: int = 20) -> np.ndarray:
    """An RGB tile of size (strip + height, width, 3) with `text` written above the image."""
    tile = np.full((strip + height, width, 3), 24, np.uint8)
    tile[strip:] = _fit(np.ascontiguousarray(img[..., :3]), height, width)
    scale = max(0.35, min(0.5, strip / 40.0))
    while scale > 0.3 and cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] > width - 8:
        scale -= 0.02  # long labels shrink to fit their tile
    cv2.putText(tile, text, (5, strip - 6), cv2.FONT_HERSHEY_SIMPLEX, scale, (235, 235, 235), 1, cv2.LINE_AA)
    return tile


def blank_tile(height: int, width: int, text: str = "") -> np.ndarray:
    img = np.full((height, width, 3), 24, np.uint8)
    if text:
        cv2.putText(
            img, text, (8, height // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (150, 150, 150), 1, cv2.LINE_AA
        )
    return img


def montage(rows: list[list[np.ndarray]], gap: int = 3) -> np.ndarray:
    """Tiles (each (h, w, 3), one height per row) laid out row by row, left-aligned -> RGB image."""
    rows = [r for r in rows if r]
    width = max(sum(t.shape[1] for t in r) + gap * (len(r) - 1) for r in rows)
    height = sum(r[0].shape[0] for r in rows) + gap * (len(rows) - 1)
    out = np.full((height, width, 3), 12, np.uint8)
    y = 0
    for r in rows:
        x = 0
        for t in r:
            out[y : y + t.shape[0], x : x + t.shape[1]] = t
            x += t.shape[1] + gap
        y += r[0].shape[0] + gap
    return out


def draw_marker(img: np.ndarray, uv: tuple[float, float], color, radius: int = 4) -> None:
    """Draw a ring at pixel (u, v) in place (skipped when not finite)."""
    u, v = uv
    if np.isfinite(u) and np.isfinite(v):
        cv2.circle(img, (int(round(u)), int(round(v))), radius, tuple(int(c) for c in color), 1, cv2.LINE_AA)


def draw_line(img: np.ndarray, line: np.ndarray, color) -> None:
    """Draw the image line a u + b v + c = 0 (line: (3,)) across `img` in place, between its
    crossings of the image border (``workbench.geometry_np.clip_lines_to_image``); nothing where
    it misses the image."""
    segments, hit = clip_lines_to_image(np.asarray(line, np.float64)[None], *img.shape[:2])
    if hit[0]:
        (u0, v0), (u1, v1) = segments[0]
        cv2.line(
            img,
            (int(round(u0)), int(round(v0))),
            (int(round(u1)), int(round(v1))),
            tuple(int(c) for c in color),
            1,
            cv2.LINE_AA,
        )
