"""A simulated 64-beam LiDAR mounted as on KITTI's car (Velodyne HDL-64E).

Velodyne frame: x forward, y left, z up. Its calibration to the camera, ``X_cam = R X_velo + T``,
is KITTI-like: the axes permuted (cam x = -velo y, cam y = -velo z, cam z = velo x) and turned
by a fraction of a degree, the sensor 0.27 m behind and 0.08 m above the camera (so about
1.73 m above the road). The rendered camera is KITTI's cam 2 and coincides with the reference
camera cam 0 (rectification is the identity and P_rect_02 has no baseline term), so the same
R, T map velodyne points into the rendered image.

A scan is one ray per beam and azimuth step, cast at the frame's instant (no rolling shutter),
kept up to 120 m; each point carries its material's reflectance.
"""

from __future__ import annotations

import numpy as np

from workbench.geometry_np import euler_to_rotation

__all__ = ["T_CAM_VELO", "velo_to_cam", "beam_directions", "scan", "MAX_RANGE"]

MAX_RANGE = 120.0
ELEVATION_DEG = (2.0, -24.9)  # HDL-64E vertical field of view
BEAMS = 64


def velo_to_cam() -> tuple[np.ndarray, np.ndarray]:
    """KITTI-style calib_velo_to_cam: R (3, 3), T (3,) with ``X_cam = R X_velo + T``."""
    axes = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    turn_z, turn_y, turn_x = (
        euler_to_rotation(np.deg2rad(a)) for a in ([0, 0, 0.4], [0, -0.3, 0], [0.2, 0, 0])
    )
    R = axes @ turn_z @ turn_y @ turn_x
    T = np.array([-0.004, -0.076, -0.272])
    return R, T


def _T_cam_velo() -> np.ndarray:
    R, T = velo_to_cam()
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, T
    return M


T_CAM_VELO = _T_cam_velo()


def beam_directions(azimuths: int) -> np.ndarray:
    """Unit ray directions in the velodyne frame, beam-major. -> (64 * azimuths, 3)."""
    el = np.deg2rad(np.linspace(ELEVATION_DEG[0], ELEVATION_DEG[1], BEAMS))[:, None]
    az = (2 * np.pi * np.arange(azimuths) / azimuths)[None, :]
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el) * np.ones_like(az)], -1)
    return d.reshape(-1, 3)


def scan(renderer, frame: int, directions: np.ndarray) -> np.ndarray:
    """One LiDAR scan at `frame`: (P, 4) float32 [x, y, z, reflectance] in the velodyne frame.

    renderer: a :class:`workbench.data.synth.render.Renderer`; directions: (N, 3) from
    :func:`beam_directions`."""
    from workbench.data.synth.render import rotate_soa

    T_world_velo = renderer.layout.T_world_cam[frame] @ T_CAM_VELO
    rays = np.empty((len(directions), 6), np.float32)
    rays[:, :3] = T_world_velo[:3, 3]
    rays[:, 3:] = rotate_soa(T_world_velo[:3, :3], np.ascontiguousarray(directions.T, dtype=np.float32)).T
    hits = renderer.cast_rays(rays, frame)
    keep = np.isfinite(hits.t) & (hits.t <= MAX_RANGE)
    r = hits.t[keep].astype(np.float64)
    pts = directions[keep] * r[:, None]
    refl = renderer.reflectance(hits)[keep]
    return np.concatenate([pts, refl[:, None]], 1).astype(np.float32)
