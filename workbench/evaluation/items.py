"""What the evaluation runs score: the images of a depth evaluation (:class:`DepthItem`) and the
sequences of a pose evaluation (:class:`PoseSequence`).

Depth items come from a KITTI raw tree and a split list (ground truth from velodyne + calib,
``test_files_eigen.txt`` order) or from sequence folders with ``depth/`` (synthetic, prepared
TUM). Pose sequences come from sequence folders with ``poses.txt`` or from a KITTI odometry
sequence.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import WorkbenchError

__all__ = [
    "DepthItem",
    "kitti_raw_items",
    "folder_items",
    "PoseSequence",
    "parse_frame_range",
    "folder_pose_sequences",
    "odometry_pose_sequence",
]

# --------------------------------------------------------------------------------------------
# Depth: the images
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DepthItem:
    """One evaluated image. key: how frames.txt names it; label: how reports name it."""

    label: str
    key: tuple
    load_gt: Callable[[], np.ndarray]
    load_image: Callable[[], np.ndarray]
    K: np.ndarray  # (3, 3) at the ground truth's size
    load_motion: Callable[[], np.ndarray] | None = None
    scene: Any = None
    index: int = -1


def kitti_raw_items(
    raw: Path, split_file: Path, pixel_offset: int = 1, depth_kind: str = "velodyne_x"
) -> list[DepthItem]:
    """The images of a split list over a KITTI raw tree (ground truth: velodyne, no interpolation;
    depth_kind as workbench.data.kitti.velodyne_depth_map)."""
    from workbench.data import kitti

    raw = Path(raw)
    if not raw.is_dir():
        raise WorkbenchError(f"{raw}: KITTI raw folder missing")
    entries = kitti.read_eigen_files(split_file)
    K_cache: dict[tuple[str, int], np.ndarray] = {}
    items = []
    for e in entries:
        ck = (e.date, e.cam)
        if ck not in K_cache:
            K_cache[ck] = kitti.read_cam_to_cam(raw / e.date / "calib_cam_to_cam.txt", e.cam).K
        drive_path = raw / e.date / e.drive

        def gt(e=e):
            return kitti.raw_depth_map(raw, e.date, e.drive, e.frame, e.cam, pixel_offset, depth_kind)

        def img(e=e, drive_path=drive_path):
            from workbench.data.folders import read_image

            return read_image(kitti.resolve_raw_image(drive_path, e.cam, e.frame))

        items.append(
            DepthItem(
                label=f"{e.date}/{e.drive}/image_{e.cam:02d}/data/{e.frame:010d}",
                key=(e.drive, e.cam, e.frame),
                load_gt=gt,
                load_image=img,
                K=K_cache[ck],
            )
        )
    return items


def _scene_names(root: Path, split: str | None) -> list[str]:
    from workbench.data.folders import read_split, scene_folder_names

    if split in (None, "auto"):
        for s in ("test", "val"):
            if (root / f"{s}.txt").is_file():
                return read_split(root, s)
        split = "all"
    if split == "all":
        return scene_folder_names(root)
    return read_split(root, split)


def folder_items(root: Path, split: str | None = None, need: str = "depth") -> list[DepthItem]:
    """Frames with ground-truth depth (need='depth') of the scenes of a sequence-folder dataset
    (split: 'test', 'val', 'train', 'all', or None = test.txt, else val.txt, else all).
    Frames without a depth file (a sensor that reads every k-th frame) are left out, so they
    are neither scored nor counted in n_images."""
    from workbench.data.folders import load_scene

    root = Path(root)
    if not root.is_dir():
        raise WorkbenchError(f"{root}: dataset folder missing")
    items = []
    for name in _scene_names(root, split):
        scene = load_scene(root / name)
        # real sensors give depth for a subset of frames (KITTI velodyne, 7-Scenes): score those
        frames = scene.depth_frames if need == "depth" else range(len(scene))
        for i in frames:
            motion = (lambda s=scene, i=i: s.read_motion(i)) if scene.motion_path(i).is_file() else None
            items.append(
                DepthItem(
                    label=f"{scene.name} {scene.frame_stem(i)}",
                    key=(scene.name, scene.frame_stem(i)),
                    load_gt=lambda s=scene, i=i: s.read_depth(i),
                    load_image=lambda s=scene, i=i: s.read_image(i),
                    K=scene.K,
                    load_motion=motion,
                    scene=scene,
                    index=i,
                )
            )
    if not items:
        raise WorkbenchError(
            f"{root}: no frames with ground-truth depth (depth/*.npy) in the chosen scenes "
            "(KITTI raw's ground truth is its velodyne: use --kitti-raw RAW)"
        )
    return items


# --------------------------------------------------------------------------------------------
# Pose: the sequences
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PoseSequence:
    """Frames with ground-truth poses. frames: frame numbers (files of snippet predictions are
    named after them); poses: (N, 4, 4) T_world_cam of those frames; scene: SceneData or None."""

    name: str
    frames: tuple[int, ...]
    image_paths: tuple[Path, ...]
    poses: np.ndarray
    K: np.ndarray
    scene: Any = None

    def read_image(self, k: int) -> np.ndarray:
        from workbench.data.folders import read_image

        return read_image(self.image_paths[k])


def parse_frame_range(text: str | None) -> tuple[int, int] | None:
    """'12-14' -> (12, 14) inclusive; None -> None."""
    if not text:
        return None
    m = re.fullmatch(r"\s*(\d+)\s*-\s*(\d+)\s*", text)
    if not m or int(m.group(1)) > int(m.group(2)):
        raise WorkbenchError(f"--frames: expected FIRST-LAST (e.g. 12-14), got {text!r}")
    return int(m.group(1)), int(m.group(2))


def folder_pose_sequences(root: Path, split: str | None = None) -> list[PoseSequence]:
    from workbench.data.folders import load_scene

    root = Path(root)
    if not root.is_dir():
        raise WorkbenchError(f"{root}: dataset folder missing")
    if (root / "cam.txt").is_file():
        scenes = [load_scene(root)]
    else:
        scenes = [load_scene(root / n) for n in _scene_names(root, split)]
    out = []
    for s in scenes:
        if s.poses is None:
            continue
        out.append(PoseSequence(s.name, tuple(range(len(s))), s.image_paths, s.poses, s.K, s))
    if not out:
        raise WorkbenchError(f"{root}: no scene has ground-truth poses (poses.txt)")
    return out


def odometry_pose_sequence(
    root: Path, sequence: str | None = None, frames: tuple[int, int] | None = None, cam: int = 2
) -> PoseSequence:
    from workbench.data import kitti

    seq = kitti.find_odometry_sequence(root, sequence, cam)
    if seq.poses is None:
        raise WorkbenchError(f"{root}: no ground-truth poses found (poses/{seq.name}.txt)")
    keep = [k for k, f in enumerate(seq.frames) if frames is None or frames[0] <= f <= frames[1]]
    if not keep:
        raise WorkbenchError(f"{seq.image_dir}: no frames in {frames[0]}-{frames[1]}")
    fr = tuple(seq.frames[k] for k in keep)
    return PoseSequence(seq.name, fr, tuple(seq.image_paths[k] for k in keep), seq.poses[list(fr)], seq.K)
