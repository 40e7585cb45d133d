"""Writers of the KITTI formats the readers of :mod:`workbench.data.kitti` read: calibration
files, velodyne scans and odometry calib.txt, to build KITTI trees for tests and for the
synthetic world's KITTI layouts (workbench.data.synth.writers). Every file is written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = [
    "write_calib_cam_to_cam",
    "write_calib_velo_to_cam",
    "write_calib_imu_to_velo",
    "write_velodyne",
    "write_odometry_calib",
]


def _fmt(values) -> str:
    return " ".join(f"{float(v):.12e}" for v in np.asarray(values).reshape(-1))


def write_calib_cam_to_cam(
    path: str | Path,
    P_rect: dict[int, np.ndarray],
    image_size: tuple[int, int],
    R_rect_00: np.ndarray | None = None,
) -> None:
    """Write calib_cam_to_cam.txt: P_rect_0k (3, 4) per camera k, S_rect_0k = (W, H), R_rect_00."""
    from workbench.atomic import atomic_write_text

    H, W = image_size
    R = np.eye(3) if R_rect_00 is None else R_rect_00
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for k in range(4):
        P = P_rect.get(k, P_rect[min(P_rect)])
        lines += [
            f"S_{k:02d}: {_fmt([W, H])}",
            f"K_{k:02d}: {_fmt(P[:, :3])}",
            f"D_{k:02d}: {_fmt(np.zeros(5))}",
            f"R_{k:02d}: {_fmt(np.eye(3))}",
            f"T_{k:02d}: {_fmt(np.zeros(3))}",
            f"S_rect_{k:02d}: {_fmt([W, H])}",
            f"R_rect_{k:02d}: {_fmt(R if k == 0 else np.eye(3))}",
            f"P_rect_{k:02d}: {_fmt(P)}",
        ]
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_calib_velo_to_cam(path: str | Path, T_cam0_velo: np.ndarray) -> None:
    from workbench.atomic import atomic_write_text

    T = np.asarray(T_cam0_velo, dtype=np.float64)
    text = f"calib_time: 15-Mar-2012 11:37:16\nR: {_fmt(T[:3, :3])}\nT: {_fmt(T[:3, 3])}\n"
    text += "delta_f: 0.000000e+00 0.000000e+00\ndelta_c: 0.000000e+00 0.000000e+00\n"
    atomic_write_text(path, text)


def write_calib_imu_to_velo(path: str | Path, T_velo_imu: np.ndarray) -> None:
    """Write calib_imu_to_velo.txt: R (3x3) and T (3) of T_velo_imu (IMU -> velodyne)."""
    from workbench.atomic import atomic_write_text

    T = np.asarray(T_velo_imu, dtype=np.float64)
    atomic_write_text(path, f"calib_time: 25-May-2012 16:47:16\nR: {_fmt(T[:3, :3])}\nT: {_fmt(T[:3, 3])}\n")


def write_velodyne(path: str | Path, points: np.ndarray) -> None:
    """(N, 3) or (N, 4) points -> a .bin scan (reflectance 0 when absent)."""
    from workbench.atomic import atomic_write_bytes

    pts = np.asarray(points, dtype=np.float32)
    if pts.shape[1] == 3:
        pts = np.concatenate([pts, np.zeros((len(pts), 1), np.float32)], 1)
    atomic_write_bytes(path, np.ascontiguousarray(pts).tobytes())


def write_odometry_calib(
    path: str | Path, P: list[np.ndarray] | np.ndarray, Tr: np.ndarray | None = None
) -> None:
    from workbench.atomic import atomic_write_text

    lines = [f"P{k}: {_fmt(np.asarray(P[k])[:3, :4])}" for k in range(4)]
    lines.append(f"Tr: {_fmt((np.eye(4) if Tr is None else np.asarray(Tr))[:3, :4])}")
    atomic_write_text(path, "\n".join(lines) + "\n")
