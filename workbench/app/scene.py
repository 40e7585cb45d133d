"""The 3D side of the app: point clouds, trajectories and frustums, and the pure geometry behind
them (back-projection to world points, trajectories chained from snippet poses, picking a pixel
with a ray).

Scene-graph names (the browser test reads them from ``window.__viserMutable.nodeRefFromName``):
``/clouds/<model>``, ``/clouds/ground_truth``, ``/frustums/ground_truth/{target,source_<k>}``,
``/frustums/<model>``, ``/trajectories/<model>``, ``/trajectories/ground_truth``,
``/epipolar/<model>``.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence

import numpy as np

from workbench.app.images import GT_COLOR, MODEL_COLORS, Range, colorize_range
from workbench.geometry_np import (
    invert_pose,
    least_squares_scale,
    relative_pose,
    rotation_to_quaternion,
    to_normalized,
)
from workbench.memo import BoundedCache

__all__ = [
    "GT_NAME",
    "node_name",
    "cloud_points",
    "chain_trajectory",
    "align_scale",
    "pick_pixel",
    "rotation_to_wxyz",
    "SceneView",
    "CloudSpec",
]

GT_NAME = "ground truth"
MAX_POINTS = 120_000  # per cloud; larger images are subsampled on a regular pixel grid


def node_name(name: str) -> str:
    """A model name as a scene-graph path component."""
    return "ground_truth" if name == GT_NAME else re.sub(r"[^A-Za-z0-9_.-]", "_", name)


# shared by the render thread and the point-cloud worker (workbench.memo)
_RAYS = BoundedCache(16)


def _rays(K: np.ndarray, H: int, W: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Cached K^-1 [u, v, 1] of the pixel grid: rays (M, 3) float32, pix (M, 2) int (read-only)."""

    def make():
        v, u = np.mgrid[0:H:stride, 0:W:stride]
        pix = np.stack([u.ravel(), v.ravel()], 1)
        rays = np.ascontiguousarray(to_normalized(pix, K), np.float32)  # (M, 3)
        rays.setflags(write=False)
        pix.setflags(write=False)
        return rays, pix

    return _RAYS.get_or_make((H, W, stride, tuple(np.round(K, 9).ravel())), make)


def cloud_points(
    depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, max_depth: float, stride: int = 1
):
    """Back-project a depth map to world points.

    depth: (H, W) metres (0 / NaN = none), K: (3, 3), T_world_cam: (4, 4)
    -> points (M, 3) float32 world, pix (M, 2) int (u, v) of each point.
    """
    H, W = depth.shape
    rays, pix = _rays(K, H, W, stride)
    d = np.ascontiguousarray(np.asarray(depth, np.float32)[0:H:stride, 0:W:stride]).ravel()
    with np.errstate(invalid="ignore"):
        ok = (d > 1e-3) & (d <= max_depth)  # False for NaN
    rays, d, pix = rays[ok], d[ok], pix[ok]
    R = T_world_cam[:3, :3].astype(np.float32)
    t = T_world_cam[:3, 3].astype(np.float32)
    world = np.empty_like(rays)
    for k in range(3):  # elementwise, not a BLAS call: small matmuls thread badly on a busy machine
        world[:, k] = (rays[:, 0] * R[k, 0] + rays[:, 1] * R[k, 1] + rays[:, 2] * R[k, 2]) * d + t[k]
    return world, pix


