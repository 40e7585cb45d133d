"""The typed configs of `sfmwb eval depth` and `sfmwb eval pose`: one frozen dataclass each.

The command builds one from its options (or from a config file, ``--config``, with the options
typed on the command line replacing the file's values) and hands it whole to
:func:`workbench.evaluation.run_depth.run_depth` (which runs ``run_moving`` with the same
config where ``moving`` is set) or :func:`workbench.evaluation.run_pose.run_pose`. Each field
is named as its option's dest (``kitti_raw`` is ``--kitti-raw``), except the switches that the
command line spells as a negation: ``median_scaling`` (``--no-median-scaling``) and
``progress`` (``--no-progress``). A field's ``metadata["type"]`` is its option's validator
(workbench.cli_types): a config file's value is checked as the option's is.

Construction checks what the parser cannot: the combinations of sources (exactly one of
``checkpoint`` and ``predictions`` for depth, at most one for pose, ``moving`` only with
``data``, ...), each a WorkbenchError of one line. No torch here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from workbench.cli_types import existing_dir, existing_file, finite_float, int_range, output_dir, output_file
from workbench.cli_types import recording_target as _recording_target
from workbench.errors import WorkbenchError

__all__ = ["EvalDepthConfig", "EvalPoseConfig", "EvalConfig", "NEGATED_SWITCHES", "EXCLUSIVE"]


def _f(default: Any, help: str, **metadata: Any) -> Any:
    return dataclasses.field(default=default, metadata={"help": help, **metadata})


NEGATED_SWITCHES = {"median_scaling": "no_median_scaling", "progress": "no_progress"}
"""Field -> the dest of the switch that turns it off."""


@dataclass(frozen=True)
class _EvalCommon:
    """The fields both evaluations have: the checkpoint and the outputs."""

    checkpoint: str | None = _f(None, "an sfmwb (or imported) checkpoint", type=existing_file)
    json: str | None = _f(None, "write the report as JSON (atomically)", type=output_file())
    record: str | None = _f(
        None, "record the evaluation to Rerun (.rrd file or grpc:// URL)", type=_recording_target
    )
    device: str | None = _f(None, "torch device for checkpoint (default: cuda if available)")
    progress: bool = _f(True, "progress output on stderr")


@dataclass(frozen=True)
class EvalDepthConfig(_EvalCommon):
    """`sfmwb eval depth`: the Eigen protocol under each cap, and optionally the moving objects
    (``run_moving``), point clouds and PLY files."""

    kitti_raw: str | None = _f(None, "KITTI raw root (GT from velodyne + calib)", type=existing_dir)
    data: str | None = _f(None, "sequence folders with depth/ (synthetic, TUM)", type=existing_dir)
    split: str | None = _f(None, "kitti_raw: the image list; data: test, val, train or all")
    predictions: str | None = _f(None, "(N, H, W) depth .npy in SfMLearner's format", type=existing_file)
    frames: str | None = _f(None, "frames.txt naming the rows", type=existing_file)
    max_depth: tuple[float, ...] = _f(
        (80.0, 50.0), "caps in metres; the first is the headline", type=finite_float(0.0, min_inclusive=False)
    )
    crop: Literal["eigen", "none", "auto"] = _f(
        "auto", "valid-pixel crop (auto: eigen for kitti_raw, else none)"
    )
    gt_pixel_offset: int = _f(1, "kitti_raw: velodyne pixel = round(u) - offset", type=int_range(0, 1))
    gt_depth: Literal["velodyne-x", "camera-z"] = _f("velodyne-x", "kitti_raw: the depth of a velodyne point")
    median_scaling: bool = _f(True, "scale each prediction by the median ratio (off: the raw scale)")
    moving: bool = _f(False, "moving objects vs motion/ masks (needs data)")
    pointclouds: bool = _f(False, "chamfer distance and ICP RMSE/fitness per frame")
    ply: str | None = _f(None, "export predicted and GT point clouds as PLY", type=output_dir)
    limit: int | None = _f(None, "only the first N images", type=int_range(1))

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_depth", tuple(float(c) for c in self.max_depth))
        if (self.kitti_raw is None) == (self.data is None):
            raise WorkbenchError("eval depth: give exactly one of --kitti-raw and --data")
        if (self.checkpoint is None) == (self.predictions is None):
            raise WorkbenchError("eval depth: give exactly one of --checkpoint and --predictions")
        if self.moving and self.data is None:
            raise WorkbenchError("eval depth --moving: needs --data (sequence folders with motion/)")
        if not self.max_depth:
            raise WorkbenchError("eval depth: --max-depth needs at least one cap")

    @property
    def applied_crop(self) -> str:
        """The crop of the protocol: ``crop``, with auto resolved (eigen for KITTI raw, else none)."""
        if self.crop != "auto":
            return self.crop
        return "eigen" if self.kitti_raw else "none"


@dataclass(frozen=True)
class EvalPoseConfig(_EvalCommon):
    """`sfmwb eval pose`: snippet ATE and ATDE of a checkpoint, snippet files or the five-point
    algorithm alone."""

    kitti_odometry: str | None = _f(
        None, "odometry root (sequences/, poses/) or one sequence folder (image_2/)", type=existing_dir
    )
    data: str | None = _f(None, "sequence folders with poses.txt (synthetic, TUM)", type=existing_dir)
    sequence: str | None = _f(None, "kitti_odometry: sequence name, e.g. 09")
    cam: int | None = _f(None, "kitti_odometry: camera (default: 2 where image_2/ exists)", type=int_range(0))
    frames: str | None = _f(None, "kitti_odometry: only these frames, FIRST-LAST, e.g. 12-14")
    split: str | None = _f(None, "data: test, val, train or all")
    predictions: str | None = _f(None, "SfMLearner snippet files (or sfmwb predict's OUT)", type=existing_dir)
    five_point: bool = _f(False, "five-point ATDE; alone: five-point only")
    length: int | None = _f(
        None, "snippet length (default: the model's, the files', or 3)", type=int_range(3)
    )
    stride: int = _f(1, "frame stride inside a snippet", type=int_range(1))

    def __post_init__(self) -> None:
        if (self.kitti_odometry is None) == (self.data is None):
            raise WorkbenchError("eval pose: give exactly one of --kitti-odometry and --data")
        if self.checkpoint and self.predictions:
            raise WorkbenchError("eval pose: give --checkpoint or --predictions, not both")
        if self.data is not None and (self.frames or self.cam is not None):
            raise WorkbenchError("--frames and --cam work with --kitti-odometry only")


EvalConfig = EvalDepthConfig | EvalPoseConfig

EXCLUSIVE: dict[type, tuple[tuple[str, ...], ...]] = {
    EvalDepthConfig: (("kitti_raw", "data"), ("checkpoint", "predictions")),
    EvalPoseConfig: (("kitti_odometry", "data"), ("checkpoint", "predictions")),
}
"""The fields of which a run takes one: typing one of them on the command line replaces the
others of a config file (``--predictions P`` over a file with a checkpoint)."""
