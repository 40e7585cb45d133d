"""Every Rerun entity path and timeline name of the project, and the default blueprints.

Only this module spells entity paths: a typo elsewhere would silently create a new entity.
The camera tree follows Rerun's own examples (and method.md's conventions):

- ``world`` is the frame of the snippet's TARGET camera (x right, y down, z forward, RDF).
- ``world/<camera>`` holds the camera's ``Transform3D`` (camera-to-world, ``T_world_cam``),
  ``world/<camera>/image`` its ``Pinhole`` (``camera_xyz=RDF``), and the images of that camera
  sit below it (``world/<camera>/image/rgb``), so 2D and 3D views link up.
- Maps defined on the target's pixel grid but belonging to one source (the warped source, its
  photometric error, epipolar weight, validity and explainability masks) live under
  ``maps/src<i>/...``; maps of the target alone under ``maps/target/...``.
- Scalars live under ``train/...`` (training) or ``eval/metrics/...`` (evaluation).

Timelines: ``step`` (sequence, training), ``wall`` (duration in seconds since the run started),
``frame`` (sequence, evaluation).

This module imports rerun only inside the blueprint builders, so the path functions can be
used without it.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    import rerun.blueprint as rrb

__all__ = [
    "STEP",
    "WALL",
    "FRAME",
    "APP_ID",
    "WORLD",
    "TARGET",
    "TARGET_IMAGE",
    "TARGET_RGB",
    "TARGET_DEPTH",
    "TARGET_GT_DEPTH",
    "TARGET_GT_MOTION",
    "TARGET_GRID",
    "TARGET_POINTS",
    "INV_DEPTH",
    "TRAJ_PRED",
    "TRAJ_GT",
    "LOSS_TOTAL",
    "LR",
    "GRAD_NORM",
    "STEP_TIME",
    "SAMPLES_PER_S",
    "VAL_LOSS",
    "HIST_WEIGHT",
    "HIST_RESIDUAL",
    "MOVING_SCORE",
    "AUTO_MASK",
    "E_SOURCE",
    "moving_auc_path",
    "RUN_INFO",
    "term_path",
    "src_camera",
    "src_image",
    "src_rgb",
    "src_epilines",
    "src_warped_pixels",
    "gt_src_camera",
    "gt_src_image",
    "src_map",
    "SRC_MAPS",
    "EVAL_CAMERA",
    "EVAL_IMAGE",
    "EVAL_RGB",
    "EVAL_DEPTH",
    "EVAL_GT_DEPTH",
    "EVAL_ERROR",
    "EVAL_EPI_WEIGHT",
    "EVAL_MOTION",
    "EVAL_FLOW_RESIDUAL",
    "EVAL_AUTO_MASK",
    "EVAL_POINTS_PRED",
    "EVAL_POINTS_GT",
    "EVAL_TRAJ_PRED",
    "EVAL_TRAJ_GT",
    "EVAL_SUMMARY",
    "EVAL_FRAME_NAME",
    "eval_metric_path",
    "training_blueprint",
    "evaluation_blueprint",
]

APP_ID = "sfmwb"

# Timelines
STEP = "step"
WALL = "wall"
FRAME = "frame"

# --------------------------------------------------------------------------------------------
# Training: 3D tree
# --------------------------------------------------------------------------------------------
WORLD = "world"
TARGET = "world/target"  # Transform3D: identity (the world is the target camera's frame)
TARGET_IMAGE = "world/target/image"  # Pinhole
TARGET_RGB = "world/target/image/rgb"  # EncodedImage (JPEG)
TARGET_DEPTH = "world/target/image/depth"  # EncodedDepthImage (PNG uint16), predicted depth
TARGET_GT_DEPTH = "world/target/image/gt_depth"  # EncodedDepthImage (PNG uint16), metres
TARGET_GT_MOTION = "world/target/image/gt_motion"  # SegmentationImage, moving-object ids
TARGET_GRID = "world/target/image/epipolar_grid"  # Points2D: the target pixels of the lines
TARGET_POINTS = "world/target_points"  # Points3D, predicted depth, coloured by the image
INV_DEPTH = "maps/target/inv_depth"  # EncodedImage (JPEG, colour-mapped), predicted disparity
TRAJ_PRED = "world/trajectory/pred"  # LineStrips3D, camera centres in temporal order
TRAJ_GT = "world/trajectory/gt"


def src_camera(i: int) -> str:
    """Source camera i (temporal order) at its PREDICTED pose: Transform3D T_world_src."""
    return f"world/src{i}"


def src_image(i: int) -> str:
    return f"{src_camera(i)}/image"  # Pinhole


def src_rgb(i: int) -> str:
    return f"{src_image(i)}/rgb"  # EncodedImage (JPEG)


def src_epilines(i: int) -> str:
    """LineStrips2D: the epipolar lines (five-point E) of the grid's target pixels."""
    return f"{src_image(i)}/epipolar_lines"


