"""Image conversions for recordings: network images to uint8, colour maps, JPEG and PNG codecs.

Everything here is numpy in, numpy or bytes out (OpenCV does the encoding); no rerun import.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

__all__ = [
    "to_numpy",
    "rgb_uint8",
    "colorize",
    "encode_jpeg",
    "encode_png",
    "encode_auto_mask_png",
    "decode_image",
    "encode_depth_png",
    "decode_depth_png",
    "DEPTH_PNG_MAX",
]

ColormapName = Literal["turbo", "magma", "viridis", "inferno", "gray"]
_CV_MAPS = {
    "turbo": cv2.COLORMAP_TURBO,
    "magma": cv2.COLORMAP_MAGMA,
    "viridis": cv2.COLORMAP_VIRIDIS,
    "inferno": cv2.COLORMAP_INFERNO,
}
# uint16 code of the largest depth of an image (0 stays "no depth"). 12 bits: a step of 1/4095
# of the image's largest depth (2 cm at 80 m). Finer codes mostly store the noise of a young
# network's depth: 90 KB instead of 64 KB a 128x416 image.
DEPTH_PNG_MAX = 4095


def to_numpy(x) -> np.ndarray:
    """A tensor (any device, any dtype, detached or not) or array-like -> numpy array."""
    if hasattr(x, "detach"):
        x = x.detach()
        if x.dtype.is_floating_point and x.element_size() < 4:  # float16 / bfloat16
            x = x.float()
        return x.cpu().numpy()
    return np.asarray(x)


def rgb_uint8(img) -> np.ndarray:
    """A network image to displayable RGB.

    img: (3, H, W) float in [-1, 1] (the networks' scale), or (H, W, 3) uint8 (passed through)
    -> (H, W, 3) uint8, C-contiguous
    """
    a = to_numpy(img)
    if a.dtype == np.uint8:
        if a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"uint8 image: expected (H, W, 3), got {a.shape}")
        return np.ascontiguousarray(a)
    if a.ndim != 3 or a.shape[0] != 3:
        raise ValueError(f"float image: expected (3, H, W) in [-1, 1], got {a.shape}")
    out = np.clip((a.transpose(1, 2, 0) + 1.0) * 127.5 + 0.5, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(out)


def colorize(
    values,
    vmin: float | None = None,
    vmax: float | None = None,
    cmap: ColormapName = "turbo",
    invalid=None,
) -> np.ndarray:
    """Scalar map to RGB through a colour map.

    values: (H, W) float; vmin/vmax default to the 2nd/98th percentiles of the finite values;
    invalid: optional (H, W) bool, drawn black -> (H, W, 3) uint8
    """
    v = to_numpy(values).astype(np.float32)
    if v.ndim == 3 and v.shape[0] == 1:
        v = v[0]
    if v.ndim != 2:
        raise ValueError(f"colorize: expected (H, W), got {v.shape}")
    finite = np.isfinite(v)
    if invalid is not None:
        finite &= ~to_numpy(invalid).astype(bool).reshape(v.shape)
    vals = v[finite]
    lo = float(np.percentile(vals, 2)) if vmin is None and vals.size else (vmin if vmin is not None else 0.0)
    hi = float(np.percentile(vals, 98)) if vmax is None and vals.size else (vmax if vmax is not None else 1.0)
    if hi <= lo:
        hi = lo + 1e-6
    u8 = np.clip((np.nan_to_num(v) - lo) / (hi - lo) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if cmap == "gray":
        rgb = np.repeat(u8[:, :, None], 3, axis=2)
    else:
        rgb = cv2.applyColorMap(u8, _CV_MAPS[cmap])[:, :, ::-1]
    rgb = np.ascontiguousarray(rgb)
    rgb[~finite] = 0
    return rgb


def encode_jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG bytes."""
    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    )
    if not ok:  # pragma: no cover - OpenCV only fails on invalid input
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def encode_png(img: np.ndarray) -> bytes:
    """(H, W) uint8/uint16 or (H, W, 3) uint8 RGB -> PNG bytes (lossless)."""
    a = np.ascontiguousarray(img[:, :, ::-1] if img.ndim == 3 else img)
    ok, buf = cv2.imencode(".png", a, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:  # pragma: no cover
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def encode_auto_mask_png(margin) -> bytes:
    """Auto-mask margin (H, W) (``losses.automask.auto_mask_margin``; -inf or NaN where no source
    is valid) -> PNG, 255 where it is >= 0 (monodepth2 masks the pixel out: the unwarped source
    does at least as well as the warp), 0 elsewhere."""
    m = to_numpy(margin).astype(np.float64)
    return encode_png((np.isfinite(m) & (m >= 0)).astype(np.uint8) * 255)


def decode_image(data: bytes) -> np.ndarray:
    """JPEG/PNG bytes -> (H, W, 3) uint8 RGB, or (H, W) for single-channel PNGs (uint8/uint16)."""
    a = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if a is None:
        raise ValueError("not a decodable image")
    if a.ndim == 3:
        a = a[:, :, 2::-1] if a.shape[2] >= 3 else a[:, :, 0]
    return np.ascontiguousarray(a)


def encode_depth_png(depth) -> tuple[bytes, float]:
    """Depth map to a 16-bit PNG and its scale ``meter`` (codes per metre, Rerun's convention).

    depth: (H, W) float, 0 or non-finite = no depth -> (png bytes, meter). The largest depth maps
    to DEPTH_PNG_MAX: the quantisation step is max(depth) / DEPTH_PNG_MAX.
    """
    d = to_numpy(depth).astype(np.float32)
    if d.ndim == 3 and d.shape[0] == 1:
        d = d[0]
    d = np.where(np.isfinite(d) & (d > 0), d, 0.0)
    dmax = float(d.max()) if d.size else 0.0
    meter = DEPTH_PNG_MAX / dmax if dmax > 0 else 1.0
    codes = np.clip(np.rint(d * meter), 0, 65535).astype(np.uint16)
    return encode_png(codes), float(meter)


def decode_depth_png(data: bytes, meter: float) -> np.ndarray:
    """Inverse of :func:`encode_depth_png`: -> (H, W) float32 metres (0 = no depth)."""
    codes = decode_image(data)
    return codes.astype(np.float32) / np.float32(meter)
