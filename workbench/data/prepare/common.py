"""What every preparer of :mod:`workbench.data.prepare` shares: the output settings
(:class:`PrepareConfig`), the record of what was written (:class:`PrepareReport`), runs of
consecutive frames, the thinning of static and slow frames, and K from the command line's
intrinsics options."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from workbench.data.folders import read_matrix
from workbench.data.static_frames import MotionConfig, thin_by_parallax
from workbench.errors import WorkbenchError

__all__ = [
    "PrepareConfig",
    "PrepareReport",
    "consecutive_runs",
    "strided_runs",
    "intrinsics_from_values",
    "thin_frames",
]


@dataclasses.dataclass(frozen=True)
class PrepareConfig:
    """Output size and format of prepared scenes."""

    height: int = 128
    """output image height (divisible by 8)."""
    width: int = 416
    """output image width (divisible by 8)."""
    image_ext: str = "png"
    """'png' (lossless) or 'jpg'."""
    min_run: int = 3
    """shortest run of consecutive frames kept as a scene (a 3-frame snippet needs 3)."""
    overwrite: bool = False
    """replace existing scenes instead of keeping them."""
    val_fraction: float = 0.1
    """share of scenes listed in val.txt (at least one when there are two scenes or more)."""

    def __post_init__(self):
        from workbench.data.sizes import check_image_size

        check_image_size(self.height, self.width, "prepare --height/--width")
        if self.image_ext not in ("png", "jpg"):
            raise WorkbenchError(f"prepare --ext: must be png or jpg, got {self.image_ext!r}")


DEFAULT_CONFIG = PrepareConfig()
"""The preparers' default output: 128x416 (KITTI's aspect), PNG, runs of 3 frames or more."""
DEFAULT_CONFIG_4_3 = PrepareConfig(height=192, width=256)
"""TUM RGB-D's and 7-Scenes' default: their 4:3 frames at 192x256."""


@dataclasses.dataclass
class PrepareReport:
    """What a preparation wrote."""

    out: Path
    scenes: list[str] = dataclasses.field(default_factory=list)
    frames: int = 0
    skipped_existing: list[str] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)

    def summary(self) -> str:
        s = f"{self.out}: {len(self.scenes)} scenes, {self.frames} frames written"
        if self.skipped_existing:
            s += f", {len(self.skipped_existing)} existing scenes kept"
        return s


def consecutive_runs(ids: Iterable[int], step: int = 1) -> list[list[int]]:
    """Sorted ids -> runs where each id is the previous + step, e.g. [1,2,3,5,6] -> [[1,2,3],[5,6]]."""
    runs: list[list[int]] = []
    for i in sorted(ids):
        if runs and i == runs[-1][-1] + step:
            runs[-1].append(i)
        else:
            runs.append([i])
    return runs


def strided_runs(
    ids: Iterable[int], start: int, stride: int, min_run: int, stem: str
) -> list[tuple[str, list[int]]]:
    """The scenes of every `stride`-th frame: of the `ids` (original frame numbers) those with
    ``(i - start) % stride == 0``, cut into runs where a frame of that step is missing, runs
    shorter than `min_run` dropped -> [(scene name, run)], named `stem`, or ``stem_0``,
    ``stem_1`` ... where there are several."""
    runs = consecutive_runs([i for i in ids if (i - start) % stride == 0], step=stride)
    runs = [r for r in runs if len(r) >= min_run]
    return [(stem + (f"_{k}" if len(runs) > 1 else ""), r) for k, r in enumerate(runs)]


def intrinsics_from_values(
    size: tuple[int, int],
    fx: float | None,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    intrinsics_file: Path | None = None,
) -> np.ndarray:
    """K (3, 3) at the original image size (H, W) from --fx [--fy --cx --cy] or an intrinsics file
    (3x3, like cam.txt). fy defaults to fx, the principal point to the image centre."""
    if intrinsics_file is not None:
        if fx is not None:
            raise WorkbenchError("give either --intrinsics FILE or --fx/--fy/--cx/--cy, not both")
        return read_matrix(Path(intrinsics_file), (3, 3))
    if fx is None:
        raise WorkbenchError(
            "the camera's intrinsics are needed: --fx F [--fy --cx --cy] or --intrinsics FILE"
        )
    H, W = size
    fy = fx if fy is None else fy
    cx = (W - 1) / 2 if cx is None else cx
    cy = (H - 1) / 2 if cy is None else cy
    if fx <= 0 or fy <= 0:
        raise WorkbenchError(f"focal lengths must be positive, got fx={fx}, fy={fy}")
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)


def thin_frames(
    frames: Sequence,
    load_rgb: Callable,
    K: np.ndarray,
    motion: MotionConfig | None,
    name: str,
    cfg: PrepareConfig,
    report: PrepareReport,
) -> list:
    """The frames of one run left after dropping static / slow ones (workbench.data.static_frames),
    with the scene's note; [] (and a note) when fewer than cfg.min_run remain."""
    frames = list(frames)
    if motion is None:
        return frames
    thinning = thin_by_parallax(frames, load_rgb, K, motion)
    report.notes.append(thinning.note(name))
    kept = [frames[k] for k in thinning.kept]
    if len(kept) < cfg.min_run:
        report.notes.append(
            f"{name}: {len(kept)} frames left, fewer than --min-run {cfg.min_run}: not written"
        )
        return []
    return kept
