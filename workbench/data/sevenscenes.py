"""Microsoft 7-Scenes readers (Shotton et al., CVPR 2013): one sequence folder of a scene.

Layout::

    SCENE/camera-intrinsics.txt            3x3 K of the 640x480 images (nominal: fx = fy = 585,
                                           cx 320, cy 240); one level above the sequence
    SCENE/seq-NN/frame-%06d.color.jpg      RGB 640x480, 30 Hz
    SCENE/seq-NN/frame-%06d.pose.txt       4x4 camera to world (T_world_cam), metres
    SCENE/seq-NN/frame-%06d.depth.png      uint16 millimetres, 0 and 65535 = no reading; the
                                           full dataset has one a frame, the redistributed
                                           samples every fourth

The Kinect's depth and colour images are NOT registered to each other: the depth map is the
depth camera's view, a few pixels off the colour image (most at depth edges). It is kept as
ground truth as it is (a median-scaled depth score tolerates the offset; a per-pixel photometric
check against it would not).

Every reader raises a WorkbenchError naming the file it could not use.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from workbench.data.checked import parse_numbers, read_text_file, rigid_poses, where
from workbench.errors import WorkbenchError

__all__ = [
    "IMAGE_SIZE",
    "DEPTH_SCALE",
    "DEPTH_INVALID",
    "INTRINSICS_FILE",
    "SevenScenesSequence",
    "read_pose",
    "read_depth_png",
    "find_intrinsics",
    "load_sevenscenes",
]

IMAGE_SIZE = (480, 640)  # (H, W) of the colour and depth images
DEPTH_SCALE = 1000.0  # depth PNG value per metre
DEPTH_INVALID = 65535  # the dataset's second "no reading" value (besides 0)
INTRINSICS_FILE = "camera-intrinsics.txt"

_FRAME_RE = re.compile(r"^frame-(\d{6})\.(color\.jpg|color\.png|pose\.txt|depth\.png)$")


@dataclasses.dataclass(frozen=True)
class SevenScenesSequence:
    """The frames of one 7-Scenes sequence, in frame order (paths only; nothing decoded).

    frames: (N,) frame numbers; color_paths, pose_paths: N paths; depth_paths: N paths or None
    where the frame has no depth PNG.
    """

    path: Path
    frames: tuple[int, ...]
    color_paths: tuple[Path, ...]
    pose_paths: tuple[Path, ...]
    depth_paths: tuple[Path | None, ...]

    def __len__(self) -> int:
        return len(self.frames)


def read_pose(path: str | Path) -> np.ndarray:
    """A ``frame-*.pose.txt``: 4x4 numbers (T_world_cam, metres) -> (4, 4) float64.
    WorkbenchError naming the file unless it holds 16 finite numbers, 4 a row, a rotation block
    that is a rotation, a translation under MAX_TRANSLATION_M and the last row 0 0 0 1
    (workbench.data.checked)."""
    path = Path(path)
    text = read_text_file(path, "7-Scenes pose file")
    lines = [(k, ln) for k, ln in enumerate(text.splitlines(), 1) if ln.strip()]
    if not lines:
        raise WorkbenchError(f"{path}: {'empty (0 bytes)' if not text else 'blank'}; expected a 4x4 pose")
    if len(lines) != 4:
        raise WorkbenchError(f"{path}: {len(lines)} rows of numbers, expected a 4x4 pose (4 rows)")
    T = np.stack([parse_numbers(ln, path, "pose row", k, count=4) for k, ln in lines])
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        raise WorkbenchError(f"{where(path, lines[3][0])}: the last row of a 4x4 pose must be 0 0 0 1")
    return rigid_poses(T[None], path, "pose")[0]


def read_depth_png(path: str | Path, size: tuple[int, int] = IMAGE_SIZE) -> np.ndarray:
    """A ``frame-*.depth.png`` (uint16 mm) -> (H, W) float32 metres, 0 = no reading (0 and 65535
    in the file). WorkbenchError naming the file when it is unreadable, not 16-bit single
    channel, or not of `size` (H, W)."""
    import cv2

    path = Path(path)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        why = "missing" if not path.exists() else "unreadable or not an image"
        raise WorkbenchError(f"{path}: depth PNG {why}")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise WorkbenchError(
            f"{path}: depth must be a 16-bit single-channel PNG, got {raw.dtype} {raw.shape}"
        )
    if raw.shape != tuple(size):
        raise WorkbenchError(
            f"{path}: depth is {raw.shape[1]}x{raw.shape[0]}, the colour frames are {size[1]}x{size[0]}"
        )
    depth = raw.astype(np.float32) / DEPTH_SCALE
    depth[(raw == 0) | (raw == DEPTH_INVALID)] = 0.0
    return depth


def find_intrinsics(seq_dir: str | Path) -> Path:
    """The ``camera-intrinsics.txt`` of a sequence: in the sequence folder or one level up
    (the dataset's layout). WorkbenchError saying what to give when there is none."""
    seq_dir = Path(seq_dir)
    for d in (seq_dir, seq_dir.parent):
        if (d / INTRINSICS_FILE).is_file():
            return d / INTRINSICS_FILE
    raise WorkbenchError(
        f"{seq_dir.parent / INTRINSICS_FILE}: missing (7-Scenes keeps the intrinsics one level above "
        "the sequence); give --fx F [--fy --cx --cy] or --intrinsics FILE"
    )


def load_sevenscenes(seq_dir: str | Path) -> SevenScenesSequence:
    """Index a sequence folder: every frame number that has any ``frame-NNNNNN.*`` file. Each
    must have its colour image and its pose file (WorkbenchError naming the missing one); the
    depth PNG is optional. Nothing is decoded here."""
    seq_dir = Path(seq_dir)
    if not seq_dir.is_dir():
        raise WorkbenchError(f"{seq_dir}: 7-Scenes sequence folder missing")
    files: dict[int, dict[str, Path]] = {}
    for p in seq_dir.iterdir():
        m = _FRAME_RE.match(p.name)
        if m:
            kind = m.group(2).split(".")[0]
            files.setdefault(int(m.group(1)), {})[kind] = p
    if not files:
        raise WorkbenchError(
            f"{seq_dir}: no frame-NNNNNN.color.jpg / .pose.txt files (not a 7-Scenes sequence)"
        )
    frames = sorted(files)
    for f in frames:
        for kind, name in (("color", "color.jpg"), ("pose", "pose.txt")):
            if kind not in files[f]:
                raise WorkbenchError(f"{seq_dir / f'frame-{f:06d}.{name}'}: missing ({kind} of frame {f})")
    return SevenScenesSequence(
        path=seq_dir,
        frames=tuple(frames),
        color_paths=tuple(files[f]["color"] for f in frames),
        pose_paths=tuple(files[f]["pose"] for f in frames),
        depth_paths=tuple(files[f].get("depth") for f in frames),
    )
