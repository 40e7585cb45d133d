"""TUM RGB-D readers (method.md section 7): ``rgb.txt``, ``depth.txt``, ``groundtruth.txt``.

A TUM sequence folder holds::

    rgb.txt           "timestamp rgb/<timestamp>.png" per line, '#' comments
    depth.txt         "timestamp depth/<timestamp>.png" per line
    groundtruth.txt   "timestamp tx ty tz qx qy qz qw" per line: camera to world (T_world_cam)
    rgb/, depth/      the images; depth is 16-bit PNG, metres = value / 5000, 0 = no reading

Streams are associated as the TUM benchmark tools do (``associate.py``): every pair of
timestamps closer than ``max_difference`` (0.02 s) is a candidate, candidates are taken in order
of increasing time difference, and each timestamp is used at most once.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from workbench.data.checked import parse_numbers, read_text_file, rigid_poses
from workbench.errors import WorkbenchError
from workbench.geometry_np import quaternion_to_rotation

__all__ = [
    "DEPTH_SCALE",
    "MAX_DIFFERENCE",
    "TUM_INTRINSICS",
    "read_file_list",
    "read_image_list",
    "read_groundtruth",
    "associate",
    "associate_map",
    "read_depth_png",
    "TumSequence",
    "load_tum",
    "intrinsics_for",
]

DEPTH_SCALE = 5000.0  # 16-bit depth PNG value per metre
MAX_DIFFERENCE = 0.02  # seconds, the TUM tools' default association tolerance

# Published intrinsics (fx, fy, cx, cy) of the TUM RGB-D cameras at 640x480.
TUM_INTRINSICS: dict[str, tuple[float, float, float, float]] = {
    "fr1": (517.3, 516.5, 318.6, 255.3),
    "fr2": (520.9, 521.0, 325.1, 249.7),
    "fr3": (535.4, 539.2, 320.1, 247.6),
}


def read_file_list(path: str | Path) -> list[tuple[float, list[str]]]:
    """A TUM list file as [(timestamp, [fields after the timestamp])], in file order.

    Blank lines and lines starting with '#' are skipped; commas count as whitespace. A timestamp
    that is not a finite number is refused naming the file and line.
    """
    return [(t, rest) for _, t, rest in _numbered_file_list(path)]


def _numbered_file_list(path: str | Path) -> list[tuple[int, float, list[str]]]:
    """:func:`read_file_list` with each entry's line number first."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: missing")
    out: list[tuple[int, float, list[str]]] = []
    for lineno, line in enumerate(read_text_file(path, "TUM list file").splitlines(), 1):
        line = line.replace(",", " ").strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        t = parse_numbers(parts[0], path, "timestamp", lineno)[0]
        out.append((lineno, float(t), parts[1:]))
    return out


def read_image_list(path: str | Path) -> tuple[np.ndarray, list[Path]]:
    """rgb.txt / depth.txt -> (timestamps (N,) float64, N image paths resolved beside the list)."""
    path = Path(path)
    entries = read_file_list(path)
    times, files = [], []
    for t, rest in entries:
        if len(rest) < 1:
            raise WorkbenchError(f"{path}: line for timestamp {t} names no image file")
        times.append(t)
        files.append(path.parent / rest[0])
    return np.array(times, dtype=np.float64), files