def chain_trajectory(T_src_tgt: np.ndarray, offsets: Sequence[int], anchor: np.ndarray | None) -> np.ndarray:
    """Camera-to-world poses chained from snippet poses.

    T_src_tgt: (N, S, 4, 4) (NaN = none), offsets: (S,) source offsets, anchor: (N, 4, 4) ground
    truth to start from (frame 0's pose, and where a step is missing the chain restarts from it)
    or None -> (N, 4, 4) T_world_cam; frames that cannot be reached are NaN.
    """
    n = T_src_tgt.shape[0]
    step = min(o for o in offsets if o > 0)
    j_back = list(offsets).index(-step)  # source at i - step of target i: T_{i-step <- i}
    j_fwd = list(offsets).index(step)  # source at i + step of target i: T_{i+step <- i}
    out = np.full((n, 4, 4), np.nan)
    for i in range(n):
        prev = i - step
        rel = None
        if prev >= 0:
            if np.isfinite(T_src_tgt[i, j_back]).all():
                rel = T_src_tgt[i, j_back]
            elif np.isfinite(T_src_tgt[prev, j_fwd]).all():
                rel = invert_pose(T_src_tgt[prev, j_fwd])
        if rel is not None and np.isfinite(out[prev]).all():
            out[i] = out[prev] @ rel
        elif anchor is not None:
            out[i] = anchor[i]
        elif i < step:
            out[i] = np.eye(4)
    return out


def align_scale(pred: np.ndarray, gt: np.ndarray | None, offsets: Sequence[int]) -> float:
    """One scale for a monocular trajectory: least squares of the step translations against the
    ground truth's, ``s = sum(gt . pred) / sum(pred . pred)``; 1 without ground truth."""
    if gt is None:
        return 1.0
    step = min(o for o in offsets if o > 0)
    a = relative_pose(pred[step:], pred[:-step])  # T_{i-step <- i}
    b = relative_pose(gt[step:], gt[:-step])
    tp, tg = a[:, :3, 3], b[:, :3, 3]
    ok = np.isfinite(tp).all(1) & np.isfinite(tg).all(1)
    s = least_squares_scale(tp[ok], tg[ok])
    return 1.0 if s is None else s


def scale_trajectory(
    pred: np.ndarray, s: float, offsets: Sequence[int], anchor: np.ndarray | None
) -> np.ndarray:
    """Re-chain `pred` with every step translation multiplied by `s` (frame 0 stays put)."""
    step = min(o for o in offsets if o > 0)
    out = pred.copy()
    for i in range(step, len(pred)):
        rel = relative_pose(pred[i], pred[i - step])  # T_{i-step <- i}
        if not np.isfinite(rel).all() or not np.isfinite(out[i - step]).all():
            continue
        rel[:3, 3] *= s
        out[i] = out[i - step] @ rel
    return out


def pick_pixel(origin, direction, points: np.ndarray, pix: np.ndarray, max_angle: float = 0.05):
    """The pixel (u, v) of the point nearest (in angle) to a click ray, or None.

    origin, direction: (3,), points: (M, 3), pix: (M, 2)
    """
    if len(points) == 0:
        return None
    o = np.asarray(origin, np.float64)
    d = np.asarray(direction, np.float64)
    d = d / max(np.linalg.norm(d), 1e-12)
    rel = points.astype(np.float64) - o
    along = rel @ d
    dist = np.linalg.norm(rel - along[:, None] * d, axis=1)
    angle = np.where(along > 0, dist / np.maximum(along, 1e-9), np.inf)
    k = int(np.argmin(angle))
    if not np.isfinite(angle[k]) or angle[k] > max_angle:
        return None
    return int(pix[k, 0]), int(pix[k, 1])


