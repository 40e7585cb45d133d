"""A KITTI odometry sequence, found in the official layout (``ROOT/sequences/NN``, poses in
``ROOT/poses/NN.txt``) or in a trimmed copy of one sequence folder: its frames, ground-truth
poses, K and timestamps."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from workbench.data.checked import numeric_lines
from workbench.data.kitti.calibration import read_odometry_calib
from workbench.errors import WorkbenchError

__all__ = ["read_times", "OdometrySequence", "find_odometry_sequence", "KITTI_ODOMETRY_K2"]

# K of image_2 for odometry sequences 04-12 (all recorded on 2011_09_30 / 2011_10_03 calibrations),
# used only when a sequence folder has no calib.txt (e.g. ../shared/data/kitti_odom_06).
KITTI_ODOMETRY_K2 = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])


def read_times(path: str | Path) -> np.ndarray:
    """times.txt (one timestamp a line) -> (N,) float64 seconds, N >= 1, finite."""
    rows, _ = numeric_lines(path, "timestamp (seconds)", 1, file_kind="times file")
    return rows[:, 0]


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
