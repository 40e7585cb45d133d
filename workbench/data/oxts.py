"""KITTI raw OXTS (GPS/IMU) files and the camera poses they give, as the KITTI development kit
computes them (its ``loadOxtsliteData`` / ``convertOxtsToPose``, also pykitti's).

A drive's ``oxts/data/%010d.txt`` holds one line of 30 numbers per image frame
(:data:`OXTS_FIELDS`; ``oxts/dataformat.txt`` of every drive explains them): latitude and
longitude in degrees, altitude in metres, roll / pitch / yaw in radians (yaw 0 = east,
counter-clockwise), velocities, accelerations, angular rates, accuracies and the receiver's
status codes. Only the first six make a pose:

- the Mercator scale ``s = cos(lat0 * pi / 180)`` of the first frame of the sequence,
- the position ``tx = s * r * lon * pi / 180``, ``ty = s * r * log(tan((90 + lat) * pi / 360))``,
  ``tz = alt``, with the earth radius ``r = 6378137`` m (x east, y north, z up, metres),
- the rotation ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``,

giving ``T_world_imu`` (:func:`poses_from_oxts`; the IMU frame is x forward, y left, z up). The
rectified camera X then follows from the drive's calibration (:func:`camera_poses_from_oxts`):
``T_camX_imu = T_camX_rect0 @ T_rect0_cam0 @ T_cam0_velo @ T_velo_imu`` with ``T_velo_imu`` of
calib_imu_to_velo.txt, ``T_cam0_velo`` of calib_velo_to_cam.txt, ``T_rect0_cam0 = R_rect_00``
of calib_cam_to_cam.txt and ``T_camX_rect0`` a shift along x by ``P_rect_0X[0, 3] / P_rect_0X[0,
0]`` (the devkit's and pykitti's baseline; it leaves out the millimetres of P_rect's other
translation entries). The poses are returned relative to the first frame's camera, in the
project's conventions (DEVELOPERS.md "Conventions": ``T_world_cam``, camera x right, y down,
z forward; the world is the first frame's camera), as poses.txt holds them.

Every reader refuses a damaged file with one line naming it (workbench.data.checked).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.data.checked import finite_array, parse_numbers, read_text_file, rigid_poses
from workbench.errors import WorkbenchError

__all__ = [
    "OXTS_FIELDS",
    "EARTH_RADIUS_M",
    "LAT",
    "LON",
    "ALT",
    "ROLL",
    "PITCH",
    "YAW",
    "oxts_folder",
    "has_oxts",
    "oxts_path",
    "read_oxts_file",
    "read_oxts_drive",
    "mercator_scale",
    "poses_from_oxts",
    "camera_from_imu",
    "camera_poses_from_oxts",
    "write_oxts_file",
]

OXTS_FIELDS = (
    "lat",
    "lon",
    "alt",
    "roll",
    "pitch",
    "yaw",
    "vn",
    "ve",
    "vf",
    "vl",
    "vu",
    "ax",
    "ay",
    "az",
    "af",
    "al",
    "au",
    "wx",
    "wy",
    "wz",
    "wf",
    "wl",
    "wu",
    "pos_accuracy",
    "vel_accuracy",
    "navstat",
    "numsats",
    "posmode",
    "velmode",
    "orimode",
)
"""The 30 values of an OXTS line, in file order."""

EARTH_RADIUS_M = 6378137.0
"""The earth radius of the KITTI development kit's Mercator projection (WGS84's equatorial)."""

LAT, LON, ALT, ROLL, PITCH, YAW = range(6)
"""Indices of the values that make a pose, into a packet (:data:`OXTS_FIELDS`)."""

_ANGLE_SLACK = 1e-3  # radians beyond the documented ranges still accepted (rounding of pi)


def oxts_folder(drive_path: str | Path) -> Path:
    """``<drive>/oxts/data``: where a KITTI raw drive keeps its OXTS files."""
    return Path(drive_path) / "oxts" / "data"


def has_oxts(drive_path: str | Path) -> bool:
    """Whether a drive folder has OXTS files (``oxts/data/``)."""
    return oxts_folder(drive_path).is_dir()


def oxts_path(drive_path: str | Path, frame: int) -> Path:
    """The OXTS file of image frame `frame` of a drive (``oxts/data/%010d.txt``)."""
    return oxts_folder(drive_path) / f"{int(frame):010d}.txt"


def read_oxts_file(path: str | Path) -> np.ndarray:
    """One OXTS file -> (30,) float64 in :data:`OXTS_FIELDS` order. WorkbenchError naming the
    file (and line) unless it holds one line of 30 finite numbers with a latitude in (-90, 90)
    degrees, a longitude in [-180, 180], roll and yaw in [-pi, pi] and pitch in [-pi/2, pi/2]."""
    path = Path(path)
    text = read_text_file(path, "OXTS file")
    lines = [(k, ln) for k, ln in enumerate(text.splitlines(), 1) if ln.strip()]
    if not lines:
        raise WorkbenchError(
            f"{path}: {'empty (0 bytes)' if not text else 'blank'}; an OXTS file holds one line of "
            f"{len(OXTS_FIELDS)} values"
        )
    if len(lines) > 1:
        raise WorkbenchError(f"{path}:{lines[1][0]}: a second line; an OXTS file holds one line")
    lineno, line = lines[0]
    n = len(line.split())
    if n < len(OXTS_FIELDS):
        missing = OXTS_FIELDS[n:]
        raise WorkbenchError(
            f"{path}:{lineno}: {n} of the {len(OXTS_FIELDS)} OXTS values; missing "
            + (", ".join(missing) if len(missing) <= 6 else f"{missing[0]} ... {missing[-1]}")
        )
    v = parse_numbers(line, path, "OXTS values", lineno, count=len(OXTS_FIELDS))
    checks = (
        (LAT, -90.0, 90.0, "degrees", False),
        (LON, -180.0, 180.0, "degrees", True),
        (ROLL, -np.pi - _ANGLE_SLACK, np.pi + _ANGLE_SLACK, "rad", True),
        (PITCH, -np.pi / 2 - _ANGLE_SLACK, np.pi / 2 + _ANGLE_SLACK, "rad", True),
        (YAW, -np.pi - _ANGLE_SLACK, np.pi + _ANGLE_SLACK, "rad", True),
    )
    for k, lo, hi, unit, closed in checks:
        inside = lo <= v[k] <= hi if closed else lo < v[k] < hi
        if not inside:
            raise WorkbenchError(
                f"{path}:{lineno}: {OXTS_FIELDS[k]} {v[k]:g} {unit} is out of its range "
                f"{'[' if closed else '('}{lo:.4g}, {hi:.4g}{']' if closed else ')'}"
            )
    return v


def read_oxts_drive(drive_path: str | Path, frames: Sequence[int]) -> np.ndarray:
    """The OXTS packets of the image frames `frames` of a drive -> (N, 30) float64, one file per
    frame required (``oxts/data/%010d.txt``, the frame's number); WorkbenchError naming the
    first missing or damaged file."""
    folder = oxts_folder(drive_path)
    if not folder.is_dir():
        raise WorkbenchError(f"{folder}: missing (a KITTI raw drive keeps its OXTS files there)")
    out = np.empty((len(frames), len(OXTS_FIELDS)))
    for k, f in enumerate(frames):
        path = oxts_path(drive_path, f)
        if not path.is_file():
            n_files = sum(1 for p in folder.iterdir() if p.suffix == ".txt")
            raise WorkbenchError(
                f"{path}: missing: no OXTS for image frame {int(f)} ({n_files} OXTS files in "
                f"{folder}; a drive needs one for every image frame used)"
            )
        out[k] = read_oxts_file(path)
    return out


def mercator_scale(lat_deg: float) -> float:
    """The Mercator scale ``cos(lat * pi / 180)`` at latitude `lat_deg` (the first frame's)."""
    return float(np.cos(np.deg2rad(lat_deg)))


def _rot_x(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(*np.shape(a), 3, 3)


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(*np.shape(a), 3, 3)


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*np.shape(a), 3, 3)


def poses_from_oxts(packets: np.ndarray, scale: float | None = None) -> np.ndarray:
    """OXTS packets (N, 30) -> T_world_imu (N, 4, 4) float64: the Mercator position (x east,
    y north, z up, metres) and ``R = Rz(yaw) Ry(pitch) Rx(roll)``. `scale`: the Mercator scale
    (None: :func:`mercator_scale` of the first packet's latitude, as the devkit does)."""
    p = finite_array(packets, "OXTS packets", "packets", shape=(None, len(OXTS_FIELDS)))
    if not len(p):
        raise ValueError("poses_from_oxts: no packets")
    s = mercator_scale(p[0, LAT]) if scale is None else float(scale)
    T = np.tile(np.eye(4), (len(p), 1, 1))
    T[:, 0, 3] = s * EARTH_RADIUS_M * np.deg2rad(p[:, LON])
    T[:, 1, 3] = s * EARTH_RADIUS_M * np.log(np.tan(np.deg2rad(90.0 + p[:, LAT]) / 2.0))
    T[:, 2, 3] = p[:, ALT]
    T[:, :3, :3] = _rot_z(p[:, YAW]) @ _rot_y(p[:, PITCH]) @ _rot_x(p[:, ROLL])
    return T


def camera_from_imu(
    T_velo_imu: np.ndarray, T_cam0_velo: np.ndarray, R_rect_00: np.ndarray, P_rect: np.ndarray
) -> np.ndarray:
    """T_camX_imu (4, 4): IMU coordinates -> rectified camera X's, for the camera whose rectified
    projection is P_rect (3, 4) (P_rect_0X; its baseline ``P[0, 3] / P[0, 0]``, metres, the
    shift from rectified camera 0). T_velo_imu, T_cam0_velo: (4, 4); R_rect_00: (3, 3)."""
    P = np.asarray(P_rect, dtype=np.float64)
    T_rect0_cam0 = np.eye(4)
    T_rect0_cam0[:3, :3] = R_rect_00
    T_camX_rect0 = np.eye(4)
    T_camX_rect0[0, 3] = P[0, 3] / P[0, 0]
    return T_camX_rect0 @ T_rect0_cam0 @ np.asarray(T_cam0_velo, float) @ np.asarray(T_velo_imu, float)


def camera_poses_from_oxts(
    T_world_imu: np.ndarray,
    T_velo_imu: np.ndarray,
    T_cam0_velo: np.ndarray,
    R_rect_00: np.ndarray,
    P_rect: np.ndarray,
) -> np.ndarray:
    """IMU poses (N, 4, 4) (:func:`poses_from_oxts`) -> the rectified camera X's poses
    T_first_cam (N, 4, 4) relative to its first frame (pose 0 the identity; camera axes x right,
    y down, z forward): what a scene's poses.txt holds. Calibration as :func:`camera_from_imu`."""
    # general inverses, as the devkit: calibration rotations are orthonormal to their 7 digits only
    T_imu_cam = np.linalg.inv(camera_from_imu(T_velo_imu, T_cam0_velo, R_rect_00, P_rect))
    T_world_cam = np.asarray(T_world_imu, dtype=np.float64) @ T_imu_cam
    T = np.linalg.inv(T_world_cam[0])[None] @ T_world_cam
    T[:, 3] = (0.0, 0.0, 0.0, 1.0)
    T[0] = np.eye(4)  # exactly: inv(T) @ T leaves ~1e-10 m at Mercator magnitudes (1e6 m)
    return rigid_poses(T, "OXTS poses", "camera pose")


def write_oxts_file(path: str | Path, packet: Sequence[float]) -> None:
    """Write one OXTS file: the 30 values of `packet` on one line, each printed so that it reads
    back exactly (the format of a drive's oxts/data/%010d.txt; used to build test trees)."""
    from workbench.atomic import atomic_write_text

    values = [float(v) for v in packet]
    if len(values) != len(OXTS_FIELDS):
        raise ValueError(f"an OXTS packet has {len(OXTS_FIELDS)} values, got {len(values)}")
    atomic_write_text(path, " ".join(repr(v) for v in values) + "\n")
