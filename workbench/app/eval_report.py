"""Per-frame metrics of a model from its ``sfmwb eval depth --json`` report, where there is one
(``sfmwb app --eval NAME=REPORT.json``): the app shows and ranks what the evaluation measured
(its crop, caps and scaling) instead of recomputing it.

Read: ``images`` (per image: ``frame`` = "scene frame_stem", or the KITTI path of a
``--kitti-raw`` report for scenes `sfmwb prepare kitti-raw` wrote: :func:`kitti_raw_labels`;
abs_rel, sq_rel, rmse, a1, scale)
``moving.epipolar_weight.per_frame`` (``frame``, ``auc``) and, from a ``--moving`` report with
predictions, ``moving.depth.per_frame`` (``frame``, ``hole_rate``: the "highest hole rate"
ranking). Frames the report does not name keep the app's own values (NaN for the hole rate,
which the app does not compute).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from workbench.app.dataset_root import Dataset
from workbench.app.prediction_types import ScenePredictions
from workbench.errors import WorkbenchError

__all__ = ["DEPTH_KEYS", "read_eval_metrics", "kitti_raw_labels", "apply_eval_metrics"]

DEPTH_KEYS = ("abs_rel", "sq_rel", "rmse", "a1", "scale")


def read_eval_metrics(path: Path, dataset: Dataset) -> dict[str, dict[str, np.ndarray]]:
    """{scene: {metric: (N,) float64, NaN where the report has no value}} for the scenes of
    `dataset` the report names. Raises WorkbenchError naming the file when it is no eval report
    or names none of the dataset's frames."""
    path = Path(path)
    try:
        report = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise WorkbenchError(f"{path}: cannot read an eval report ({e})") from None
    if not isinstance(report, dict) or "images" not in report:
        raise WorkbenchError(f"{path}: not an `sfmwb eval depth --json` report (no 'images')")
    index = {f"{s.name} {s.frame_stem(i)}": (s.name, i) for s in dataset.scenes for i in range(len(s))}
    index.update(kitti_raw_labels(dataset))
    out: dict[str, dict[str, np.ndarray]] = {}

    def put(frame, key: str, value) -> None:
        where = index.get(frame)
        if where is None or value is None:
            return
        scene, i = where
        n = len(dataset.scene(scene))
        out.setdefault(scene, {}).setdefault(key, np.full(n, np.nan))[i] = float(value)

    for rec in report["images"]:
        for k in DEPTH_KEYS:
            put(rec.get("frame"), k, rec.get(k))
    moving = (report.get("moving") or {}).get("epipolar_weight") or {}
    for rec in moving.get("per_frame", []):
        put(rec.get("frame"), "auc", rec.get("auc"))
    for rec in ((report.get("moving") or {}).get("depth") or {}).get("per_frame", []):
        put(rec.get("frame"), "hole_rate", rec.get("hole_rate"))
    if not out:
        raise WorkbenchError(f"{path}: names no frame of {dataset.root} (an eval report of another dataset?)")
    return out


def kitti_raw_labels(dataset: Dataset) -> dict[str, tuple[str, int]]:
    """The frame labels of an ``sfmwb eval depth --kitti-raw`` report
    (``<date>/<drive>/image_<cam>/data/<frame>``) -> (scene, frame index), for the scenes `sfmwb
    prepare kitti-raw` wrote (named ``<drive>_<cam>``, with source_frames.txt naming each
    frame's KITTI frame number); {} for every other scene."""
    import re

    out = {}
    for s in dataset.scenes:
        m = re.fullmatch(r"((\d{4}_\d{2}_\d{2})_drive_\d{4}_sync)_(\d{2})", s.name)
        listing = s.path / "source_frames.txt"
        if m is None or not listing.is_file():
            continue
        drive, date, cam = m.groups()
        frames = listing.read_text().split()
        for i, frame in enumerate(frames[: len(s)]):
            out[f"{date}/{drive}/image_{cam}/data/{frame}"] = (s.name, i)
    return out


def apply_eval_metrics(preds: dict[str, ScenePredictions], metrics: dict[str, dict[str, np.ndarray]]) -> int:
    """Replace the app's per-frame metrics by the report's where it has them -> how many frames
    got a value from the report."""
    n = 0
    for scene, by_key in metrics.items():
        p = preds.get(scene)
        if p is None:
            continue
        got = np.zeros(len(p.has_depth), bool)
        for key, values in by_key.items():
            have = np.isfinite(values)
            # a copy: the cached arrays stay as they are (the hole rate comes from reports only)
            mine = np.array(p.metrics.get(key, np.full(len(values), np.nan)), np.float64)
            mine[have] = values[have]
            p.metrics[key] = mine
            got |= have
        n += int(got.sum())
    return n
