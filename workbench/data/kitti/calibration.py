"""KITTI calibration files: ``key: numbers`` lines read with the line each key is on, so that a
bad value is named by file and line (workbench.data.checked); calib_cam_to_cam.txt,
calib_velo_to_cam.txt, calib_imu_to_velo.txt of a raw date folder and calib.txt of an odometry
sequence, their rotations checked."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from workbench.data.checked import finite_array, read_text_file, rigid_poses, where
from workbench.errors import WorkbenchError

__all__ = [
    "CalibFile",
    "read_calib_file",
    "calib_values",
    "CamToCam",
    "read_cam_to_cam",
    "read_velo_to_cam",
    "read_imu_to_velo",
    "OdometryCalib",
    "read_odometry_calib",
]


class CalibFile(dict):
    """{key: float64 array} of a KITTI calibration file, with the line each key is on
    (``lineno``) and the keys whose values are not all numbers (``unparsed``: key -> the first
    word that is not), so that a reader that needs such a key can say where and why."""

    def __init__(self, path: Path):
        super().__init__()
        self.path = path
        self.lineno: dict[str, int] = {}
        self.unparsed: dict[str, str] = {}


def read_calib_file(path: str | Path) -> CalibFile:
    """A KITTI calibration file (``key: numbers`` per line) -> {key: float64 array}. Lines whose
    values are not numbers (``calib_time: 09-Jan-2012 13:57:47``) are kept aside, not dropped:
    :func:`calib_values` names them if a reader needs one. An empty file is refused."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: calibration file missing")
    text = read_text_file(path, "KITTI calibration file")
    out = CalibFile(path)
    for lineno, line in enumerate(text.splitlines(), 1):
        if ":" not in line:
            continue
        key, value = line.split(":", 1)
        key = key.strip()
        out.lineno[key] = lineno
        try:
            out[key] = np.array([float(v) for v in value.split()], dtype=np.float64)
            out.unparsed.pop(key, None)
        except ValueError:
            out.pop(key, None)
            out.unparsed[key] = next(v for v in value.split() if not _is_number(v))
    if not out and not out.unparsed:
        empty = "empty (0 bytes)" if not text else "no 'key: numbers' line"
        raise WorkbenchError(f"{path}: {empty}; not a KITTI calibration file")
    return out


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def calib_values(calib: dict[str, np.ndarray], path: Path, key: str, size: int) -> np.ndarray:
    """The `size` finite numbers of `key` in a calibration file read by :func:`read_calib_file`,
    or a WorkbenchError naming the file and the key's line (missing, not numbers, a wrong
    count, NaN or inf)."""
    lineno = getattr(calib, "lineno", {}).get(key)
    unparsed = getattr(calib, "unparsed", {})
    if key in unparsed:
        raise WorkbenchError(f"{where(path, lineno)}: {key}: {unparsed[key][:40]!r} is not a number")
    if key not in calib:
        raise WorkbenchError(f"{path}: no {key}")
    v = calib[key]
    if v.size != size:
        raise WorkbenchError(f"{where(path, lineno)}: {key} has {v.size} numbers, expected {size}")
    return finite_array(v, path, key, lineno=lineno)


def _rigid(R: np.ndarray, t: np.ndarray, calib: dict, path: Path, key: str) -> np.ndarray:
    """[R | t] as a (4, 4) transform, R checked to be a rotation (workbench.data.checked)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    lineno = getattr(calib, "lineno", {}).get(key)
    rigid_poses(T[None], path, key, None if lineno is None else [lineno])
    return T


@dataclasses.dataclass(frozen=True)
class CamToCam:
    """What the evaluation needs from calib_cam_to_cam.txt for one camera.

    P_rect: (3, 4) rectified projection of camera `cam`; R_rect_00: (3, 3);
    image_size: (H, W) of the rectified images (from S_rect_0k).
    """

    P_rect: np.ndarray
    R_rect_00: np.ndarray
    image_size: tuple[int, int]

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsics of the rectified camera."""
        return self.P_rect[:, :3].copy()


def read_cam_to_cam(path: str | Path, cam: int = 2) -> CamToCam:
    """calib_cam_to_cam.txt -> P_rect_0{cam}, R_rect_00, S_rect_0{cam}."""
    path = Path(path)
    calib = read_calib_file(path)
    P = calib_values(calib, path, f"P_rect_{cam:02d}", 12).reshape(3, 4)
    R = calib_values(calib, path, "R_rect_00", 9).reshape(3, 3)
    _rigid(R, np.zeros(3), calib, path, "R_rect_00")
    S = calib_values(calib, path, f"S_rect_{cam:02d}", 2)
    if P[0, 0] <= 0 or P[1, 1] <= 0 or abs(P[2, 2] - 1.0) > 1e-6:
        at = where(path, calib.lineno.get(f"P_rect_{cam:02d}"))
        raise WorkbenchError(
            f"{at}: P_rect_{cam:02d} is not a rectified projection (fx, fy > 0, P[2, 2] = 1)"
        )
    if np.any(S < 1) or np.any(S != np.round(S)):
        at = where(path, calib.lineno.get(f"S_rect_{cam:02d}"))
        raise WorkbenchError(f"{at}: S_rect_{cam:02d} must be the image size W H in whole pixels, got {S}")
    return CamToCam(P_rect=P, R_rect_00=R, image_size=(int(round(S[1])), int(round(S[0]))))


def read_velo_to_cam(path: str | Path) -> np.ndarray:
    """calib_velo_to_cam.txt -> T_cam0_velo (4, 4) float64 (R a rotation, T metres)."""
    return _read_rigid_calib(path)


def read_imu_to_velo(path: str | Path) -> np.ndarray:
    """calib_imu_to_velo.txt -> T_velo_imu (4, 4) float64 (R a rotation, T metres): maps OXTS
    (IMU) coordinates, x forward, y left, z up, to velodyne coordinates."""
    return _read_rigid_calib(path)


def _read_rigid_calib(path: str | Path) -> np.ndarray:
    """A KITTI ``R: 9 numbers / T: 3 numbers`` calibration file -> (4, 4) [R | T]."""
    path = Path(path)
    calib = read_calib_file(path)
    R = calib_values(calib, path, "R", 9).reshape(3, 3)
    return _rigid(R, calib_values(calib, path, "T", 3), calib, path, "R")


@dataclasses.dataclass(frozen=True)
class OdometryCalib:
    """calib.txt of an odometry sequence: P (4, 3, 4) for cameras 0..3, Tr (4, 4) velodyne -> cam 0."""

    P: np.ndarray
    Tr: np.ndarray | None

    def K(self, cam: int = 2) -> np.ndarray:
        return self.P[cam][:, :3].copy()


def read_odometry_calib(path: str | Path) -> OdometryCalib:
    path = Path(path)
    calib = read_calib_file(path)
    P = np.stack([calib_values(calib, path, f"P{k}", 12).reshape(3, 4) for k in range(4)])
    Tr = None
    if "Tr" in calib or "Tr" in calib.unparsed:
        Tr34 = calib_values(calib, path, "Tr", 12).reshape(3, 4)
        Tr = _rigid(Tr34[:, :3], Tr34[:, 3], calib, path, "Tr")
    return OdometryCalib(P=P, Tr=Tr)
