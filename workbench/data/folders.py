"""Sequence folders (the SfmLearner-Pytorch format, method.md section 7), read and written.

Layout of a dataset root::

    root/train.txt, root/val.txt     scene folder names, one a line
    root/<scene>/000000.png ...      RGB frames (.png or .jpg), sorted by name
    root/<scene>/cam.txt             3x3 K, whitespace separated
    root/<scene>/poses.txt           optional, N lines of 12 numbers: 3x4 row-major camera-to-world
    root/<scene>/source_frames.txt   optional (sfmwb prepare), N lines: the original frame each
                                     frame was made from (KITTI frame number, file name, ...)
    root/<scene>/depth/000000.npy    optional ground truth: float32 (H, W) metres, 0 = no surface
                                     or no reading; may exist for a subset of the frames only
                                     (SceneData.depth_frames; a real sensor's own rate)
    root/<scene>/motion/000000.png   optional ground truth: uint16 (H, W) moving-object id, 0 = static
    root/<scene>/flow/000000_next.npy  optional ground truth: float32 (H, W, 2) [du, dv] to frame i+1
    root/<scene>/flow/000000_prev.npy  and to frame i-1 (absent at the sequence ends)
    root/<scene>/epipolar/000000_next.npz  optional ground truth of what an epipolar test can see,
    root/<scene>/epipolar/000000_prev.npz  per frame and source (i+1, i-1; beside each flow):
        distance (H, W) float32   px from the true correspondence (p + flow) to its true epipolar
                                  line (ground-truth poses), NaN without flow or without baseline
        ids (M,) int32            moving-object ids of the frame (as in motion/)
        classes (M,) int8         1 across the lines (median distance > 1 px), 2 along them,
                                  3 with the camera (moves like a point at infinity, median
                                  < 0.5 px from the rotation-only motion), 0 none (camera still)
        median_distance, median_infinity (M,) float32 px; pixels (M,) int32
      (definitions and thresholds: workbench.data.epipolar_truth)

The ground-truth subfolders are this project's extension; every other tool ignores them.

A dot-named folder is never a scene (:func:`is_scene_folder`): it is the temporary of a writer
that is running or was killed (workbench.atomic). Every file is read by one reader that checks
it (workbench.data.checked): cam.txt 9 finite numbers, poses.txt 12 finite numbers a line with
a rotation block that is a rotation and a translation under 1e6 m, depth and flow finite and of
their shapes; a damaged one stops the command with one line naming the file (and line).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from workbench.data.checked import finite_array, numeric_lines, parse_numbers, read_text_file, rigid_poses
from workbench.errors import WorkbenchError

__all__ = [
    "IMAGE_SUFFIXES",
    "SceneData",
    "read_text_file",
    "read_matrix",
    "check_intrinsics",
    "read_poses_file",
    "format_poses",
    "read_image",
    "check_image_file",
    "check_scene_images",
    "load_scene",
    "read_split",
    "is_scene_folder",
    "scene_folder_names",
    "list_scenes",
    "SceneWriter",
    "write_split",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclasses.dataclass(frozen=True)
class SceneData:
    """One scene folder, as read from disk (paths only; images load lazily).

    image_paths: N frame paths, sorted by name
    K: (3, 3) float64 intrinsics of those frames
    poses: (N, 4, 4) float64 T_world_cam, or None
    """

    path: Path
    image_paths: tuple[Path, ...]
    K: np.ndarray
    poses: np.ndarray | None

    @property
    def name(self) -> str:
        return self.path.name

    def __len__(self) -> int:
        return len(self.image_paths)

    def frame_stem(self, i: int) -> str:
        return self.image_paths[i].stem

    def depth_path(self, i: int) -> Path:
        return self.path / "depth" / f"{self.frame_stem(i)}.npy"

    def motion_path(self, i: int) -> Path:
        return self.path / "motion" / f"{self.frame_stem(i)}.png"

    def flow_path(self, i: int, direction: str) -> Path:
        if direction not in ("next", "prev"):
            raise ValueError(f"direction must be 'next' or 'prev', got {direction!r}")
        return self.path / "flow" / f"{self.frame_stem(i)}_{direction}.npy"

    def epipolar_path(self, i: int, direction: str) -> Path:
        if direction not in ("next", "prev"):
            raise ValueError(f"direction must be 'next' or 'prev', got {direction!r}")
        return self.path / "epipolar" / f"{self.frame_stem(i)}_{direction}.npz"

    def has_depth_at(self, i: int) -> bool:
        """Whether frame i has a ground-truth depth file (real sensors give depth for a subset
        of frames: KITTI's velodyne at its own rate, 7-Scenes every fourth frame)."""
        return self.depth_path(i).is_file()

    @property
    def depth_frames(self) -> tuple[int, ...]:
        """Indices of the frames with a depth file, ascending (one directory listing)."""
        folder = self.path / "depth"
        if not folder.is_dir():
            return ()
        present = {p.stem for p in folder.iterdir() if p.suffix == ".npy"}
        return tuple(i for i, p in enumerate(self.image_paths) if p.stem in present)

    @property
    def has_depth(self) -> bool:
        """True when ANY frame has depth (see :attr:`depth_frames` for which)."""
        return bool(self.depth_frames)

    @property
    def has_motion(self) -> bool:
        return bool(self.image_paths) and self.motion_path(0).is_file()

    @property
    def has_epipolar(self) -> bool:
        return len(self.image_paths) > 1 and self.epipolar_path(0, "next").is_file()

    def read_image(self, i: int) -> np.ndarray:
        return read_image(self.image_paths[i])

    def read_depth(self, i: int) -> np.ndarray:
        """(H, W) float32 metres, 0 where there is no surface."""
        path = self.depth_path(i)
        depth = _load_npy(path, "depth")
        if depth.ndim != 2:
            raise WorkbenchError(f"{path}: depth must be (H, W), got shape {depth.shape}")
        if depth.dtype.kind != "f":
            raise WorkbenchError(f"{path}: depth must be float metres, got {depth.dtype}")
        bad = ~np.isfinite(depth) | (depth < 0)
        if bad.any():  # a NaN would silently drop pixels (or a frame) from every metric
            raise WorkbenchError(
                f"{path}: depth holds {int(bad.sum())} non-finite or negative value(s) (0 means no reading)"
            )
        return depth.astype(np.float32, copy=False)

    def read_motion(self, i: int) -> np.ndarray:
        """(H, W) int32 moving-object ids, 0 = static."""
        path = self.motion_path(i)
        mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if mask is None:
            raise WorkbenchError(f"{path}: cannot read motion mask")
        return mask.astype(np.int32)

    def read_flow(self, i: int, direction: str) -> np.ndarray:
        """(H, W, 2) float32 displacement [du, dv] from frame i to frame i+1 ('next') or i-1 ('prev')."""
        path = self.flow_path(i, direction)
        flow = finite_array(_load_npy(path, "flow"), path, "flow [du, dv]", shape=(None, None, 2), dtype=None)
        return flow.astype(np.float32, copy=False)

    def read_epipolar(self, i: int, direction: str):
        """The epipolar ground truth of frame i against frame i+1 ('next') or i-1 ('prev'):
        a workbench.data.epipolar_truth.EpipolarTruth (distance (H, W), ids, classes, ...)."""
        from workbench.data.epipolar_truth import read_epipolar_truth

        return read_epipolar_truth(self.epipolar_path(i, direction))


def _load_npy(path: Path, what: str) -> np.ndarray:
    """A .npy file (no pickles), or a WorkbenchError naming it: missing, empty, truncated."""
    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise WorkbenchError(f"{path}: {what} file missing") from None
    except EOFError:
        raise WorkbenchError(f"{path}: cannot read {what} (empty file: 0 bytes)") from None
    except (OSError, ValueError) as e:
        raise WorkbenchError(f"{path}: cannot read {what} ({e})") from None


def read_matrix(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """A whitespace-separated matrix file (cam.txt) as float64 of `shape`: exactly that many
    finite numbers, or a WorkbenchError naming the file (workbench.data.checked)."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: missing")
    text = read_text_file(path, "matrix file")
    if not text.strip():
        raise WorkbenchError(
            f"{path}: {'empty (0 bytes)' if not text else 'blank'}; expected a {shape[0]}x{shape[1]} matrix"
        )
    values = parse_numbers(text, path, f"{shape[0]}x{shape[1]} matrix", count=shape[0] * shape[1])
    return values.reshape(shape)


def check_intrinsics(K: np.ndarray, path: Path) -> np.ndarray:
    """K (3, 3) as read from `path` (a cam.txt), or a WorkbenchError naming it: focal lengths
    must be positive, the last row 0 0 1, and K invertible (the warp and the five-point step
    use K^-1)."""
    K = np.asarray(K, dtype=np.float64)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise WorkbenchError(
            f"{path}: focal lengths must be positive (fx {K[0, 0]:g}, fy {K[1, 1]:g}); "
            "a cam.txt holds the 3x3 intrinsics fx 0 cx / 0 fy cy / 0 0 1"
        )
    if not np.allclose(K[2], [0.0, 0.0, 1.0], atol=1e-6):
        raise WorkbenchError(
            f"{path}: the last row of K must be 0 0 1, got {' '.join(f'{v:g}' for v in K[2])}"
        )
    if abs(np.linalg.det(K)) < 1e-12 or np.linalg.cond(K) > 1e12:
        raise WorkbenchError(f"{path}: K is singular (not invertible)")
    return K


def read_poses_file(path: Path, expected: int | None = None) -> np.ndarray:
    """N lines of 12 numbers (3x4 row-major T_world_cam) -> (N, 4, 4) float64: poses.txt and KITTI
    odometry's poses/NN.txt. Every line is checked (workbench.data.checked): 12 finite numbers, a
    rotation block that is a rotation, a translation under MAX_TRANSLATION_M; `expected`: that
    many poses. WorkbenchError naming the file and the line otherwise."""
    path = Path(path)
    rows, linenos = numeric_lines(path, "pose", 12, file_kind="pose file")
    if expected is not None and len(rows) != expected:
        raise WorkbenchError(f"{path}: {len(rows)} poses for {expected} frames")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = rows.reshape(-1, 3, 4)
    return rigid_poses(poses, path, "pose", linenos)


def format_poses(poses: np.ndarray) -> str:
    """(N, 4, 4) -> text, one 3x4 row-major pose a line."""
    return "".join(" ".join(f"{v:.9e}" for v in T[:3].reshape(-1)) + "\n" for T in poses)


def read_image(path: Path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB, or a WorkbenchError naming the file."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        reason = "missing" if not Path(path).exists() else "unreadable or not an image"
        raise WorkbenchError(f"{path}: {reason}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def check_image_file(path: Path) -> tuple[int, int]:
    """(H, W) of an image file, after checking that the file is whole: a PNG's chunks and CRCs
    (PIL's verify, no decoding), a JPEG's end marker. WorkbenchError naming the file otherwise.
    About 0.2 ms a frame, so a dataset is checked before anything is written for it."""
    from PIL import Image

    path = Path(path)
    try:
        with Image.open(path) as im:
            w, h = im.size
            fmt = im.format
            if fmt == "PNG":
                im.verify()
    except FileNotFoundError:
        raise WorkbenchError(f"{path}: missing") from None
    except Exception as e:  # PIL raises many types for damaged files
        detail = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise WorkbenchError(f"{path}: unreadable or damaged image ({detail})") from None
    if fmt == "JPEG":
        with open(path, "rb") as f:
            f.seek(max(0, path.stat().st_size - 64))
            tail = f.read()
        if b"\xff\xd9" not in tail:
            raise WorkbenchError(f"{path}: damaged image (JPEG without its end marker: truncated)")
    return h, w


def check_scene_images(scene: SceneData) -> tuple[int, int]:
    """The one image size (H, W) of a scene's frames, each checked with :func:`check_image_file`;
    WorkbenchError naming the first damaged frame or the first of another size (a scene's
    frames share one size, that of its cam.txt). (0, 0) for a scene without frames."""
    if not scene.image_paths:
        return (0, 0)
    first = check_image_file(scene.image_paths[0])
    for p in scene.image_paths[1:]:
        size = check_image_file(p)
        if size != first:
            raise WorkbenchError(
                f"{p}: image size {size[1]}x{size[0]} differs from {scene.image_paths[0].name} "
                f"({first[1]}x{first[0]}); a scene's frames must share one size (its cam.txt)"
            )
    return first


def load_scene(path: str | Path) -> SceneData:
    """Read one scene folder's index: frames, K and (if present) poses."""
    path = Path(path)
    if not path.is_dir():
        raise WorkbenchError(f"{path}: scene folder missing")
    images = tuple(sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()))
    K = check_intrinsics(read_matrix(path / "cam.txt", (3, 3)), path / "cam.txt")
    poses = None
    if (path / "poses.txt").is_file():
        poses = read_poses_file(path / "poses.txt", expected=len(images))
    return SceneData(path=path, image_paths=images, K=K, poses=poses)


def read_split(root: Path, split: str) -> list[str]:
    """Scene names listed in root/<split>.txt, one a line (blank lines skipped).

    Each entry must be a plain folder name under `root` (no ``/``, no ``..``, not absolute, not a
    symbolic link that points outside `root`): the commands write beside a scene's frames (its
    caches), so an entry that left the root would make them write there. WorkbenchError naming
    the list file, the line and the entry otherwise (workbench.output_paths.resolve_under)."""
    from workbench.output_paths import resolve_under

    f = Path(root) / f"{split}.txt"
    if not f.is_file():
        raise WorkbenchError(
            f"{f}: missing (a sequence-folder dataset lists its scenes in train.txt and val.txt)"
        )
    names = []
    for lineno, line in enumerate(read_text_file(f, "split file").splitlines(), 1):
        name = line.strip()
        if name:
            resolve_under(root, name, f"{f}:{lineno}", plain=True)
            names.append(name)
    return names


def is_scene_folder(path: Path) -> bool:
    """Whether `path` is a scene folder: a folder with a cam.txt whose name does not start with a
    dot. Dot-named folders are never scenes: they are the temporaries of a writer that is still
    running or was killed (``.NAME.PID.XXXXXXXX.partial``, workbench.atomic), half-written."""
    path = Path(path)
    return not path.name.startswith(".") and (path / "cam.txt").is_file()


def scene_folder_names(root: str | Path) -> list[str]:
    """The scene folders of a dataset root (:func:`is_scene_folder`), sorted by name: what every
    command that scans DATA for scenes uses (a split file names them otherwise)."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if is_scene_folder(p))


def list_scenes(root: str | Path, split: str | None = None) -> list[SceneData]:
    """The scenes of a dataset root: those of `split` ('train', 'val'), or all scene folders
    (:func:`scene_folder_names`: folders with a cam.txt, none dot-named) when `split` is None."""
    root = Path(root)
    if not root.is_dir():
        raise WorkbenchError(f"{root}: dataset folder missing")
    if split is None:
        names = scene_folder_names(root)
    else:
        names = read_split(root, split)
    if not names:
        raise WorkbenchError(
            f"{root}: no scenes" + (f" in {split}.txt" if split else " (no folder with a cam.txt)")
        )
    return [load_scene(root / n) for n in names]


def write_split(root: Path, split: str, names: Sequence[str], append: bool = False) -> None:
    """root/<split>.txt listing `names`, one a line, written atomically. `append`: after the lines
    already there, kept byte for byte (a list the user wrote). Every name is checked as
    :func:`read_split` reads it (a plain folder name under `root`), so no list is written that
    the next reader would refuse."""
    from workbench.atomic import atomic_write_text
    from workbench.output_paths import resolve_under

    path = Path(root) / f"{split}.txt"
    for name in names:
        resolve_under(root, name, f"{path}: scene name", plain=True)
    before = read_text_file(path, "split file") if append and path.is_file() else ""
    if before and not before.endswith("\n"):
        before += "\n"
    atomic_write_text(path, before + "".join(f"{n}\n" for n in names))


def why_not_written(folder: Path) -> str:
    """OpenCV's imwrite only returns False: say when the disk is (nearly) full."""
    import shutil

    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return ""
    return ": no space left on device" if free < (1 << 20) else ""


class SceneWriter:
    """Writes one scene folder frame by frame (into whatever folder it is given; callers use
    :func:`workbench.atomic.atomic_directory` so the scene appears only when complete)."""

    def __init__(self, path: Path, K: np.ndarray, image_ext: str = "png", jpeg_quality: int = 95):
        if image_ext not in ("png", "jpg"):
            raise ValueError(f"image_ext must be 'png' or 'jpg', got {image_ext!r}")
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.image_ext = image_ext
        self.jpeg_quality = jpeg_quality
        self.poses: list[np.ndarray] = []
        self.count = 0
        np.savetxt(self.path / "cam.txt", np.asarray(K, dtype=np.float64).reshape(3, 3), fmt="%.9f")

    def add_frame(
        self,
        rgb: np.ndarray,
        pose: np.ndarray | None = None,
        depth: np.ndarray | None = None,
        motion: np.ndarray | None = None,
        flow_next: np.ndarray | None = None,
        flow_prev: np.ndarray | None = None,
        epipolar_next=None,
        epipolar_prev=None,
    ) -> int:
        """Write frame `count`: rgb (H, W, 3) uint8, pose (4, 4) T_world_cam, depth (H, W) float32,
        motion (H, W) ids, flows (H, W, 2) float32, epipolar ground truth (EpipolarTruth of each
        flow's pair). Returns its index."""
        i = self.count
        stem = f"{i:06d}"
        bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
        params = [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality] if self.image_ext == "jpg" else []
        if not cv2.imwrite(str(self.path / f"{stem}.{self.image_ext}"), bgr, params):
            raise WorkbenchError(
                f"{self.path / stem}.{self.image_ext}: cannot write{why_not_written(self.path)}"
            )
        if pose is not None:
            self.poses.append(np.asarray(pose, dtype=np.float64))
        if depth is not None:
            (self.path / "depth").mkdir(exist_ok=True)
            np.save(self.path / "depth" / f"{stem}.npy", depth.astype(np.float32))
        if motion is not None:
            (self.path / "motion").mkdir(exist_ok=True)
            cv2.imwrite(str(self.path / "motion" / f"{stem}.png"), motion.astype(np.uint16))
        for name, flow in (("next", flow_next), ("prev", flow_prev)):
            if flow is not None:
                (self.path / "flow").mkdir(exist_ok=True)
                np.save(self.path / "flow" / f"{stem}_{name}.npy", flow.astype(np.float32))
        for name, truth in (("next", epipolar_next), ("prev", epipolar_prev)):
            if truth is not None:
                from workbench.data.epipolar_truth import write_epipolar_truth

                (self.path / "epipolar").mkdir(exist_ok=True)
                write_epipolar_truth(self.path / "epipolar" / f"{stem}_{name}.npz", truth)
        self.count += 1
        return i

    def close(self) -> None:
        if self.poses:
            if len(self.poses) != self.count:
                raise ValueError(f"{self.path}: {len(self.poses)} poses for {self.count} frames")
            (self.path / "poses.txt").write_text(format_poses(np.stack(self.poses)))
