"""Prediction files and where predictions come from, for the evaluation runs.

Depth: a checkpoint (:func:`model_predictions`, workbench.inference) or an SfMLearner-format
``.npy`` (N, h, w) of depth (:func:`array_predictions`): its rows follow the split's order, or
``frames.txt`` beside it (``scene frame_stem`` per row, as `sfmwb predict` writes it) says which
frame each row is.

Poses: SfMLearner's snippet files, one per snippet, ``%06d.txt`` after its first frame, n lines
``t tx ty tz qx qy qz qw``: the pose of frame i in the first frame's coordinates (``T_first_i``,
camera i to camera first), read and written here; a folder of them is ``DIR/<scene>/%06d.txt``
or ``DIR/%06d.txt`` (`sfmwb predict`'s ``OUT`` holds them under ``OUT/poses``).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from workbench.errors import WorkbenchError
from workbench.evaluation.items import DepthItem
from workbench.geometry_np import quaternion_to_rotation, rotation_to_quaternion

__all__ = [
    "open_prediction_array",
    "load_prediction_array",
    "Predictions",
    "array_predictions",
    "model_predictions",
    "read_snippet_file",
    "format_snippet",
    "snippet_pose_dir",
    "snippet_length",
    "find_snippet_file",
]

_KITTI_SCENE_RE = re.compile(r"^(\d{4}_\d{2}_\d{2}_drive_\d{4}_sync)_(\d{2})(?:_\d+)?$")


# --------------------------------------------------------------------------------------------
# Depth
# --------------------------------------------------------------------------------------------


def open_prediction_array(path: Path, nonfinite_rows: str = "refuse") -> tuple[np.ndarray, np.ndarray]:
    """An SfMLearner-format predictions file, memory-mapped: (N, h, w) (or (N, 1, h, w)) real
    depth, read in chunks to check every row -> (the (N, h, w) array, (N,) bool rows holding NaN
    or inf). One rule for every reader (eval, the app): WorkbenchError naming the file and the
    first bad row for a wrong shape or type, a row with zero or negative depth, and (unless
    `nonfinite_rows` is "count", the app's choice: such frames show no depth) a non-finite row."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: predictions file missing")
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as e:
        raise WorkbenchError(f"{path}: not a numpy array file ({e})") from None
    if arr.ndim == 4 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 3:
        raise WorkbenchError(f"{path}: expected depth predictions of shape (N, H, W), got {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise WorkbenchError(f"{path}: expected real-valued depth, got dtype {arr.dtype}")
    nonfinite = np.zeros(len(arr), bool)
    nonpositive = np.zeros(len(arr), bool)
    for i in range(0, len(arr), 64):
        block = np.asarray(arr[i : i + 64], dtype=np.float32).reshape(min(64, len(arr) - i), -1)
        nonfinite[i : i + len(block)] = ~np.isfinite(block).all(1)
        nonpositive[i : i + len(block)] = (block <= 0).any(1)
    if nonpositive.any():
        raise WorkbenchError(
            f"{path}: row {int(np.flatnonzero(nonpositive)[0])} holds zero or negative depths "
            f"({int(nonpositive.sum())} rows; SfMLearner's format holds depth, not disparity)"
        )
    if nonfinite.any() and nonfinite_rows != "count":
        raise WorkbenchError(
            f"{path}: row {int(np.flatnonzero(nonfinite)[0])} holds NaN or infinite values "
            f"({int(nonfinite.sum())} rows affected)"
        )
    return arr, nonfinite


def load_prediction_array(path: Path) -> np.ndarray:
    """An SfMLearner-format predictions file as (N, h, w) float32 depth, every row checked
    (:func:`open_prediction_array`; a non-finite row is refused)."""
    arr, _ = open_prediction_array(path)
    return np.asarray(arr, dtype=np.float32)


def _frames_txt_keys(path: Path, kitti_raw: bool) -> list[tuple]:
    """frames.txt ('scene frame_stem' per row) -> one key per row. For KITTI raw the scene is
    either a prepared test scene ``<drive>_<cam>`` (``sfmwb prepare kitti-raw --split test``) or
    the image folder ``<date>/<drive>/image_0k/data`` (``sfmwb predict CKPT test_files_eigen.txt``)."""
    from workbench.data import kitti
    from workbench.data.folders import read_text_file

    keys = []
    for lineno, line in enumerate(read_text_file(path, "frames list").splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2:
            raise WorkbenchError(f"{path}:{lineno}: expected 'scene frame_stem'")
        scene, stem = parts
        if not kitti_raw:
            keys.append((scene, stem))
            continue
        m = _KITTI_SCENE_RE.match(scene)
        if m and stem.isdigit():
            keys.append((m.group(1), int(m.group(2)), int(stem)))
        elif "/" in scene:
            e = kitti.parse_eigen_file_line(f"{scene}/{stem}.png", f"{path}:{lineno}")
            keys.append(e.key)
        else:
            raise WorkbenchError(
                f"{path}:{lineno}: {scene} {stem} does not name a KITTI raw frame (expected "
                "'<date>_drive_<nnnn>_sync_<cam> <frame>' or '<date>/<drive>/image_0k/data <frame>')"
            )
    return keys


@dataclasses.dataclass
class Predictions:
    """Rows of predictions for a list of items."""

    source: str
    get: Callable[[int], np.ndarray]  # item index -> (h, w) depth


def array_predictions(
    path: Path, items: Sequence[DepthItem], split_name: str, kitti_raw: bool, frames_file: Path | None = None
) -> Predictions:
    arr = load_prediction_array(path)
    frames_file = frames_file or (Path(path).parent / "frames.txt")
    if Path(frames_file).is_file():
        keys = _frames_txt_keys(Path(frames_file), kitti_raw)
        if len(keys) != len(arr):
            raise WorkbenchError(f"{frames_file}: {len(keys)} lines for {len(arr)} rows of {path}")
        row = {k: r for r, k in enumerate(keys)}
        missing = [it.label for it in items if it.key not in row]
        if missing:
            raise WorkbenchError(
                f"{frames_file}: no prediction for {len(missing)} of the {len(items)} images of "
                f"{split_name} (first: {missing[0]})"
            )
        index = [row[it.key] for it in items]
        return Predictions(f"{path} (rows by {frames_file})", lambda i: arr[index[i]])
    if len(arr) != len(items):
        raise WorkbenchError(
            f"{path}: {len(arr)} predictions, but {split_name} lists {len(items)} images "
            "(rows must follow its order, or a frames.txt beside the file must name them)"
        )
    return Predictions(str(path), lambda i: arr[i])


def model_predictions(model, items: Sequence[DepthItem], batch_size: int = 8) -> Predictions:
    cache: dict[int, np.ndarray] = {}

    def get(i: int) -> np.ndarray:
        if i not in cache:
            cache.clear()
            idx = list(range(i, min(i + batch_size, len(items))))
            preds = model.predict_depth([items[j].load_image() for j in idx], batch_size)
            cache.update(dict(zip(idx, preds, strict=True)))
        return cache[i]

    return Predictions(f"checkpoint {model.path}", get)


# --------------------------------------------------------------------------------------------
# Poses: SfMLearner snippet files
# --------------------------------------------------------------------------------------------


def read_snippet_file(path: str | Path, expected_lines: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """An SfMLearner snippet file -> (times (n,), T_first_i (n, 4, 4)). Each line (``#`` comments
    and blank lines skipped) holds 8 finite numbers ``t tx ty tz qx qy qz qw``, a non-zero
    quaternion and a translation under MAX_TRANSLATION_M (workbench.data.checked); at least 2
    lines, `expected_lines` when given. WorkbenchError naming the file and line otherwise."""
    from workbench.data.checked import numeric_lines, rigid_poses

    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: snippet pose file missing")
    a, linenos = numeric_lines(
        path, "snippet pose (t tx ty tz qx qy qz qw)", 8, comments=True, file_kind="snippet pose file"
    )
    if expected_lines is not None and len(a) != expected_lines:
        raise WorkbenchError(
            f"{path}: {len(a)} poses, expected {expected_lines} (one per frame of the snippet)"
        )
    if len(a) < 2:
        raise WorkbenchError(f"{path}: {len(a)} poses; a snippet has at least 2")
    zero = np.linalg.norm(a[:, 4:], axis=1) < 1e-12
    if zero.any():
        raise WorkbenchError(f"{path}:{linenos[int(np.flatnonzero(zero)[0])]}: holds a zero quaternion")
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, :3] = quaternion_to_rotation(a[:, 4:])
    T[:, :3, 3] = a[:, 1:4]
    return a[:, 0], rigid_poses(T, path, "snippet pose", linenos)


def format_snippet(times: Sequence[float], T_first_i: np.ndarray) -> str:
    """(n,) times and (n, 4, 4) poses -> the text of an SfMLearner snippet file."""
    q = rotation_to_quaternion(T_first_i[:, :3, :3])
    lines = []
    for t, T, qq in zip(times, T_first_i, q, strict=True):
        vals = [T[0, 3], T[1, 3], T[2, 3], *qq]
        lines.append(f"{float(t):.6f} " + " ".join(f"{v:.10f}" for v in vals))
    return "\n".join(lines) + "\n"


def snippet_pose_dir(pred_dir: Path) -> Path:
    """The folder of snippet files that ``--predictions DIR`` names: DIR itself, or DIR/poses
    when DIR is `sfmwb predict`'s OUT (OUT/poses/<scene>/%06d.txt)."""
    pred_dir = Path(pred_dir)
    if not pred_dir.is_dir():
        raise WorkbenchError(f"{pred_dir}: predictions folder missing")
    if (pred_dir / "poses").is_dir() and not any(p.stem.isdigit() for p in pred_dir.glob("*.txt")):
        return pred_dir / "poses"
    return pred_dir


def snippet_length(pred_dir: Path) -> int:
    """The number of frames of the snippets in a folder of snippet files (lines of the first)."""
    files = sorted(p for p in pred_dir.rglob("*.txt") if p.stem.isdigit())
    if not files:
        raise WorkbenchError(f"{pred_dir}: no snippet pose files (%06d.txt)")
    from workbench.data.folders import read_text_file

    text = read_text_file(files[0], "snippet pose file")
    n = sum(1 for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#"))
    if n < 2:
        raise WorkbenchError(f"{files[0]}: {n} poses; a snippet has at least 2")
    return n


def find_snippet_file(pred_dir: Path, scene: str, first_frame: int) -> tuple[Path | None, Path]:
    """The snippet file of the snippet of `scene` that starts at `first_frame`: DIR/<scene>/%06d.txt,
    else DIR/%06d.txt -> (the file, or None where neither exists; the path it is expected at)."""
    cand = [pred_dir / scene / f"{first_frame:06d}.txt", pred_dir / f"{first_frame:06d}.txt"]
    return next((c for c in cand if c.is_file()), None), cand[0]
