"""EvaluationRecorder: records an evaluation run to Rerun on the ``frame`` timeline.

Per frame: the image, predicted and GT depth, the absolute relative error map, the per-frame
metrics as scalars, the epipolar weight with the GT motion mask over it, and in 3D the predicted
and GT point clouds at the frame's pose. Once: the chained trajectories (aligned) against GT,
and the summary table as markdown text. Entity paths: :mod:`workbench.recording.paths`.

Usage (``sfmwb eval ... --record recordings/EVAL.rrd``)::

    recorder = EvaluationRecorder.open("recordings/eval.rrd", run_name="eval kitti")
    for frame, ... in enumerate(frames):
        recorder.log_frame(frame, image=img, K=K, pred_depth=pred, gt_depth=gt,
                           metrics={"abs_rel": 0.12, ...}, T_world_cam=T, T_world_cam_gt=T_gt)
    recorder.log_trajectories(pred_xyz_aligned, gt_xyz)
    recorder.log_summary(markdown_table)
    recorder.close()

All arrays may be numpy arrays or torch tensors. Images: (H, W, 3) uint8 RGB, or (3, H, W)
float in [-1, 1] (the networks' scale). Depths: (H, W) float metres, 0 = none; ``pred_depth``
should be the prediction as evaluated (median-scaled, capped), so it compares with GT.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.geometry_np import backproject_pixels, transform_points
from workbench.recording import paths
from workbench.recording.colormaps import (
    colorize,
    encode_auto_mask_png,
    encode_depth_png,
    encode_jpeg,
    rgb_uint8,
    to_numpy,
)

if TYPE_CHECKING:  # pragma: no cover
    import rerun as rr

__all__ = ["EvaluationRecorder", "abs_rel_error_map"]


def abs_rel_error_map(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``|pred - gt| / gt`` where gt > 0, NaN elsewhere. pred, gt: (H, W) -> (H, W) float32."""
    pred = np.asarray(pred, np.float32)
    gt = np.asarray(gt, np.float32)
    if pred.shape != gt.shape:
        raise ValueError(f"pred {pred.shape} and gt {gt.shape} differ; resize the prediction first")
    out = np.full(gt.shape, np.nan, np.float32)
    ok = gt > 0
    out[ok] = np.abs(pred[ok] - gt[ok]) / gt[ok]
    return out