def src_warped_pixels(i: int) -> str:
    """Points2D: where the warp put each grid pixel (objective.maps['src_pixels'])."""
    return f"{src_image(i)}/warped_pixels"


def gt_src_camera(i: int) -> str:
    """Source camera i at its GROUND-TRUTH pose (from poses.txt)."""
    return f"world/gt/src{i}"


def gt_src_image(i: int) -> str:
    return f"{gt_src_camera(i)}/image"  # Pinhole (no images)


# Per-source maps on the target's pixel grid.
SRC_MAPS = (
    "warped",
    "photometric_error",
    "epipolar_residual",
    "epipolar_weight",
    "ours_weight",
    "valid",
    "explainability",
    "flow_residual",
)


def src_map(i: int, name: str) -> str:
    """maps/src<i>/<name> for name in SRC_MAPS: warped (JPEG RGB), photometric_error,
    epipolar_residual (of the network's warp under the five-point E, every variant), epipolar_weight
    (the weight applied: only variants that weight by the residual), ours_weight (the weight
    ``ours`` would apply to that residual, every variant) and explainability (JPEG,
    colour-mapped), valid (PNG, 0/255), flow_residual (float32 DepthImage, Sampson px of the DIS flow
    to the five-point line: the batch's ``flow_residual``, where the variant loads the flow cache)."""
    if name not in SRC_MAPS:
        raise ValueError(f"unknown source map {name!r}; known: {SRC_MAPS}")
    return f"maps/src{i}/{name}"


# --------------------------------------------------------------------------------------------
# Training: scalars
# --------------------------------------------------------------------------------------------
LOSS_TOTAL = "train/loss/total"
LR = "train/optim/lr"
GRAD_NORM = "train/optim/grad_norm"
STEP_TIME = "train/speed/step_time_s"
SAMPLES_PER_S = "train/speed/samples_per_s"
VAL_LOSS = "train/val/loss"
# BarChart at image steps, over the valid pixels of pairs with a five-point E (both sources):
HIST_WEIGHT = "train/histograms/epipolar_weight"  # abscissa: the weight applied
HIST_RESIDUAL = "train/histograms/epipolar_residual_log10"  # abscissa: log10 of the residual
RUN_INFO = "run_info"  # TextDocument (static): the run's configuration
# At image steps (workbench.diagnostics): the moving-object score of the sample (the weight ``ours``
# would apply, averaged over the valid sources; NaN where none) as a float32 DepthImage, its AUC
# against the GT motion mask per score name, and where E came from.
MOVING_SCORE = "maps/moving_score"
E_SOURCE = "train/diagnostics/e_source"  # TextDocument
# monodepth2's auto-mask of the step's warp (workbench.diagnostics, min over the sources): PNG,
# 255 where the unwarped source matches the target at least as well as the warp (masked out).
AUTO_MASK = "maps/target/auto_mask"


def moving_auc_path(score: str) -> str:
    """``epipolar_weight`` -> ``train/moving/auc_epipolar_weight`` (workbench.diagnostics.MOVING_SCORES)."""
    return "train/moving/auc_" + _SAFE.sub("_", score)


_SAFE = re.compile(r"[^A-Za-z0-9_/]")


