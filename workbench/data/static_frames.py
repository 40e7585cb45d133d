"""Static and slow frames of any sequence, found from the images: how far the camera moved.

KITTI's ``static_frames.txt`` names frames of the drives it covers only; a user's own video,
KITTI odometry or 7-Scenes have no such list. This module measures the camera's motion between
two frames from the pixels:

1. DIS optical flow (workbench.flow_kernels) from frame a to frame b, both resized to a fixed
   working width (``work_width``, 416 px: KITTI's training width, so one threshold means the
   same share of the image whatever ``--width`` a preparation writes);
2. the camera ROTATION that best explains that flow (the infinite homography ``K R K^-1``,
   3 parameters, Gauss-Newton with Cauchy weights so that parallax and moving objects pull
   little), on a grid of flow samples;
3. the **parallax**: the median, over the samples, of what the rotation leaves unexplained, in
   pixels at the working width. It is what a depth network learns from (the translation's share
   of the motion): ~0.03 px for a car standing still, and about 0 for a camera that only turns,
   where the plain flow magnitude would be large (kitti_odom_07 starts slowly in a turn: median
   flow 2-11 px a frame over its first 20 frames, parallax 0.8-1.6 px).

Dropping frames (:func:`thin_by_parallax`): a slow stretch is THINNED, not cut. The first frame
is kept; each later frame is compared with the last KEPT frame (not with its neighbour, so a
standing camera never accumulates noise) and kept once that parallax reaches ``min_parallax``.
So the kept frames of a slow stretch are spaced by a real baseline, a standing stretch shrinks
to its first frame, frames of normal motion are all kept, and snippets still span consecutive
kept frames (no run is split). A pair whose flow cannot be fitted (too few finite samples, or
a flat frame without texture) is kept: without evidence nothing is dropped.

Pure numpy + OpenCV.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import cv2
import numpy as np

from workbench.data.resize import resize_image, scaled_K
from workbench.errors import WorkbenchError
from workbench.flow_kernels import FlowConfig, dis_flow

__all__ = [
    "DEFAULT_MIN_PARALLAX",
    "WORK_WIDTH",
    "MotionConfig",
    "rotation_compensated_parallax",
    "FrameMotion",
    "Thinning",
    "thin_by_parallax",
]

WORK_WIDTH = 416
DEFAULT_MIN_PARALLAX = 2.0
"""px at 416 wide. On kitti_odom_07 the car's first ~25 frames (0.09-0.27 m a frame, 1-10 km/h)
give 0.8-1.6 px a frame, driving from frame ~25 on gives 1.9-5.8 px (0.3-0.5 m a frame); a
standing car gives under 0.1 px. 2 px keeps every frame of normal driving and thins the slow
start to about every other frame, so each kept pair has a baseline a 416-wide network sees."""


@dataclasses.dataclass(frozen=True)
class MotionConfig:
    """How frames are measured and dropped (workbench.data.static_frames)."""

    min_parallax: float = DEFAULT_MIN_PARALLAX
    """keep a frame once the rotation-compensated median flow since the last kept frame reaches
    this many pixels at `work_width` (0 = keep every frame)."""
    work_width: int = WORK_WIDTH
    """width the images are resized to for the flow (height by aspect)."""
    grid_step: int = 4
    """px between flow samples of the rotation fit (at the working width)."""
    iterations: int = 4
    """Gauss-Newton rounds of the rotation fit."""
    preset: str = "fast"
    """DIS preset (a name of workbench.flow_kernels.DIS_PRESETS)."""

    def __post_init__(self):
        if not np.isfinite(self.min_parallax) or self.min_parallax < 0:
            raise WorkbenchError(
                f"--min-parallax: must be 0 (off) or a positive number of px, got {self.min_parallax}"
            )
        if self.work_width < 32 or self.grid_step < 1 or self.iterations < 1:
            raise WorkbenchError("MotionConfig: work_width >= 32, grid_step >= 1, iterations >= 1")

    @property
    def enabled(self) -> bool:
        return self.min_parallax > 0


def _small_rotation(w: np.ndarray) -> np.ndarray:
    """(3,) axis-angle -> (3, 3) rotation (Rodrigues)."""
    return cv2.Rodrigues(np.asarray(w, np.float64).reshape(3, 1))[0]


def rotation_compensated_parallax(
    flow: np.ndarray, K: np.ndarray, grid_step: int = 4, iterations: int = 4
) -> tuple[float, np.ndarray]:
    """Median flow left after removing the best-fitting camera rotation.

    flow: (H, W, 2) float [du, dv] from image a to image b; K: (3, 3) of those images
    -> (parallax px (NaN when fewer than 10 finite samples), R (3, 3) with p_b ~ K R K^-1 p_a
    for points at infinity).
    """
    flow = np.asarray(flow, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"flow must be (H, W, 2), got {flow.shape}")
    H, W = flow.shape[:2]
    ys, xs = np.mgrid[grid_step // 2 : H : grid_step, grid_step // 2 : W : grid_step]
    f = flow[ys, xs].reshape(-1, 2)  # (M, 2)
    xs, ys = xs.ravel().astype(np.float64), ys.ravel().astype(np.float64)
    ok = np.all(np.isfinite(f), axis=1)
    if ok.sum() < 10:
        return float("nan"), np.eye(3)
    Kinv = np.linalg.inv(K)
    rays = np.stack([xs[ok], ys[ok], np.ones(int(ok.sum()))], 1) @ Kinv.T  # (M, 3) in image a
    seen = np.stack([xs[ok] + f[ok, 0], ys[ok] + f[ok, 1], np.ones(int(ok.sum()))], 1) @ Kinv.T
    seen = seen[:, :2]  # (M, 2) normalised coordinates in image b
    focal = float(np.sqrt(K[0, 0] * K[1, 1]))
    R = np.eye(3)
    for _ in range(iterations):
        q = rays @ R.T
        x, y = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
        r = seen - np.stack([x, y], 1)  # (M, 2)
        # Jacobian of the projection of exp([w]x) q at w = 0, per coordinate: (M, 3) each
        Jx = np.stack([-x * y, 1 + x * x, -y], 1)
        Jy = np.stack([-(1 + y * y), x * y, x], 1)
        e = np.linalg.norm(r, axis=1) * focal
        scale = max(float(np.median(e)), 0.1)
        w = np.tile(1.0 / (1.0 + (e / scale) ** 2), 2)  # Cauchy: parallax and movers pull little
        J = np.concatenate([Jx, Jy])
        dw = np.linalg.lstsq(J * w[:, None], np.concatenate([r[:, 0], r[:, 1]]) * w, rcond=None)[0]
        R = _small_rotation(dw) @ R
    q = rays @ R.T
    residual = seen - q[:, :2] / q[:, 2:3]
    return float(np.median(np.linalg.norm(residual, axis=1)) * focal), R


@dataclasses.dataclass(frozen=True)
class FrameMotion:
    """One measured pair: frame k against the last kept frame `ref` (indices into the frames)."""

    index: int
    ref: int
    parallax: float
    kept: bool


@dataclasses.dataclass(frozen=True)
class Thinning:
    """The outcome of :func:`thin_by_parallax` on N frames.

    kept: indices of the kept frames, ascending (always includes 0);
    measured: one FrameMotion per frame after the first (empty when off): its parallax against
    the last kept frame before it (its neighbour where that was kept: the per-frame motion).
    """

    n: int
    kept: tuple[int, ...]
    measured: tuple[FrameMotion, ...]
    config: MotionConfig

    @property
    def dropped(self) -> int:
        return self.n - len(self.kept)

    def note(self, scene: str) -> str:
        """One line for a PrepareReport: what was dropped and why."""
        c = self.config
        if not c.enabled:
            return f"{scene}: static-frame detection off (--min-parallax 0)"
        vals = np.array(
            [m.parallax for m in self.measured if m.ref == m.index - 1 and np.isfinite(m.parallax)]
        )
        per = f"; frame-to-frame parallax median {np.median(vals):.2f} px" if vals.size else ""
        return (
            f"{scene}: {self.dropped} of {self.n} frames dropped as static or slow (rotation-compensated "
            f"flow since the last kept frame under {c.min_parallax:g} px at {c.work_width} px wide){per}"
        )


def _work_image(rgb: np.ndarray, width: int) -> np.ndarray:
    h = max(8, int(round(rgb.shape[0] * width / rgb.shape[1])))
    return resize_image(rgb, h, width)


def _textureless(rgb: np.ndarray) -> bool:
    """No grey-level structure to follow (a blank or flat frame): std under 2 grey levels."""
    return float(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).std()) < 2.0


def thin_by_parallax(
    frames: Sequence,
    load_rgb: Callable[[object], np.ndarray],
    K: np.ndarray,
    config: MotionConfig = MotionConfig(),
) -> Thinning:
    """Keep the frames whose parallax since the last kept frame reaches config.min_parallax.

    frames: N frame handles in temporal order; load_rgb(frame) -> (H, W, 3) uint8 RGB at the
    original size, of one size for all frames; K: (3, 3) at that size -> Thinning (the module
    docstring says what is kept). With config.min_parallax 0 every frame is kept, nothing read.
    """
    n = len(frames)
    if not config.enabled or n < 2:
        return Thinning(n, tuple(range(n)), (), config)
    flow_cfg = FlowConfig(preset=config.preset, finest_scale=None)
    first = load_rgb(frames[0])
    ref_img = _work_image(first, config.work_width)
    K_work = scaled_K(K, first.shape[:2], ref_img.shape[:2])
    kept, measured, ref = [0], [], 0
    for k in range(1, n):
        rgb = load_rgb(frames[k])
        if rgb.shape != first.shape:
            raise WorkbenchError(
                f"{frames[k]}: image size {rgb.shape[:2]} differs from the sequence's {first.shape[:2]}"
            )
        img = _work_image(rgb, config.work_width)
        if _textureless(ref_img) or _textureless(img):
            parallax = float("nan")  # a flat image shows no flow whatever the camera did
        else:
            parallax, _ = rotation_compensated_parallax(
                dis_flow(ref_img, img, flow_cfg), K_work, config.grid_step, config.iterations
            )
        keep = not np.isfinite(parallax) or parallax >= config.min_parallax
        measured.append(FrameMotion(k, ref, parallax, keep))
        if keep:
            kept.append(k)
            ref, ref_img = k, img
    return Thinning(n, tuple(kept), tuple(measured), config)