def sample_readings(depth: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """The pixels (v (N,), u (N,)) of depth (H, W) with a reading (finite, > 0): all of them, or
    `max_points` drawn uniformly (fixed seed: the same frame gives the same points), in raster
    order. Readings, not a pixel grid: a grid keeps one LiDAR scan line in `stride` (KITTI's
    Velodyne projects to one-pixel lines) and would draw a few hundred of its 16k points; and
    drawn, not every k-th in raster order, which stripes a dense map."""
    d = np.asarray(depth)
    vs, us = np.nonzero(np.isfinite(d) & (d > 0))
    if len(vs) > max_points:
        keep = np.sort(np.random.default_rng(0).choice(len(vs), max(max_points, 1), replace=False))
        vs, us = vs[keep], us[keep]
    return vs, us


def _depth2d(x) -> np.ndarray:
    a = to_numpy(x).astype(np.float32)
    while a.ndim > 2 and a.shape[0] == 1:
        a = a[0]
    if a.ndim != 2:
        raise ValueError(f"depth: expected (H, W), got {a.shape}")
    return a


class EvaluationRecorder:
    """Records evaluation frames to `rec` (never the global recording).

    max_points: at most this many points per point cloud (regular subsampling);
    owns_stream: flush and disconnect in :meth:`close` (set by :meth:`open`).

    A file recording is written beside its path (``.NAME.PID.XXXXXXXX.tmp``) and renamed into
    place by ``close(complete=True)`` only: a failed or killed evaluation leaves the recording
    that was there before untouched (a killed one's temporary is removed by the next open).
    """

    _final: Path | None = None
    _partial: Path | None = None

    def __init__(
        self, rec: rr.RecordingStream, *, max_points: int = 8000, jpeg_quality: int = 85, owns_stream=False
    ):
        import rerun as rr

        self._rr = rr
        self.rec = rec
        self.max_points = max_points
        self.jpeg_quality = jpeg_quality
        self._owns_stream = owns_stream
        rec.log(paths.WORLD, rr.ViewCoordinates.RDF, static=True)
        self.frames: list[int] = []

    @classmethod
    def open(cls, target: str | os.PathLike, run_name: str = "eval", **kwargs: Any) -> EvaluationRecorder:
        """Open a recording at `target` (``.rrd`` path, or ``grpc://HOST:PORT`` for a live viewer)
        with the evaluation blueprint stored in it. Raises WorkbenchError naming the path when it
        cannot be written: call it before the evaluation starts."""
        import tempfile

        from workbench.atomic import process_umask, remove_stale_temporaries, write_error
        from workbench.recording.stream import check_writable, is_live_target, open_stream

        if is_live_target(target):
            return cls(
                open_stream(target, run_name, paths.evaluation_blueprint()), owns_stream=True, **kwargs
            )
        final = check_writable(target)
        remove_stale_temporaries(final.parent, {final.name})  # what a killed evaluation left
        try:
            fd, partial = tempfile.mkstemp(
                prefix=f".{final.name}.{os.getpid()}.", suffix=".tmp", dir=final.parent
            )
            os.close(fd)
            os.chmod(partial, 0o666 & ~process_umask())  # an ordinary file's mode, not mkstemp's 0600
        except OSError as e:
            raise write_error(final, e) from None
        try:
            rec = open_stream(partial, run_name, paths.evaluation_blueprint(), checked=True)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
        recorder = cls(rec, owns_stream=True, **kwargs)
        recorder._final, recorder._partial = final, Path(partial)
        return recorder

    def log_frame(
        self,
        frame: int,
        image,
        K,
        pred_depth,
        gt_depth=None,
        metrics: dict[str, float] | None = None,
        epipolar_weight=None,
        motion_mask=None,
        flow_residual=None,
        auto_mask_margin=None,
        T_world_cam=None,
        T_world_cam_gt=None,
        name: str | None = None,
    ) -> None:
        """Log one evaluated frame on the ``frame`` timeline.

        image: (H, W, 3) uint8 or (3, H, W) float in [-1, 1]; K: (3, 3) at the image's size;
        pred_depth, gt_depth: (H, W) metres (0 = none); metrics: name -> value (NaN skipped);
        epipolar_weight: (H, W) >= 1, motion_mask: (H, W) int ids (0 static);
        flow_residual: (H, W) Sampson px of the DIS flow (NaN where none), logged as float32;
        auto_mask_margin: (H, W) ``Diagnostics.evidence``'s "auto_mask" (NaN where none), logged
        as a 0/255 PNG, 255 where >= 0 (masked out);
        T_world_cam: (4, 4) camera-to-world pose the 3D is drawn at (e.g. the aligned chained
        prediction; identity if None); T_world_cam_gt: (4, 4) GT pose for the GT point cloud
        (defaults to T_world_cam); name: e.g. "scene 000123", logged as text.
        """
        rr = self._rr
        rec = self.rec
        q = self.jpeg_quality
        rec.set_time(paths.FRAME, sequence=int(frame))
        rgb = rgb_uint8(image)
        H, W = rgb.shape[:2]
        Kn = to_numpy(K).astype(np.float64).reshape(3, 3)
        pred = _depth2d(pred_depth)
        if pred.shape != (H, W):
            raise ValueError(f"pred_depth {pred.shape} differs from the image {(H, W)}")
        T = np.eye(4) if T_world_cam is None else to_numpy(T_world_cam).astype(np.float64)
        T_gt = T if T_world_cam_gt is None else to_numpy(T_world_cam_gt).astype(np.float64)

        rec.log(paths.EVAL_CAMERA, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        rec.log(
            paths.EVAL_IMAGE,
            rr.Pinhole(image_from_camera=Kn, resolution=[W, H], camera_xyz=rr.ViewCoordinates.RDF),
        )
        rec.log(paths.EVAL_RGB, rr.EncodedImage(contents=encode_jpeg(rgb, q), media_type="image/jpeg"))
        png, meter = encode_depth_png(pred)
        rec.log(
            paths.EVAL_DEPTH,
            rr.EncodedDepthImage(blob=png, media_type="image/png", meter=meter, colormap="turbo"),
        )
        self._points(paths.EVAL_POINTS_PRED, pred, Kn, T, rgb)
        if gt_depth is not None:
            gt = _depth2d(gt_depth)
            png, meter = encode_depth_png(gt)
            rec.log(
                paths.EVAL_GT_DEPTH,
                rr.EncodedDepthImage(blob=png, media_type="image/png", meter=meter, colormap="turbo"),
            )
            if gt.shape == pred.shape:
                err = abs_rel_error_map(pred, gt)
                rgb_err = colorize(err, vmin=0.0, vmax=0.5, cmap="inferno", invalid=~np.isfinite(err))
                rec.log(
                    paths.EVAL_ERROR,
                    rr.EncodedImage(contents=encode_jpeg(rgb_err, q), media_type="image/jpeg"),
                )
            self._points(paths.EVAL_POINTS_GT, gt, Kn, T_gt, None)
        if epipolar_weight is not None:
            w = colorize(_depth2d(epipolar_weight), vmin=1.0, cmap="inferno")
            rec.log(
                paths.EVAL_EPI_WEIGHT, rr.EncodedImage(contents=encode_jpeg(w, q), media_type="image/jpeg")
            )
        if motion_mask is not None:
            m = np.ascontiguousarray(to_numpy(motion_mask).reshape(H, W).astype(np.uint16))
            rec.log(paths.EVAL_MOTION, rr.SegmentationImage(m, opacity=0.5, draw_order=10.0))
        if flow_residual is not None:
            r = _depth2d(flow_residual).astype(np.float32)
            rec.log(paths.EVAL_FLOW_RESIDUAL, rr.DepthImage(r, meter=1.0, colormap="inferno"))
        if auto_mask_margin is not None:
            png = encode_auto_mask_png(_depth2d(auto_mask_margin))
            rec.log(paths.EVAL_AUTO_MASK, rr.EncodedImage(contents=png, media_type="image/png"))
        for key, value in (metrics or {}).items():
            v = float(value)
            if math.isfinite(v):
                rec.log(paths.eval_metric_path(key), rr.Scalars(v))
        if name:
            rec.log(paths.EVAL_FRAME_NAME, rr.TextLog(str(name)))
        self.frames.append(int(frame))

    def _points(self, entity: str, depth: np.ndarray, K: np.ndarray, T: np.ndarray, rgb) -> None:
        rr = self._rr
        vs, us = sample_readings(depth, self.max_points)
        cam = backproject_pixels(us, vs, depth[vs, us], K)  # (N, 3)
        world = transform_points(T, cam).astype(np.float32)  # (N, 3)
        colors = rgb[vs, us] if rgb is not None else np.array([[80, 220, 80]], np.uint8)
        self.rec.log(entity, rr.Points3D(world, colors=colors, radii=rr.Radius.ui_points(1.5)))

    def log_trajectories(self, pred_xyz, gt_xyz=None) -> None:
        """The chained camera centres, static: pred_xyz (N, 3) already aligned to GT (the
        evaluation's alignment), gt_xyz (N, 3) or None."""
        rr = self._rr
        p = to_numpy(pred_xyz).astype(np.float32).reshape(-1, 3)
        self.rec.log(paths.EVAL_TRAJ_PRED, rr.LineStrips3D([p], colors=[[255, 140, 0]]), static=True)
        if gt_xyz is not None:
            g = to_numpy(gt_xyz).astype(np.float32).reshape(-1, 3)
            self.rec.log(paths.EVAL_TRAJ_GT, rr.LineStrips3D([g], colors=[[80, 220, 80]]), static=True)

    def log_summary(self, table: str | dict[str, Any]) -> None:
        """The summary table, static markdown. A dict {metric: value} becomes a two-row table."""
        if isinstance(table, dict):
            keys = list(table)
            vals = [f"{table[k]:.4f}" if isinstance(table[k], float) else str(table[k]) for k in keys]
            table = (
                "| " + " | ".join(keys) + " |\n|" + "---|" * len(keys) + "\n| " + " | ".join(vals) + " |\n"
            )
        self.rec.log(
            paths.EVAL_SUMMARY, self._rr.TextDocument(table, media_type="text/markdown"), static=True
        )

    def close(self, complete: bool = True) -> None:
        """Flush and end the stream; a file recording is renamed into place if `complete`, else
        removed (the evaluation failed: the file at the path stays as it was)."""
        self.rec.flush()
        if self._owns_stream:
            self.rec.disconnect()  # closes the file sink: the footer is written
        if self._partial is not None:
            partial, self._partial = self._partial, None
            if complete:
                os.replace(partial, self._final)
            else:
                partial.unlink(missing_ok=True)