def term_path(key: str) -> str:
    """Entity path of one entry of ``ObjectiveOutput.terms``.

    ``photometric/0`` -> ``train/loss/photometric/0``; ``epipolar_weight_mean`` ->
    ``train/epipolar/weight_mean`` (the epipolar statistics are not losses).
    """
    key = _SAFE.sub("_", key.strip("/"))
    if key.startswith("epipolar_"):
        return f"train/epipolar/{key[len('epipolar_') :]}"
    return f"train/loss/{key}"


# --------------------------------------------------------------------------------------------
# Evaluation (a recording of its own, `frame` timeline)
# --------------------------------------------------------------------------------------------
EVAL_CAMERA = "world/camera"  # Transform3D: T_world_cam of the frame (aligned prediction, or GT)
EVAL_IMAGE = "world/camera/image"  # Pinhole
EVAL_RGB = "world/camera/image/rgb"  # EncodedImage (JPEG)
EVAL_DEPTH = "world/camera/image/depth"  # EncodedDepthImage (PNG), predicted (scaled) depth
EVAL_GT_DEPTH = "world/camera/image/gt_depth"  # EncodedDepthImage (PNG), metres
EVAL_ERROR = "maps/abs_rel_error"  # EncodedImage (JPEG, colour-mapped) |d - d*| / d*
EVAL_EPI_WEIGHT = "maps/epipolar_weight"  # EncodedImage (JPEG, colour-mapped)
EVAL_MOTION = "maps/epipolar_weight/motion"  # SegmentationImage over the weight
# the flow-epipolar residual (Sampson px, mean over the sources with an E; float32 DepthImage,
# NaN where none) and the auto-mask (PNG, 255 = masked out) of workbench.diagnostics.evidence
EVAL_FLOW_RESIDUAL = "maps/flow_residual"
EVAL_AUTO_MASK = "maps/auto_mask"
EVAL_POINTS_PRED = "world/points/pred"  # Points3D in world, predicted depth
EVAL_POINTS_GT = "world/points/gt"  # Points3D in world, GT depth
EVAL_TRAJ_PRED = "world/trajectory/pred"  # LineStrips3D (static), aligned to GT
EVAL_TRAJ_GT = "world/trajectory/gt"
EVAL_SUMMARY = "eval/summary"  # TextDocument (markdown)
EVAL_FRAME_NAME = "eval/frame_name"  # TextLog: which scene / frame this is


def eval_metric_path(name: str) -> str:
    """``abs_rel`` -> ``eval/metrics/abs_rel``."""
    return "eval/metrics/" + _SAFE.sub("_", name.strip("/"))


# --------------------------------------------------------------------------------------------
# Blueprints
# --------------------------------------------------------------------------------------------


