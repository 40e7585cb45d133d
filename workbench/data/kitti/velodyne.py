"""Velodyne scans and the sparse ground-truth depth map of the Eigen protocol (method.md section 6).

The depth map follows the reference systems (SfMLearner's eval_depth and monodepth2's
export_gt_depth, both ``generate_depth_map(..., vel_depth=True)``): velodyne points with x >= 0
are projected with ``P_rect_0k @ R_rect_00 @ T_cam0_velo``; the depth of a point is its velodyne
forward distance x (``depth_kind="velodyne_x"``, the published convention and the default), or
the camera z of the projection (``depth_kind="camera_z"``, geometrically the z-depth a network
predicts; it differs from x by the velodyne-to-camera offset, about 0.27 m, and the small
rotation); pixel = round(u) - 1, round(v) - 1 (the KITTI development kit's 1-based rounding,
which the reference evaluations keep; ``pixel_offset=0`` drops it);
points outside the image are dropped; where several points land on one pixel the nearest wins;
no interpolation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.data.checked import binary_records, finite_array
from workbench.data.kitti.calibration import read_cam_to_cam, read_velo_to_cam

__all__ = ["read_velodyne", "DEPTH_KINDS", "velodyne_depth_map", "raw_depth_map"]

DEPTH_KINDS = ("velodyne_x", "camera_z")
"""Ground-truth depth of a velodyne point: its forward distance x (published) or the camera z."""


def read_velodyne(path: str | Path) -> np.ndarray:
    """A velodyne scan (.bin, float32 x, y, z, reflectance: 16 bytes a point) -> (N, 4) float32,
    N >= 1, every value finite; a WorkbenchError naming the file otherwise (empty, truncated,
    NaN or inf)."""
    path = Path(path)
    binary_records(path, 16, "velodyne scan", "(x, y, z, reflectance) point")
    data = np.fromfile(path, dtype=np.float32).reshape(-1, 4)
    return finite_array(data, path, "velodyne scan", shape=(None, 4), dtype=None)


def velodyne_depth_map(
    points: np.ndarray,
    T_cam0_velo: np.ndarray,
    R_rect_00: np.ndarray,
    P_rect: np.ndarray,
    image_size: tuple[int, int],
    pixel_offset: int = 1,
    depth_kind: str = "velodyne_x",
) -> np.ndarray:
    """Project velodyne points into a rectified camera: the sparse ground-truth depth map.

    points: (N, 3+) velodyne frame; T_cam0_velo: (4, 4); R_rect_00: (3, 3); P_rect: (3, 4);
    image_size: (H, W) -> depth (H, W) float32 metres, 0 where no point landed.
    pixel_offset: 1 (the protocol: pixel = round(u) - 1, as the KITTI devkit, SfMLearner and
    monodepth2 do) or 0 (pixel = round(u), exact for pixel centres at integer coordinates, e.g.
    the synthetic world; the reference protocol's ground truth sits one pixel up and left).
    depth_kind: "velodyne_x" (the published convention) or "camera_z" (see the module docstring).
    """
    if depth_kind not in DEPTH_KINDS:
        raise ValueError(f"depth_kind must be one of {DEPTH_KINDS}, got {depth_kind!r}")
    H, W = image_size
    pts = np.asarray(points, dtype=np.float64)[:, :3]
    pts = pts[pts[:, 0] >= 0]  # in front of the velodyne (x forward)
    R_rect = np.eye(4)
    R_rect[:3, :3] = R_rect_00
    P_velo_to_img = np.asarray(P_rect, dtype=np.float64) @ R_rect @ np.asarray(T_cam0_velo, dtype=np.float64)
    # (N, 3) x (3, 4) written out: a tall-skinny BLAS matmul is slow on a busy machine
    x, y, w = (
        P_velo_to_img[r, 0] * pts[:, 0]
        + P_velo_to_img[r, 1] * pts[:, 1]
        + P_velo_to_img[r, 2] * pts[:, 2]
        + P_velo_to_img[r, 3]
        for r in range(3)
    )
    z = w if depth_kind == "camera_z" else pts[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(x / w) - pixel_offset  # KITTI devkit: 1-based pixel rounding
        v = np.round(y / w) - pixel_offset
    ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (v >= 0) & (u < W) & (v < H)
    u, v, z = u[ok].astype(np.int64), v[ok].astype(np.int64), z[ok]
    # Several points on one pixel: the nearest wins (sort by pixel, then depth; keep each first).
    lin = v * W + u
    order = np.lexsort((z, lin))
    lin, z = lin[order], z[order]
    first = np.ones(len(lin), dtype=bool)
    first[1:] = lin[1:] != lin[:-1]
    depth = np.zeros(H * W, dtype=np.float64)
    depth[lin[first]] = z[first]
    depth[depth < 0] = 0
    return depth.reshape(H, W).astype(np.float32)


def raw_depth_map(
    raw_root: str | Path,
    date: str,
    drive: str,
    frame: str | int,
    cam: int = 2,
    pixel_offset: int = 1,
    depth_kind: str = "velodyne_x",
) -> np.ndarray:
    """The Eigen-protocol ground truth of one KITTI raw frame: (H, W) float32 metres, 0 = none.
    `drive` is the folder name ``<date>_drive_<nnnn>_sync``; H, W from S_rect_0{cam};
    pixel_offset and depth_kind as :func:`velodyne_depth_map`."""
    raw_root = Path(raw_root)
    cal = read_cam_to_cam(raw_root / date / "calib_cam_to_cam.txt", cam)
    T = read_velo_to_cam(raw_root / date / "calib_velo_to_cam.txt")
    fid = int(frame)
    velo = read_velodyne(raw_root / date / drive / "velodyne_points" / "data" / f"{fid:010d}.bin")
    return velodyne_depth_map(velo, T, cal.R_rect_00, cal.P_rect, cal.image_size, pixel_offset, depth_kind)
