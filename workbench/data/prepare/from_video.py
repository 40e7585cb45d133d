"""`sfmwb prepare video`: a user's own frames, a folder of images (sorted by name) or a video
file, into one scene, with K given at the original size. With a ``motion`` config the frames are
thinned of static and slow ones after the stride (workbench.data.static_frames)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.data.folders import IMAGE_SUFFIXES, read_image
from workbench.data.prepare.common import PrepareConfig, PrepareReport, intrinsics_from_values, thin_frames
from workbench.data.prepare.scene_writing import (
    check_kept_scene,
    kept_existing,
    scene_target,
    write_prepared_scene,
)
from workbench.data.prepare.split_lists import existing_scenes, users_splits, write_splits
from workbench.data.static_frames import MotionConfig
from workbench.errors import WorkbenchError

__all__ = ["prepare_video"]


def _video_frames(path: Path, every: int) -> list[np.ndarray]:
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise WorkbenchError(f"{path}: cannot open as a video")
    frames, k = [], 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        if k % every == 0:
            frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        k += 1
    cap.release()
    if not frames:
        raise WorkbenchError(f"{path}: no frames could be decoded")
    return frames


def prepare_video(
    source: Path,
    out: Path,
    cfg: PrepareConfig,
    fx: float | None = None,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    intrinsics_file: Path | None = None,
    stride: int = 1,
    name: str | None = None,
    motion: MotionConfig | None = None,
) -> PrepareReport:
    """A folder of frames (sorted by name) or a video file into one scene. The intrinsics are
    those of the original frames; they are scaled to the output size. `motion`: thin static /
    slow frames after the stride (module docstring)."""
    source, out = Path(source), Path(out)
    if stride < 1:
        raise WorkbenchError(f"prepare video --stride: must be at least 1, got {stride}")
    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)[::stride]
        if len(files) < cfg.min_run:
            raise WorkbenchError(
                f"{source}: {len(files)} frames (png/jpg) at stride {stride}, need at least {cfg.min_run}"
            )
        first = read_image(files[0])

        def load(p):
            return read_image(p), None, None

        frames: list = files
    elif source.is_file():
        imgs = _video_frames(source, stride)
        if len(imgs) < cfg.min_run:
            raise WorkbenchError(
                f"{source}: {len(imgs)} frames at stride {stride}, need at least {cfg.min_run}"
            )
        first = imgs[0]

        def load(k):
            return imgs[k], None, None

        frames = list(range(len(imgs)))
    else:
        raise WorkbenchError(f"{source}: no such folder or video file")
    K = intrinsics_from_values(first.shape[:2], fx, fy, cx, cy, intrinsics_file)
    report = PrepareReport(out=out)
    scene = name or source.resolve().stem
    # before any work: the scene's folder (a plain name inside --out; with --force one of
    # sfmwb's scenes) and the split lists there (the user's entries must be readable)
    scene_target(out, scene, cfg, what="--name" if name else "scene name (the source's name)")
    users_splits(out)
    if kept_existing(out, scene, cfg, report):
        check_kept_scene(out / scene, K, first.shape[:2], cfg)  # same size and --fx, or refused
    else:
        frames = thin_frames(frames, lambda f: load(f)[0], K, motion, scene, cfg, report)
        if not frames:
            raise WorkbenchError(f"{source}: {report.notes[-1]}")
        names = [f.name if isinstance(f, Path) else str(f * stride) for f in frames]
        # a folder of frames is its own original; a video file's frames exist only decoded
        originals = list(frames) if source.is_dir() else None
        write_prepared_scene(out, scene, K, frames, load, cfg, report, sources=names, originals=originals)
    # one own video is its own validation scene too; the user's lists are only added to
    write_splits(out, existing_scenes(out), cfg, report=report, every_scene_in_val=True)
    return report