def training_blueprint(num_sources: int = 2) -> rrb.Blueprint:
    """The default layout of a training recording.

    Left: the 3D scene (target point cloud, cameras at predicted and GT poses, trajectories).
    Middle, top: the target with its grid of pixels and each source with their epipolar lines
    and warped positions; then predicted depth, inverse depth, GT depth and motion; then one tab
    per source with its warped image, photometric error, epipolar weight, validity and
    explainability. Right: loss curves, epipolar statistics, optimiser, speed, validation.
    The time panel starts on the ``step`` timeline.
    """
    import rerun.blueprint as rrb

    def view2d(origin: str, name: str) -> rrb.Spatial2DView:
        return rrb.Spatial2DView(origin=origin, name=name, contents=["$origin"])

    def image_view(origin: str, name: str, *children: str) -> rrb.Spatial2DView:
        return rrb.Spatial2DView(origin=origin, name=name, contents=[f"$origin/{c}" for c in children])

    epipolar_row = rrb.Horizontal(
        image_view(TARGET_IMAGE, "target + pixel grid", "rgb", "epipolar_grid"),
        *[
            image_view(
                src_image(i),
                f"source {i}: epipolar lines, warped pixels",
                "rgb",
                "epipolar_lines",
                "warped_pixels",
            )
            for i in range(num_sources)
        ],
    )
    depth_row = rrb.Horizontal(
        image_view(TARGET_IMAGE, "depth (pred)", "depth"),
        view2d(INV_DEPTH, "inverse depth (pred)"),
        image_view(TARGET_IMAGE, "depth (GT)", "gt_depth"),
        image_view(TARGET_IMAGE, "motion (GT)", "gt_motion"),
        view2d(MOVING_SCORE, "moving score (ours' weight)"),
        view2d(AUTO_MASK, "auto-mask (white: masked out)"),
    )
    source_tabs = rrb.Tabs(
        *[
            rrb.Grid(
                view2d(src_map(i, "warped"), f"warped source {i}"),
                view2d(src_map(i, "photometric_error"), f"photometric error {i}"),
                view2d(src_map(i, "epipolar_residual"), f"epipolar residual {i}"),
                view2d(src_map(i, "epipolar_weight"), f"epipolar weight {i} (applied)"),
                view2d(src_map(i, "ours_weight"), f"weight ours would apply {i}"),
                view2d(src_map(i, "valid"), f"valid {i}"),
                view2d(src_map(i, "explainability"), f"explainability {i}"),
                view2d(src_map(i, "flow_residual"), f"flow-epipolar residual {i} (px)"),
                grid_columns=3,
                name=f"source {i} maps",
            )
            for i in range(num_sources)
        ],
        name="per-source maps",
    )
    scene = rrb.Spatial3DView(
        origin=WORLD,
        name="scene (target camera frame)",
        contents=[
            "+ $origin/**",
            # depth images under a Pinhole would be drawn a second time as point clouds
            f"- /{TARGET_DEPTH}",
            f"- /{TARGET_GT_DEPTH}",
            f"- /{TARGET_GT_MOTION}",
            f"- /{TARGET_GRID}",
            # the 2D overlays of the source views belong to the 2D views
            *[f"- /{src_epilines(i)}" for i in range(num_sources)],
            *[f"- /{src_warped_pixels(i)}" for i in range(num_sources)],
        ],
    )
    plots = rrb.Vertical(
        rrb.TimeSeriesView(origin="train/loss", name="losses"),
        rrb.TimeSeriesView(origin="train/epipolar", name="epipolar weight"),
        rrb.Horizontal(
            rrb.BarChartView(origin=HIST_WEIGHT, name="weight histogram"),
            rrb.BarChartView(origin=HIST_RESIDUAL, name="log10 residual histogram"),
        ),
        rrb.TimeSeriesView(origin="train/optim", name="optimiser"),
        rrb.TimeSeriesView(origin="train/speed", name="speed"),
        rrb.TimeSeriesView(origin="train/val", name="validation"),
    )
    middle = rrb.Vertical(epipolar_row, depth_row, source_tabs, row_shares=[1, 1, 2])
    return rrb.Blueprint(
        rrb.Horizontal(scene, middle, plots, column_shares=[2, 5, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=STEP),
    )


def evaluation_blueprint() -> rrb.Blueprint:
    """The default layout of an evaluation recording (frame timeline)."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin=WORLD,
                name="point clouds and trajectories",
                contents=["+ $origin/**", f"- /{EVAL_DEPTH}", f"- /{EVAL_GT_DEPTH}"],
            ),
            rrb.Vertical(
                rrb.Horizontal(
                    rrb.Spatial2DView(origin=EVAL_IMAGE, name="image", contents=["$origin/rgb"]),
                    rrb.Spatial2DView(origin=EVAL_IMAGE, name="depth (pred)", contents=["$origin/depth"]),
                    rrb.Spatial2DView(origin=EVAL_IMAGE, name="depth (GT)", contents=["$origin/gt_depth"]),
                ),
                rrb.Horizontal(
                    rrb.Spatial2DView(origin=EVAL_ERROR, name="abs rel error", contents=["$origin"]),
                    rrb.Spatial2DView(
                        origin=EVAL_EPI_WEIGHT, name="epipolar weight vs motion", contents=["$origin/**"]
                    ),
                    rrb.Spatial2DView(
                        origin=EVAL_FLOW_RESIDUAL, name="flow-epipolar residual (px)", contents=["$origin"]
                    ),
                    rrb.Spatial2DView(
                        origin=EVAL_AUTO_MASK, name="auto-mask (white: masked out)", contents=["$origin"]
                    ),
                ),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="eval/metrics", name="per-frame metrics"),
                rrb.TextDocumentView(origin=EVAL_SUMMARY, name="summary"),
            ),
            column_shares=[2, 4, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=FRAME),
    )