def rotation_to_wxyz(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (4,) quaternion [w, x, y, z] (viser's order; geometry_np's is [x, y, z, w])."""
    return np.roll(rotation_to_quaternion(R), 1)


@dataclasses.dataclass
class CloudSpec:
    """One cloud to draw: world points (M, 3), their colours (M, 3) uint8."""

    points: np.ndarray
    colors: np.ndarray


class SceneView:
    """Owns the 3D scene nodes; every method is called under the app's render lock and inside
    ``server.atomic()``. Nodes are created once and updated in place."""

    def __init__(self, server, model_names: Sequence[str], n_sources: int):
        self.server = server
        self.models = list(model_names)
        self.n_sources = n_sources
        self.clouds: dict[str, object] = {}
        self.frustums: dict[str, object] = {}
        self.trajectories: dict[str, object] = {}
        self.markers: dict[str, object] = {}
        self._frustum_key: dict[str, tuple] = {}
        server.scene.set_up_direction("-y")  # camera frames are x right, y down, z forward

    def color_of(self, name: str) -> tuple[int, int, int]:
        if name == GT_NAME:
            return GT_COLOR
        return MODEL_COLORS[self.models.index(name) % len(MODEL_COLORS)]

    def set_cloud(self, name: str, spec: CloudSpec | None, visible: bool, point_size: float) -> None:
        path = f"/clouds/{node_name(name)}"
        if spec is None or len(spec.points) == 0:
            spec = CloudSpec(np.zeros((1, 3), np.float32), np.zeros((1, 3), np.uint8))
            visible = False
        h = self.clouds.get(name)
        if h is None:
            self.clouds[name] = self.server.scene.add_point_cloud(
                path,
                spec.points,
                spec.colors,
                point_size=point_size,
                precision="float32",
                point_shape="rounded",
                visible=visible,
            )
            return
        h.points = spec.points
        h.colors = spec.colors
        h.point_size = point_size
        h.visible = visible

    def set_frustum(
        self,
        key: str,
        T_world_cam: np.ndarray | None,
        K: np.ndarray,
        size: tuple[int, int],
        scale: float,
        color,
        image: np.ndarray | None = None,
        visible: bool = True,
    ) -> None:
        """A camera frustum at T_world_cam (4, 4); `image` (H, W, 3) uint8 drawn on it."""
        path = f"/frustums/{key}"
        H, W = size
        ok = T_world_cam is not None and np.isfinite(T_world_cam).all()
        wxyz = rotation_to_wxyz(T_world_cam[:3, :3]) if ok else np.array([1.0, 0, 0, 0])
        pos = T_world_cam[:3, 3] if ok else np.zeros(3)
        h = self.frustums.get(key)
        if h is None:
            fov = 2 * np.arctan2(H / 2, K[1, 1])
            self.frustums[key] = self.server.scene.add_camera_frustum(
                path,
                fov=float(fov),
                aspect=W / H,
                scale=scale,
                color=color,
                image=image,
                format="jpeg",
                jpeg_quality=80,
                wxyz=wxyz,
                position=pos,
                visible=ok and visible,
                thickness=scale * 0.03,
            )
            return
        h.wxyz = wxyz
        h.position = pos
        h.visible = ok and visible
        if image is not None:
            h.image = image

    def set_trajectory(self, name: str, T_world_cam: np.ndarray, visible: bool, scale: float) -> None:
        """Polyline through the camera centres (N, 4, 4), drawn as line segments."""
        c = T_world_cam[:, :3, 3]
        ok = np.isfinite(c).all(1)
        seg = np.stack([c[:-1], c[1:]], 1)[ok[:-1] & ok[1:]]
        if len(seg) == 0:
            seg = np.zeros((1, 2, 3))
            visible = False
        path = f"/trajectories/{node_name(name)}"
        h = self.trajectories.get(name)
        if h is not None:
            h.remove()
        self.trajectories[name] = self.server.scene.add_line_segments(
            path,
            seg.astype(np.float32),
            self.color_of(name),
            thickness=scale * 0.02,
            visible=visible,
        )

    def set_marker(self, name: str, point: np.ndarray | None, scale: float) -> None:
        """A small sphere at the picked pixel's 3D point under model `name` (or hidden)."""
        path = f"/epipolar/{node_name(name)}"
        h = self.markers.get(name)
        ok = point is not None and np.isfinite(point).all()
        if h is None:
            h = self.server.scene.add_icosphere(
                path, radius=scale * 0.05, color=self.color_of(name), visible=False
            )
            self.markers[name] = h
        if ok:
            h.position = tuple(float(x) for x in point)
        h.visible = bool(ok)


def error_colors(err: np.ndarray, rng: Range) -> np.ndarray:
    """Per-point abs-rel error (M,) -> (M, 3) uint8 colours (the montage's error map colours)."""
    return colorize_range(err.reshape(1, -1), rng).reshape(-1, 3)
