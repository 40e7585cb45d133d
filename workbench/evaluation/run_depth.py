"""`sfmwb eval depth`: every image of a depth evaluation scored under each depth cap (the Eigen
protocol of :mod:`workbench.depth_metrics`), with the moving objects, point clouds, PLY files
and the recording where asked, into the report (DEVELOPERS.md, "Reports").

:func:`run_depth` takes the run's whole typed config (``workbench.evaluation.config.
EvalDepthConfig``): it reads the inputs once, runs ``run_moving`` on them where ``moving`` is
set, and scores them with :func:`depth_report`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from workbench import depth_metrics as D
from workbench.errors import WorkbenchError
from workbench.evaluation.config import EvalDepthConfig
from workbench.evaluation.items import DepthItem
from workbench.evaluation.predictions import Predictions

__all__ = ["run_depth", "depth_report"]


def run_depth(cfg: EvalDepthConfig) -> dict:
    """The report of the depth evaluation `cfg` (keys: DEVELOPERS.md, "Reports"; ``moving``
    where ``cfg.moving``, ``pointclouds`` where ``cfg.pointclouds``); the recording at
    ``cfg.record`` and the PLY files under ``cfg.ply`` where asked. The JSON report is the
    caller's to write (``report.write_report``). Raises WorkbenchError naming what is wrong
    before any work where the outputs or the inputs do not fit."""
    from workbench.evaluation.report import depth_summary
    from workbench.evaluation.run_inputs import check_outputs, depth_inputs, progress_printer, recording
    from workbench.evaluation.run_moving import run_moving

    check_outputs(cfg)
    inputs = depth_inputs(cfg)
    with recording(cfg, "eval depth") as recorder:
        moving_maps: dict = {}  # the evidence maps of the moving objects, for the recording
        moving = (
            run_moving(cfg, inputs, maps_out=moving_maps if recorder is not None else None)
            if cfg.moving
            else None
        )
        rep = depth_report(
            inputs.items,
            inputs.preds,
            caps=cfg.max_depth,
            crop=cfg.applied_crop,
            median_scaling=cfg.median_scaling,
            pointclouds=cfg.pointclouds,
            ply_dir=Path(cfg.ply) if cfg.ply else None,
            recorder=recorder,
            moving=moving,
            moving_maps=moving_maps,
            progress=progress_printer(cfg),
        )
        rep["split"] = inputs.split_name
        if cfg.kitti_raw:
            rep["protocol"]["gt_pixel_offset"] = cfg.gt_pixel_offset
            rep["protocol"]["gt_depth"] = cfg.gt_depth
        if recorder is not None:
            recorder.log_summary(depth_summary(rep))
    return rep


def depth_report(
    items: Sequence[DepthItem],
    preds: Predictions,
    caps: Sequence[float] = (80.0, 50.0),
    crop: str = "eigen",
    median_scaling: bool = True,
    pointclouds: bool = False,
    ply_dir: Path | None = None,
    recorder=None,
    moving: dict | None = None,
    moving_maps: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Score every item under each cap. Returns the report (means of the first cap at top level,
    every cap under 'caps', per-image metrics under 'images'). Nothing is written here except
    PLY files under ply_dir (each atomic)."""
    from workbench.data.resize import resize_image

    cfgs = [D.DepthEvalConfig(max_depth=float(c), crop=crop, median_scaling=median_scaling) for c in caps]
    per_cap: list[list[D.ImageDepthResult]] = [[] for _ in cfgs]
    images: list[dict] = []
    skipped: list[str] = []
    clouds: list[dict] = []
    if pointclouds or ply_dir:
        from workbench.evaluation import pointcloud as PC
    for k, item in enumerate(items):
        gt = item.load_gt()
        pred = np.asarray(preds.get(k), dtype=np.float32)
        D.check_prediction(pred, f"{preds.source}: {item.label}")
        results = [D.evaluate_image(gt, pred, c) for c in cfgs]
        if results[0] is None:
            skipped.append(item.label)
            continue
        rec = {
            "frame": item.label,
            "scale": results[0].scale,
            "n_valid": results[0].n_valid,
            **results[0].metrics,
        }
        for r, acc in zip(results, per_cap, strict=True):
            if r is not None:
                acc.append(r)
        if len(cfgs) > 1:
            rec["caps"] = {
                f"{c.max_depth:g}": (None if r is None else {"scale": r.scale, **r.metrics})
                for c, r in zip(cfgs, results, strict=True)
            }
        need_scaled = pointclouds or ply_dir or recorder is not None
        if need_scaled:
            c0 = cfgs[0]
            scaled = np.clip(D.resize_depth(pred, gt.shape) * results[0].scale, c0.min_depth, c0.max_depth)
        if pointclouds or ply_dir:
            region = D.eigen_crop_mask(*gt.shape) if crop == "eigen" else np.ones(gt.shape, bool)
            img = resize_image(item.load_image(), *gt.shape) if ply_dir else None
            p_pts, p_col = PC.backproject_depth(scaled, item.K, region & (scaled < c0.max_depth), img)
            g_pts, g_col = PC.backproject_depth(gt, item.K, D.valid_mask(gt, c0), img)
            if pointclouds:
                cmp = PC.compare_clouds(p_pts, g_pts)
                clouds.append({"frame": item.label, **cmp})
                rec["pointcloud"] = cmp
            if ply_dir:
                PC.write_ply(Path(ply_dir) / f"{k:06d}_pred.ply", p_pts, p_col)
                PC.write_ply(Path(ply_dir) / f"{k:06d}_gt.ply", g_pts, g_col)
        if recorder is not None:
            img = item.load_image()
            if img.shape[:2] != gt.shape:
                img = resize_image(img, *gt.shape)
            extra = {}
            if moving_maps and item.label in moving_maps:
                from workbench.data.resize import resize_nearest

                for key, m in moving_maps[item.label].items():
                    # the weight is smooth; the motion ids and the maps with NaN holes are not
                    if key == "epipolar_weight":
                        extra[key] = D.resize_depth(m, gt.shape[:2])
                    else:
                        extra[key] = resize_nearest(m.astype(np.float32), gt.shape[0], gt.shape[1])
                extra["motion_mask"] = extra["motion_mask"].astype(np.int32)
            recorder.log_frame(
                k,
                image=img,
                K=item.K,
                pred_depth=scaled,
                gt_depth=gt,
                metrics=results[0].metrics,
                name=item.label,
                **extra,
            )
        images.append(rec)
        if progress:
            progress(k + 1, len(items))
    if not per_cap[0]:
        raise WorkbenchError(
            f"no image had valid ground truth under the {cfgs[0].max_depth:g} m cap ({len(skipped)} skipped)"
        )
    report: dict[str, Any] = {**D.mean_metrics(per_cap[0]), "n_images": len(per_cap[0])}
    report["max_depth"] = cfgs[0].max_depth
    report["caps"] = {
        f"{c.max_depth:g}": {**D.mean_metrics(r), "n_images": len(r)} if r else None
        for c, r in zip(cfgs, per_cap, strict=True)
    }
    report["protocol"] = {
        "crop": crop,
        "median_scaling": median_scaling,
        "min_depth": cfgs[0].min_depth,
        "resize": "bilinear to the ground truth's size",
        "clamp": "[min_depth, cap]",
    }
    report["predictions"] = preds.source
    report["n_skipped"] = len(skipped)
    report["skipped"] = skipped
    if pointclouds:
        keys = ("chamfer", "pred_to_gt", "gt_to_pred", "icp_rmse", "icp_fitness")
        summary = {}
        for key in keys:
            v = np.array([c[key] for c in clouds], dtype=np.float64)
            v = v[np.isfinite(v)]
            summary[key] = float(v.mean()) if v.size else None
        summary["n_frames"] = len(clouds)
        report["pointclouds"] = summary
    if moving:
        report["moving"] = moving
    report["images"] = images
    return report
