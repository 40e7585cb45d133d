"""KITTI raw and odometry readers (method.md section 7), the velodyne ground-truth depth map of
the Eigen protocol (section 6), and small writers of the same formats (for test trees).

KITTI raw::

    RAW/<date>/calib_cam_to_cam.txt        P_rect_0k (3x4), R_rect_00 (3x3), S_rect_0k (W H) ...
    RAW/<date>/calib_velo_to_cam.txt       R (3x3), T (3): velodyne -> camera 0 (unrectified)
    RAW/<date>/calib_imu_to_velo.txt       R (3x3), T (3): OXTS (IMU) -> velodyne
    RAW/<date>/<date>_drive_<nnnn>_sync/oxts/data/%010d.txt            GPS/IMU (workbench.data.oxts)
    RAW/<date>/<date>_drive_<nnnn>_sync/image_02/data/%010d.png
    RAW/<date>/<date>_drive_<nnnn>_sync/velodyne_points/data/%010d.bin   float32 (x, y, z, refl)

KITTI odometry::

    ROOT/sequences/NN/image_2/%06d.png, ROOT/sequences/NN/calib.txt (P0..P3, Tr), times.txt
    ROOT/poses/NN.txt                      3x4 row-major camera 0 -> world per line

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

Every reader checks what it parsed (workbench.data.checked): a calibration key's count and
finite values (naming the file and line), its rotations, a scan's size (16-byte points, at
least one) and finite values.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from workbench.data.checked import (
    binary_records,
    finite_array,
    numeric_lines,
    read_text_file,
    rigid_poses,
    where,
)
from workbench.errors import WorkbenchError

DEPTH_KINDS = ("velodyne_x", "camera_z")
"""Ground-truth depth of a velodyne point: its forward distance x (published) or the camera z."""

__all__ = [
    "CalibFile",
    "read_calib_file",
    "calib_values",
    "CamToCam",
    "read_cam_to_cam",
    "read_velo_to_cam",
    "read_imu_to_velo",
    "read_velodyne",
    "DEPTH_KINDS",
    "velodyne_depth_map",
    "raw_depth_map",
    "OdometryCalib",
    "read_odometry_calib",
    "read_times",
    "RawDrive",
    "list_raw_drives",
    "raw_frame_ids",
    "splits_dir",
    "EigenEntry",
    "parse_eigen_file_line",
    "read_eigen_files",
    "read_test_scenes",
    "read_static_frames",
    "resolve_raw_image",
    "OdometrySequence",
    "find_odometry_sequence",
    "KITTI_ODOMETRY_K2",
    "write_calib_cam_to_cam",
    "write_calib_velo_to_cam",
    "write_calib_imu_to_velo",
    "write_velodyne",
    "write_odometry_calib",
]

_DRIVE_RE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync$")

# K of image_2 for odometry sequences 04-12 (all recorded on 2011_09_30 / 2011_10_03 calibrations),
# used only when a sequence folder has no calib.txt (e.g. ../shared/data/kitti_odom_06).
KITTI_ODOMETRY_K2 = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------------
# Calibration files
# --------------------------------------------------------------------------------------------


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


def read_times(path: str | Path) -> np.ndarray:
    """times.txt (one timestamp a line) -> (N,) float64 seconds, N >= 1, finite."""
    rows, _ = numeric_lines(path, "timestamp (seconds)", 1, file_kind="times file")
    return rows[:, 0]


# --------------------------------------------------------------------------------------------
# KITTI raw: drives, frames, the split lists
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RawDrive:
    """One drive folder of a KITTI raw download."""

    date: str
    name: str  # "<date>_drive_<nnnn>_sync"
    path: Path

    @property
    def short_name(self) -> str:
        """ "<date>_drive_<nnnn>", as test_scenes_eigen.txt spells it."""
        return self.name[: -len("_sync")]


def list_raw_drives(raw_root: str | Path) -> list[RawDrive]:
    """All ``<date>/<date>_drive_<nnnn>_sync`` folders under a KITTI raw root, sorted."""
    raw_root = Path(raw_root)
    if not raw_root.is_dir():
        raise WorkbenchError(f"{raw_root}: KITTI raw folder missing")
    drives = []
    for date_dir in sorted(p for p in raw_root.iterdir() if p.is_dir()):
        for d in sorted(p for p in date_dir.iterdir() if p.is_dir()):
            m = _DRIVE_RE.match(d.name)
            if m and m.group(1) == date_dir.name:
                drives.append(RawDrive(date=date_dir.name, name=d.name, path=d))
    if not drives:
        raise WorkbenchError(f"{raw_root}: no <date>/<date>_drive_<nnnn>_sync folders (not a KITTI raw tree)")
    return drives


def raw_frame_ids(drive_path: str | Path, cam: int = 2) -> list[int]:
    """Frame numbers present in ``image_0{cam}/data`` (png or jpg), sorted."""
    d = Path(drive_path) / f"image_{cam:02d}" / "data"
    if not d.is_dir():
        raise WorkbenchError(f"{d}: missing")
    ids = set()
    for p in d.iterdir():
        if p.suffix.lower() in (".png", ".jpg", ".jpeg") and p.stem.isdigit():
            ids.add(int(p.stem))
    return sorted(ids)


def resolve_raw_image(drive_path: str | Path, cam: int, frame: int) -> Path:
    """The image file of a raw frame (.png as KITTI ships it, or .jpg as some converters leave it)."""
    base = Path(drive_path) / f"image_{cam:02d}" / "data" / f"{frame:010d}"
    for ext in (".png", ".jpg"):
        if base.with_suffix(ext).is_file():
            return base.with_suffix(ext)
    raise WorkbenchError(f"{base}.png: image missing")


@dataclasses.dataclass(frozen=True)
class EigenEntry:
    """One line of test_files_eigen.txt: ``<date>/<drive>/image_0k/data/<frame>.png``."""

    date: str
    drive: str
    cam: int
    frame: int

    @property
    def key(self) -> tuple[str, int, int]:
        return (self.drive, self.cam, self.frame)


def splits_dir() -> Path:
    """The shipped Eigen split lists (workbench/data/splits: test_files_eigen.txt,
    test_scenes_eigen.txt, static_frames.txt)."""
    return Path(__file__).resolve().parent / "splits"


def parse_eigen_file_line(line: str, where: str = "") -> EigenEntry:
    parts = line.strip().split("/")
    try:
        date, drive, cam_dir, _, fname = parts
        cam = int(cam_dir.split("_")[1])
        frame = int(Path(fname).stem)
    except (ValueError, IndexError):
        raise WorkbenchError(
            f"{where}: {line.strip()!r} is not <date>/<drive>/image_0k/data/<frame>.png"
        ) from None
    return EigenEntry(date=date, drive=drive, cam=cam, frame=frame)


def read_eigen_files(path: str | Path) -> list[EigenEntry]:
    """test_files_eigen.txt (or any list in its format) -> entries in file order."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: split file missing")
    out = []
    for lineno, line in enumerate(read_text_file(path, "list file").splitlines(), 1):
        if line.strip():
            out.append(parse_eigen_file_line(line, f"{path}:{lineno}"))
    if not out:
        raise WorkbenchError(f"{path}: lists no images")
    return out