def read_groundtruth(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """groundtruth.txt -> (timestamps (N,) float64, T_world_cam (N, 4, 4) float64). Each line:
    7 finite numbers after the timestamp, a non-zero quaternion, a translation under
    MAX_TRANSLATION_M (workbench.data.checked); WorkbenchError naming the file and line."""
    path = Path(path)
    entries = _numbered_file_list(path)
    if not entries:
        raise WorkbenchError(f"{path}: no poses")
    times = np.empty(len(entries))
    vals = np.empty((len(entries), 7))
    for k, (lineno, t, rest) in enumerate(entries):
        vals[k] = parse_numbers(" ".join(rest), path, "pose (tx ty tz qx qy qz qw)", lineno, count=7)
        if np.linalg.norm(vals[k, 3:]) < 1e-12:
            raise WorkbenchError(f"{path}:{lineno}: pose holds a zero quaternion")
        times[k] = t
    T = np.tile(np.eye(4), (len(entries), 1, 1))
    T[:, :3, :3] = quaternion_to_rotation(vals[:, 3:])
    T[:, :3, 3] = vals[:, :3]
    return times, rigid_poses(T, path, "pose", [e[0] for e in entries])


def associate(
    times_a: np.ndarray, times_b: np.ndarray, max_difference: float = MAX_DIFFERENCE, offset: float = 0.0
) -> list[tuple[int, int]]:
    """One-to-one nearest-timestamp association (TUM ``associate.py``).

    times_a: (N,), times_b: (M,) seconds -> [(i, j)] sorted by i, with
    |times_a[i] - (times_b[j] + offset)| < max_difference, greedy by increasing difference,
    each index used at most once.
    """
    a = np.asarray(times_a, dtype=np.float64)
    b = np.asarray(times_b, dtype=np.float64) + offset
    if a.size == 0 or b.size == 0:
        return []
    order_b = np.argsort(b, kind="mergesort")
    sb = b[order_b]
    cands: list[tuple[float, int, int]] = []
    for i, t in enumerate(a):
        lo = np.searchsorted(sb, t - max_difference, side="left")
        hi = np.searchsorted(sb, t + max_difference, side="right")
        for k in range(lo, hi):
            d = abs(t - sb[k])
            if d < max_difference:
                cands.append((d, i, int(order_b[k])))
    cands.sort()
    used_a: set[int] = set()
    used_b: set[int] = set()
    pairs = []
    for _, i, j in cands:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((i, j))
    pairs.sort()
    return pairs


def associate_map(
    times_a: np.ndarray, times_b: np.ndarray, max_difference: float = MAX_DIFFERENCE
) -> np.ndarray:
    """(N,) int64: for each time in `times_a` the index into `times_b` it is associated with, -1 for none."""
    out = np.full(len(times_a), -1, dtype=np.int64)
    for i, j in associate(times_a, times_b, max_difference):
        out[i] = j
    return out


def read_depth_png(path: str | Path, scale: float = DEPTH_SCALE) -> np.ndarray:
    """A TUM 16-bit depth PNG -> (H, W) float32 metres, 0 where there is no reading."""
    import cv2

    path = Path(path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise WorkbenchError(f"{path}: {'missing' if not path.exists() else 'unreadable depth image'}")
    if img.ndim != 2 or img.dtype != np.uint16:
        raise WorkbenchError(
            f"{path}: expected a 16-bit single-channel depth PNG, got {img.dtype} {img.shape}"
        )
    return img.astype(np.float32) / np.float32(scale)


@dataclasses.dataclass(frozen=True)
class TumSequence:
    """A TUM RGB-D sequence, every RGB frame with its associated depth and pose (if any).

    rgb_times: (N,) float64 seconds; rgb_paths: N paths
    depth_paths: N entries, a Path or None where no depth frame is within max_difference
    poses: (N, 4, 4) float64 T_world_cam, NaN where no ground-truth pose is associated
    has_pose: (N,) bool
    """

    root: Path
    rgb_times: np.ndarray
    rgb_paths: tuple[Path, ...]
    depth_paths: tuple[Path | None, ...]
    poses: np.ndarray
    has_pose: np.ndarray

    def __len__(self) -> int:
        return len(self.rgb_paths)


def load_tum(root: str | Path, max_difference: float = MAX_DIFFERENCE) -> TumSequence:
    """Read a TUM sequence folder and associate depth and ground truth to each RGB frame."""
    root = Path(root)
    if not root.is_dir():
        raise WorkbenchError(f"{root}: TUM sequence folder missing")
    rgb_times, rgb_paths = read_image_list(root / "rgb.txt")
    if len(rgb_paths) == 0:
        raise WorkbenchError(f"{root / 'rgb.txt'}: lists no frames")
    order = np.argsort(rgb_times, kind="mergesort")
    rgb_times = rgb_times[order]
    rgb_paths = [rgb_paths[k] for k in order]
    depth_paths: list[Path | None] = [None] * len(rgb_paths)
    if (root / "depth.txt").is_file():
        d_times, d_paths = read_image_list(root / "depth.txt")
        for i, j in associate(rgb_times, d_times, max_difference):
            depth_paths[i] = d_paths[j]
    poses = np.full((len(rgb_paths), 4, 4), np.nan)
    has_pose = np.zeros(len(rgb_paths), dtype=bool)
    if (root / "groundtruth.txt").is_file():
        g_times, g_T = read_groundtruth(root / "groundtruth.txt")
        for i, j in associate(rgb_times, g_times, max_difference):
            poses[i] = g_T[j]
            has_pose[i] = True
    return TumSequence(
        root=root,
        rgb_times=rgb_times,
        rgb_paths=tuple(rgb_paths),
        depth_paths=tuple(depth_paths),
        poses=poses,
        has_pose=has_pose,
    )


def intrinsics_for(root: str | Path) -> np.ndarray | None:
    """K (3, 3) of a TUM sequence guessed from its folder name (``..._freiburg3_...`` or ``fr3``),
    or None when the name does not say which camera."""
    name = Path(root).name.lower()
    for key, long in (("fr1", "freiburg1"), ("fr2", "freiburg2"), ("fr3", "freiburg3")):
        if key in name or long in name:
            fx, fy, cx, cy = TUM_INTRINSICS[key]
            return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
    return None
