"""TrainingRecorder: a trainer observer that records every step to Rerun.

Every step (``step`` timeline, plus ``wall``: seconds since ``on_start``): the total loss, each
term of ``ObjectiveOutput.terms`` (per scale), the epipolar weight statistics, learning rate,
gradient norm, step time and samples/s. Every ``log_images_every`` steps, for sample
``config.sample`` of the batch: the target and source views, each warped source, photometric
error maps, epipolar weight heatmaps, validity and explainability masks, predicted inverse depth
and depth, GT depth and motion where the batch has them, the epipolar lines of a grid of target
pixels in each source view under the five-point E with the warped position of each of those
pixels on its line, and in 3D the target point cloud, the cameras at predicted and GT poses and
the snippet trajectory. Entity paths: :mod:`workbench.recording.paths`.

Nothing is recomputed: the maps come from ``ObjectiveOutput.maps`` through
``workbench.diagnostics.from_objective`` (the maps ``sfmwb eval`` and the app show: the residual
of every variant's warp under the five-point E, the weight the variant applies where it weights
by it, the weight ``ours`` would apply, the moving-object score and its AUC against the GT
motion mask) and the poses from ``ModelOutputs``. The recorder runs in the trainer's main
process (it refuses to run inside a DataLoader worker, where rows would be silently lost).

3D scale: the world is the target camera's frame. Where the batch has GT poses, the predicted
scene (depth, point cloud and predicted camera translations, which share one unknown scale) is
multiplied by the least-squares factor that fits the predicted source translations to the GT
ones, so predicted and GT cameras can be compared; without GT poses it is shown as predicted.
The 2D depth image is the network's own depth, 1 / disparity, unscaled.

Usage::

    recorder = TrainingRecorder.open("recordings/run.rrd", run_name="run", log_images_every=100)
    trainer.add_observer(recorder)  # on_start / on_step / on_validation / on_end

``open`` checks the path is writable before anything else happens and stores the default
blueprint in the file; ``grpc://HOST:PORT`` (or ``rerun+http://HOST:PORT/proxy``) streams to a
live viewer instead (start one with ``rerun``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.geometry_np import backproject_pixels, invert_pose
from workbench.recording import paths
from workbench.recording.colormaps import (
    colorize,
    encode_auto_mask_png,
    encode_depth_png,
    encode_jpeg,
    encode_png,
    rgb_uint8,
    to_numpy,
)
from workbench.recording.training_geometry import (
    epipolar_line_segments,
    fit_scale,
    grid_colors,
    grid_pixels,
    target_index_in_snippet,
)

if TYPE_CHECKING:  # pragma: no cover
    import rerun as rr

__all__ = [
    "DEFAULT_LOG_IMAGES_EVERY",
    "TrainingRecorderConfig",
    "TrainingRecorder",
    "RecordingObserver",
    "grid_pixels",
    "epipolar_line_segments",
    "target_index_in_snippet",
]

DEFAULT_LOG_IMAGES_EVERY = 100  # about 0.3 MB per image step: 1000 image steps per 100k steps


@dataclass(frozen=True)
class TrainingRecorderConfig:
    """What a TrainingRecorder logs and how often."""

    log_images_every: int = DEFAULT_LOG_IMAGES_EVERY
    """Log images, maps and 3D every N steps (scalars are logged every step); 0 = never."""
    sample: int = 0
    """Which sample of the batch the images show."""
    grid: tuple[int, int] = (4, 5)
    """Rows x columns of the target pixels whose epipolar lines are drawn (4 x 5 = 20)."""
    max_points: int = 2500
    """At most this many points in the target point cloud (a regular subsampling; 16 B each)."""
    jpeg_quality: int = 85
    """JPEG quality of the RGB images (target, sources, warped sources)."""
    map_jpeg_quality: int = 75
    """JPEG quality of the colour-mapped maps (errors, weights, inverse depth, explainability)."""

    def __post_init__(self):
        if self.log_images_every < 0:
            raise ValueError(f"log_images_every must be >= 0, got {self.log_images_every}")
        if self.grid[0] < 1 or self.grid[1] < 1:
            raise ValueError(f"grid must be at least 1 x 1, got {self.grid}")


def _as_dict(run_info: Any) -> Any:
    if run_info is None:
        return None
    if dataclasses.is_dataclass(run_info) and not isinstance(run_info, type):
        return dataclasses.asdict(run_info)
    if isinstance(run_info, Mapping):
        return dict(run_info)
    if hasattr(run_info, "to_dict"):
        return run_info.to_dict()
    if hasattr(run_info, "__dict__"):
        return dict(vars(run_info))
    return str(run_info)


# --------------------------------------------------------------------------------------------
# The recorder
# --------------------------------------------------------------------------------------------


class TrainingRecorder:
    """A TrainObserver (``workbench.training.observers``) that records to a RecordingStream.

    rec: the stream to log to (never the global recording); config: cadence and sizes;
    owns_stream: flush and disconnect the stream in ``on_end`` (set by :meth:`open`).
    """

    def __init__(
        self, rec: rr.RecordingStream, config: TrainingRecorderConfig | None = None, *, owns_stream=False
    ):
        import rerun as rr  # a recorder exists only when recording was asked for

        self._rr = rr
        self.rec = rec
        self.config = config or TrainingRecorderConfig()
        self._owns_stream = owns_stream
        self._t0: float | None = None
        self._static_done = False
        self._weighting: str | None = None  # the variant's, from on_start's run info
        self.image_steps: list[int] = []  # the steps at which images were logged

    # -- construction --------------------------------------------------------------------------

    @classmethod
    def open(
        cls,
        target: str | os.PathLike,
        run_name: str = "train",
        log_images_every: int = DEFAULT_LOG_IMAGES_EVERY,
        num_sources: int = 2,
        **config: Any,
    ) -> TrainingRecorder:
        """Open a recording at `target` (a ``.rrd`` path, or ``grpc://HOST:PORT`` for a live
        viewer), store the default training blueprint in it, and return a recorder that owns it.

        Raises WorkbenchError naming the path when it cannot be written (call this before
        training starts). num_sources: S, for the blueprint's per-source rows.
        """
        from workbench.recording.stream import open_stream

        cfg = TrainingRecorderConfig(log_images_every=log_images_every, **config)
        rec = open_stream(target, run_name, paths.training_blueprint(num_sources))
        return cls(rec, cfg, owns_stream=True)

    # -- TrainObserver protocol ---------------------------------------------------------------

    def on_start(self, run_info: Any = None) -> None:
        from workbench.training.observers import run_config

        rr = self._rr
        self._t0 = time.perf_counter()
        self.rec.log(paths.WORLD, rr.ViewCoordinates.RDF, static=True)
        self.rec.log(paths.TARGET, rr.Transform3D(translation=[0.0, 0.0, 0.0]), static=True)
        info = _as_dict(run_info)
        cfg = run_config(run_info)  # the run's typed config: its objective's weighting
        self._weighting = cfg.objective_config.weighting if cfg is not None else None
        if info is not None:
            text = json.dumps(info, indent=2, default=str, sort_keys=True)
            self.rec.log(
                paths.RUN_INFO,
                rr.TextDocument(f"```json\n{text}\n```", media_type="text/markdown"),
                static=True,
            )
        self._static_done = True

    def on_step(self, info: Any, batch: Mapping[str, Any], model_out: Any, objective: Any) -> None:
        _refuse_in_worker()
        if not self._static_done:
            self.on_start(None)
        step = int(info.step)
        self._set_time(step)
        self._log_scalars(info, objective)
        n = self.config.log_images_every
        # the first step too, to see the start; never a skipped (non-finite) step: its maps and
        # poses may hold NaN
        skipped = bool(getattr(info, "skipped", False))
        if n and not skipped and (step % n == 0 or not self.image_steps):
            self.log_images(step, batch, model_out, objective)

    @staticmethod
    def _log_histograms(rec, rr, maps: dict, E_valid, b: int) -> None:
        """Histograms of the applied weight and of log10 residual over the valid pixels of the
        sources with a five-point E (item b of the batch); cleared where there is none."""
        if "epipolar_residual" not in maps or "valid" not in maps:
            return
        valid = to_numpy(maps["valid"][b]).astype(bool)  # (S, 1, H, W)
        if E_valid is not None:
            valid &= to_numpy(E_valid[b]).astype(bool).reshape(-1, 1, 1, 1)
        if not valid.any():
            rec.log(paths.HIST_WEIGHT, rr.Clear(recursive=False))
            rec.log(paths.HIST_RESIDUAL, rr.Clear(recursive=False))
            return
        residual = to_numpy(maps["epipolar_residual"][b])[valid].astype(np.float64)
        log_r = np.log10(np.maximum(residual, 1e-12))
        for path, values in ((paths.HIST_RESIDUAL, log_r), (paths.HIST_WEIGHT, None)):
            if values is None:
                if "epipolar_weight" not in maps:
                    continue
                values = to_numpy(maps["epipolar_weight"][b])[valid].astype(np.float64)
            lo, hi = float(values.min()), float(values.max())
            if not (math.isfinite(lo) and math.isfinite(hi)):
                continue
            hi = hi if hi > lo else lo + 1e-6
            counts, edges = np.histogram(values, bins=40, range=(lo, hi))
            rec.log(
                path,
                rr.BarChart(
                    counts.astype(np.float64),
                    abscissa=0.5 * (edges[1:] + edges[:-1]),
                    widths=np.diff(edges).astype(np.float32),
                ),
            )

    def on_validation(self, step: int, val_loss: float) -> None:
        self._set_time(int(step))
        self.rec.log(paths.VAL_LOSS, self._rr.Scalars(float(val_loss)))

    def on_end(self) -> None:
        self.rec.flush()
        if self._owns_stream:
            self.rec.disconnect()  # closes the file sink: the footer is written

    # -- logging ------------------------------------------------------------------------------

    def _set_time(self, step: int) -> None:
        if self._t0 is None:
            self._t0 = time.perf_counter()
        self.rec.set_time(paths.STEP, sequence=step)
        self.rec.set_time(paths.WALL, duration=time.perf_counter() - self._t0)

    def _log_scalars(self, info: Any, objective: Any) -> None:
        rr = self._rr
        log = self.rec.log
        terms = getattr(objective, "terms", {}) or {}
        keys = list(terms)
        values = [objective.total] + [terms[k] for k in keys]
        nums = [_scalar(v) for v in values]
        if not math.isfinite(nums[0]) and getattr(info, "loss", None) is not None:
            nums[0] = float(info.loss)
        log(paths.LOSS_TOTAL, rr.Scalars(nums[0]))
        for k, v in zip(keys, nums[1:], strict=True):
            log(paths.term_path(k), rr.Scalars(v))
        for path, attr in (
            (paths.LR, "lr"),
            (paths.GRAD_NORM, "grad_norm"),
            (paths.STEP_TIME, "step_time"),
            (paths.SAMPLES_PER_S, "samples_per_s"),
        ):
            v = getattr(info, attr, None)
            if v is not None:
                log(path, rr.Scalars(_scalar(v)))

    def log_images(self, step: int, batch: Mapping[str, Any], model_out: Any, objective: Any) -> None:
        """Images, maps and 3D of sample ``config.sample`` at `step` (time already set by on_step)."""
        rr = self._rr
        rec = self.rec
        cfg = self.config
        q, qm = cfg.jpeg_quality, cfg.map_jpeg_quality
        b = min(cfg.sample, int(batch["tgt_img"].shape[0]) - 1)

        tgt = rgb_uint8(batch["tgt_img"][b])  # (H, W, 3)
        H, W = tgt.shape[:2]
        srcs = batch["src_imgs"][b]  # (S, 3, H, W)
        S = int(srcs.shape[0])
        K = to_numpy(batch["K"][b]).astype(np.float64)  # (3, 3)
        maps = getattr(objective, "maps", {}) or {}

        disp = to_numpy(model_out.disps[0][b, 0]).astype(np.float32)  # (H, W)
        depth = 1.0 / np.maximum(disp, 1e-6)

        T_src_tgt = getattr(model_out, "T_src_tgt", None)
        if T_src_tgt is None:
            from workbench.geometry import pose_vec_to_mat

            T_src_tgt = pose_vec_to_mat(model_out.pose_vec)
        T_src_tgt = to_numpy(T_src_tgt[b]).astype(np.float64)  # (S, 4, 4)
        T_world_src = invert_pose(T_src_tgt)  # the world is the target frame
        gt_T = batch.get("gt_T_src_tgt")
        T_world_src_gt = invert_pose(to_numpy(gt_T[b])) if gt_T is not None else None
        scale = 1.0
        if T_world_src_gt is not None:
            scale = fit_scale(T_world_src[:, :3, 3], T_world_src_gt[:, :3, 3])
        T_world_src_scaled = T_world_src.copy()
        T_world_src_scaled[:, :3, 3] *= scale

        # --- target camera and its images
        plane = float(np.clip(0.15 * np.median(depth) * scale, 1e-3, 1e3))
        plane = plane if math.isfinite(plane) else 1.0
        pinhole = rr.Pinhole(
            image_from_camera=K,
            resolution=[W, H],
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=plane,
        )
        rec.log(paths.TARGET_IMAGE, pinhole)
        rec.log(paths.TARGET_RGB, _jpeg(rr, tgt, q))
        png, meter = encode_depth_png(depth)
        rec.log(
            paths.TARGET_DEPTH,
            rr.EncodedDepthImage(blob=png, media_type="image/png", meter=meter, colormap="turbo"),
        )
        inv = colorize(disp, vmin=0.0, cmap="magma")
        rec.log(paths.INV_DEPTH, _jpeg(rr, inv, qm))
        if batch.get("gt_depth") is not None:
            gtd = to_numpy(batch["gt_depth"][b, 0]).astype(np.float32)
            if (gtd > 0).any():
                png, meter = encode_depth_png(gtd)
                rec.log(
                    paths.TARGET_GT_DEPTH,
                    rr.EncodedDepthImage(blob=png, media_type="image/png", meter=meter, colormap="turbo"),
                )
            else:  # a frame without a reading (no scan): shown empty, not as an all-zero depth map
                rec.log(paths.TARGET_GT_DEPTH, rr.Clear(recursive=False))
        if batch.get("gt_motion") is not None:
            mot = to_numpy(batch["gt_motion"][b, 0])
            rec.log(paths.TARGET_GT_MOTION, rr.SegmentationImage(np.ascontiguousarray(mot.astype(np.uint16))))

        # --- point cloud of the target, coloured by the image
        stride = max(1, int(math.ceil(math.sqrt(H * W / max(cfg.max_points, 1)))))
        vs, us = np.mgrid[0:H:stride, 0:W:stride]
        d = depth[vs, us] * scale
        ok = np.isfinite(d) & (d > 0)
        pts = backproject_pixels(us[ok], vs[ok], d[ok], K).astype(np.float32)  # (N, 3)
        rec.log(
            paths.TARGET_POINTS, rr.Points3D(pts, colors=tgt[vs[ok], us[ok]], radii=rr.Radius.ui_points(2.0))
        )

        # --- epipolar grid in the target
        grid = grid_pixels(H, W, *cfg.grid)  # (N, 2)
        colors = grid_colors(len(grid))
        rec.log(
            paths.TARGET_GRID,
            rr.Points2D(grid.astype(np.float32), colors=colors, radii=rr.Radius.ui_points(4.0)),
        )

        E_ts = batch.get("E_ts")
        E_valid = batch.get("E_valid")
        diag = self._diagnostics(batch, objective, b)
        src_pixels = diag.src_pixels if diag is not None else None
        for i in range(S):
            # the source camera at its predicted pose
            rec.log(
                paths.src_camera(i),
                rr.Transform3D(translation=T_world_src_scaled[i, :3, 3], mat3x3=T_world_src[i, :3, :3]),
            )
            rec.log(paths.src_image(i), pinhole)
            rec.log(paths.src_rgb(i), _jpeg(rr, rgb_uint8(srcs[i]), q))
            if T_world_src_gt is not None:
                rec.log(
                    paths.gt_src_camera(i),
                    rr.Transform3D(translation=T_world_src_gt[i, :3, 3], mat3x3=T_world_src_gt[i, :3, :3]),
                )
                rec.log(
                    paths.gt_src_image(i),
                    rr.Pinhole(
                        image_from_camera=K, resolution=[W, H], camera_xyz=rr.ViewCoordinates.RDF,
                        image_plane_distance=plane, color=[80, 220, 80],
                    ),
                )  # fmt: skip
            # epipolar lines (five-point E) and the warped grid pixels
            usable = E_ts is not None and (E_valid is None or bool(E_valid[b, i]))
            if usable:
                segs = epipolar_line_segments(to_numpy(E_ts[b, i]), K, grid, H, W)
                rec.log(
                    paths.src_epilines(i),
                    rr.LineStrips2D(segs, colors=colors, radii=rr.Radius.ui_points(1.0)),
                )
            else:
                rec.log(paths.src_epilines(i), rr.Clear(recursive=False))
            if src_pixels is not None:
                sp = to_numpy(src_pixels[b, i]).astype(np.float32)  # (2, H, W)
                warped_uv = sp[:, grid[:, 1], grid[:, 0]].T  # (N, 2)
                rec.log(
                    paths.src_warped_pixels(i),
                    rr.Points2D(warped_uv, colors=colors, radii=rr.Radius.ui_points(4.0)),
                )
            # maps on the target grid
            if diag is not None:
                self._log_source_maps(i, diag, b, batch.get("flow_residual"))
        if diag is not None:
            self._log_moving(diag, batch, b)
        self._log_histograms(rec, rr, maps, batch.get("E_valid"), b)

        # --- the snippet trajectory (camera centres in temporal order)
        k = target_index_in_snippet(S)
        centres = list(T_world_src_scaled[:k, :3, 3]) + [np.zeros(3)] + list(T_world_src_scaled[k:, :3, 3])
        rec.log(paths.TRAJ_PRED, rr.LineStrips3D([np.array(centres, np.float32)], colors=[[255, 140, 0]]))
        if T_world_src_gt is not None:
            c = list(T_world_src_gt[:k, :3, 3]) + [np.zeros(3)] + list(T_world_src_gt[k:, :3, 3])
            rec.log(paths.TRAJ_GT, rr.LineStrips3D([np.array(c, np.float32)], colors=[[80, 220, 80]]))
        self.image_steps.append(step)

    def _diagnostics(self, batch: Mapping[str, Any], objective: Any, b: int):
        """workbench.diagnostics.Diagnostics of the step's objective, or None where its maps are
        missing (a skipped step)."""
        from workbench.diagnostics import batch_e_source, from_objective

        maps = getattr(objective, "maps", {}) or {}
        if "epipolar_residual" not in maps or "E_valid" not in batch:
            return None
        weighting = self._weighting
        if weighting is None:  # no run info: what the maps show
            weighting = "explainability" if "explainability" in maps else "none"
        return from_objective(objective, batch, weighting, batch_e_source(batch, b))

    def _log_source_maps(self, i: int, diag: Any, b: int, flow_residual: Any = None) -> None:
        """Source i's maps of item b: warped, photometric error, residual, the applied weight
        (only where the variant weights by the residual), the weight ours would apply, valid,
        explainability, and the flow-epipolar residual where the batch has one
        (``flow_residual`` (B, S, 1, H, W), float32 px, NaN where invalid or without an E)."""
        rr, rec, cfg = self._rr, self.rec, self.config
        q, qm = cfg.jpeg_quality, cfg.map_jpeg_quality
        valid = to_numpy(diag.valid[b, i, 0]).astype(bool)
        img = encode_jpeg(rgb_uint8(diag.warped[b, i]), q)
        rec.log(paths.src_map(i, "warped"), rr.EncodedImage(contents=img, media_type="image/jpeg"))
        for name, value, cmap in (
            ("photometric_error", diag.photometric_error, "magma"),
            ("epipolar_residual", diag.residual, "inferno"),
        ):
            rec.log(
                paths.src_map(i, name),
                _jpeg(rr, colorize(value[b, i, 0], vmin=0.0, cmap=cmap, invalid=~valid), qm),
            )
        weights = [("ours_weight", diag.ours_weight)]
        if diag.weights_by_residual:  # other variants apply no such weight: nothing to show
            weights.append(("epipolar_weight", diag.applied_weight))
        for name, value in weights:
            w_map = to_numpy(value[b, i, 0])
            w = colorize(w_map, vmin=min(1.0, float(np.min(w_map))), cmap="inferno")
            rec.log(paths.src_map(i, name), _jpeg(rr, w, qm))
        png = encode_png(valid.astype(np.uint8) * 255)
        rec.log(paths.src_map(i, "valid"), rr.EncodedImage(contents=png, media_type="image/png"))
        if diag.explainability is not None:
            e = colorize(diag.explainability[b, i, 0], vmin=0.0, vmax=1.0, cmap="viridis")
            rec.log(paths.src_map(i, "explainability"), _jpeg(rr, e, qm))
        if flow_residual is not None:
            r = to_numpy(flow_residual[b, i, 0]).astype(np.float32)
            ok = valid & bool(to_numpy(diag.E_valid[b, i])) & np.isfinite(r)
            r = np.where(ok, r, np.float32(np.nan))
            rec.log(paths.src_map(i, "flow_residual"), rr.DepthImage(r, meter=1.0, colormap="inferno"))

    def _log_moving(self, diag: Any, batch: Mapping[str, Any], b: int) -> None:
        """The moving-object score of item b (float32, exact), its AUC per score where the batch
        has the GT motion mask, and the E source."""
        from workbench.diagnostics import frame_aucs

        rr, rec = self._rr, self.rec
        score, _ = diag.moving_scores(b)["epipolar_weight"]
        rec.log(paths.MOVING_SCORE, rr.DepthImage(score.astype(np.float32), meter=1.0, colormap="inferno"))
        rec.log(paths.E_SOURCE, rr.TextDocument(diag.e_source))
        if diag.auto_mask_margin is not None:
            png = encode_auto_mask_png(diag.auto_mask_margin[b, 0])
            rec.log(paths.AUTO_MASK, rr.EncodedImage(contents=png, media_type="image/png"))
        motion = batch.get("gt_motion")
        if motion is not None:
            sub = dataclasses.replace(diag, **{f: _item(getattr(diag, f), b) for f in _BATCHED})
            for name, auc in frame_aucs(sub, to_numpy(motion[b : b + 1, 0])).items():
                rec.log(paths.moving_auc_path(name), rr.Scalars(float(auc[0])))


_BATCHED = (
    "warped",
    "photometric_error",
    "valid",
    "src_pixels",
    "residual",
    "applied_weight",
    "ours_weight",
    "explainability",
    "E_valid",
    "auto_mask_margin",  # (B, 1, H, W): sliced with the rest, so item b is scored on its own map
)


def _item(x: Any, b: int) -> Any:
    return None if x is None else x[b : b + 1]


def _jpeg(rr, rgb: np.ndarray, quality: int):
    """(H, W, 3) uint8 -> an EncodedImage archetype holding its JPEG."""
    return rr.EncodedImage(contents=encode_jpeg(rgb, quality), media_type="image/jpeg")


def _scalar(v: Any) -> float:
    if hasattr(v, "detach"):
        return float(v.detach().float().item())
    return float(v)


def _refuse_in_worker() -> None:
    """Rows logged from a DataLoader worker (a forked process) are silently dropped: refuse."""
    try:
        from torch.utils.data import get_worker_info
    except ImportError:  # pragma: no cover
        return
    if get_worker_info() is not None:
        raise RuntimeError(
            "TrainingRecorder must not be used inside a DataLoader worker; log from the main process"
        )


class RecordingObserver:
    """The TrainObserver `sfmwb train --record` hands the trainer: it opens the recording when
    training starts (after the trainer has checked and locked the run folder, so a refused run
    touches no recording) and passes every event on. The trainer itself never imports Rerun."""

    def __init__(self, target: str, **open_kwargs: Any):
        self.target, self.open_kwargs = target, open_kwargs
        self.recorder: TrainingRecorder | None = None

    @classmethod
    def for_config(cls, cfg: Any) -> RecordingObserver:
        """The recording a TrainConfig asks for (cfg.record, its image cadence and sources),
        its target checked now (a viewer that answers, or a file that can be written: before
        the data and networks are set up, so that a bad target fails in seconds) and opened
        when training starts. Raises WorkbenchError naming the target."""
        from pathlib import Path

        from workbench.recording.stream import check_reachable, check_writable, is_live_target

        check_reachable(cfg.record) if is_live_target(cfg.record) else check_writable(cfg.record)
        return cls(
            cfg.record,
            run_name=Path(cfg.out).name or "train",
            log_images_every=cfg.log_images_every,
            num_sources=cfg.length - 1,
        )

    def on_start(self, run_info: Any = None) -> None:
        self.recorder = TrainingRecorder.open(self.target, **self.open_kwargs)
        self.recorder.on_start(run_info)

    def on_step(self, info: Any, batch: Mapping[str, Any], model_out: Any, objective: Any) -> None:
        if self.recorder is not None:
            self.recorder.on_step(info, batch, model_out, objective)

    def on_validation(self, step: int, val_loss: float) -> None:
        if self.recorder is not None:
            self.recorder.on_validation(step, val_loss)

    def on_end(self) -> None:
        if self.recorder is not None:
            self.recorder.on_end()