def read_test_scenes(path: str | Path) -> set[str]:
    """test_scenes_eigen.txt -> {"<date>_drive_<nnnn>"}."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: missing")
    return {
        ln.strip().removesuffix("_sync")
        for ln in read_text_file(path, "list file").splitlines()
        if ln.strip()
    }


def read_static_frames(path: str | Path) -> set[tuple[str, int]]:
    """static_frames.txt (``date drive frame`` per line) -> {(drive folder name, frame)}."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: missing")
    out = set()
    for lineno, line in enumerate(read_text_file(path, "list file").splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 3 or not parts[2].isdigit():
            raise WorkbenchError(f"{path}:{lineno}: expected 'date drive frame'")
        out.add((parts[1], int(parts[2])))
    return out


# --------------------------------------------------------------------------------------------
# KITTI odometry: find a sequence in the official layout or a trimmed copy of it
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class OdometrySequence:
    """One odometry sequence.

    frames: frame numbers present in the image folder, sorted; image_paths: matching paths
    poses: (M, 4, 4) T_world_cam0 for every frame of the sequence (index = frame number), or None
    K: (3, 3) of the camera; K_source: where K came from
    """

    name: str
    image_dir: Path
    frames: tuple[int, ...]
    image_paths: tuple[Path, ...]
    poses: np.ndarray | None
    poses_path: Path | None
    K: np.ndarray
    K_source: str
    times: np.ndarray | None


def find_odometry_sequence(path: str | Path, sequence: str | None = None, cam: int = 2) -> OdometrySequence:
    """Locate an odometry sequence: ``ROOT`` with ``sequences/NN`` and ``poses/NN.txt`` (needs
    `sequence`), or a sequence folder itself (``image_2/``, ``calib.txt``; poses in
    ``poses/NN.txt``, ``../../poses/NN.txt`` or ``poses.txt``)."""
    from workbench.data.folders import read_poses_file

    path = Path(path)
    if not path.is_dir():
        raise WorkbenchError(f"{path}: KITTI odometry folder missing")
    if (path / "sequences").is_dir():
        if sequence is None:
            seqs = sorted(p.name for p in (path / "sequences").iterdir() if p.is_dir())
            raise WorkbenchError(f"{path}: name a sequence (--sequence), one of {', '.join(seqs)}")
        seq_dir = path / "sequences" / sequence
        pose_candidates = [path / "poses" / f"{sequence}.txt"]
    else:
        seq_dir = path
        sequence = sequence or path.name
        pose_candidates = [
            path / "poses" / f"{sequence}.txt",
            path.parent.parent / "poses" / f"{sequence}.txt",
            path / "poses.txt",
        ]
        if (path / "poses").is_dir() and not pose_candidates[0].is_file():
            found = sorted((path / "poses").glob("*.txt"))
            if len(found) == 1:
                pose_candidates.insert(0, found[0])
                sequence = found[0].stem
    image_dir = seq_dir / f"image_{cam}"
    if not image_dir.is_dir():
        raise WorkbenchError(f"{image_dir}: image folder missing")
    files = sorted(
        p for p in image_dir.iterdir() if p.suffix.lower() in (".png", ".jpg") and p.stem.isdigit()
    )
    if not files:
        raise WorkbenchError(f"{image_dir}: no frames")
    poses_path = next((p for p in pose_candidates if p.is_file()), None)
    poses = read_poses_file(poses_path) if poses_path is not None else None
    frames = tuple(int(p.stem) for p in files)
    if poses is not None and frames[-1] >= len(poses):
        raise WorkbenchError(f"{poses_path}: {len(poses)} poses, but {image_dir} holds frame {frames[-1]}")
    calib = seq_dir / "calib.txt"
    if calib.is_file():
        K, source = read_odometry_calib(calib).K(cam), str(calib)
    elif cam == 2 and sequence in {f"{k:02d}" for k in range(4, 13)}:
        K, source = (
            KITTI_ODOMETRY_K2.copy(),
            "KITTI odometry image_2 intrinsics of sequences 04-12 (no calib.txt)",
        )
    else:
        raise WorkbenchError(
            f"{calib}: missing (only sequences 04-12 of camera 2 have known intrinsics without it)"
        )
    times = read_times(seq_dir / "times.txt") if (seq_dir / "times.txt").is_file() else None
    return OdometrySequence(
        name=sequence,
        image_dir=image_dir,
        frames=frames,
        image_paths=tuple(files),
        poses=poses,
        poses_path=poses_path,
        K=K,
        K_source=source,
        times=times,
    )


# --------------------------------------------------------------------------------------------
# Writers (the same formats; used to build KITTI trees for tests and by the synthetic world)
# --------------------------------------------------------------------------------------------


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
