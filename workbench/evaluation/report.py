"""Tables (the paper's column order) and JSON reports (atomic; NaN becomes null)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from workbench.depth_metrics import METRIC_KEYS, METRIC_TITLES

__all__ = [
    "clean_json",
    "write_report",
    "depth_table",
    "depth_summary",
    "pose_table",
    "pose_summary",
    "baseline_table",
    "reference_table",
    "moving_table",
    "pointcloud_table",
]


def clean_json(obj: Any) -> Any:
    """A copy of obj with non-finite floats as None and numpy scalars / arrays as plain Python."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if isinstance(obj, Mapping):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean_json(v) for v in obj]
    if np is not None and isinstance(obj, np.ndarray):
        return clean_json(obj.tolist())
    if np is not None and isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_report(path: str | Path, report: Mapping[str, Any]) -> Path:
    """Write a JSON report atomically: either the whole file appears, or nothing."""
    from workbench.atomic import atomic_write_json

    return atomic_write_json(path, clean_json(report))


def _row(cells: list[str], widths: list[int]) -> str:
    return "| " + " | ".join(c.rjust(w) for c, w in zip(cells, widths, strict=True)) + " |"


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    lines = [_row(header, widths), "|" + "|".join("-" * (w + 1) + ":" for w in widths) + "|"]
    lines += [_row(r, widths) for r in rows]
    return "\n".join(lines)


def _f(v: Any, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}"


def depth_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """{row label: means} -> markdown table in the paper's order: abs rel, sq rel, RMSE, RMSE log,
    d<1.25, d<1.25^2, d<1.25^3, then the number of images."""
    header = ["", *METRIC_TITLES, "images"]
    rows = [
        [label, *(_f(m.get(k)) for k in METRIC_KEYS), str(m.get("n_images", ""))]
        for label, m in results.items()
    ]
    return _table(header, rows)


def depth_summary(report: Mapping[str, Any]) -> str:
    """The headline table of a depth report: a row per cap that scored an image."""
    return depth_table({f"cap {k} m": v for k, v in report["caps"].items() if v})


def pose_summary(report: Mapping[str, Any]) -> str:
    """The tables of a pose report: the summary, ATDE by baseline, and the reference predictors."""
    return "\n\n".join(
        [
            pose_table(report, report["length"]),
            "ATDE by baseline (rad)\n" + baseline_table(report),
            "Against poses that look at no image, same snippets\n" + reference_table(report),
        ]
    )


def pose_table(summary: Mapping[str, Any], length: int | None) -> str:
    """ATE (SfMLearner's formula), true RMSE, ATDE of the network and of the five-point algorithm."""
    ate = f"{_f(summary.get('ate_mean'))} +- {_f(summary.get('ate_std'))}"
    rmse = f"{_f(summary.get('ate_rmse_mean'))} +- {_f(summary.get('ate_rmse_std'))}"
    header = [
        "snippets",
        "ATE sqrt(sum e^2)/n (SfMLearner)",
        "ATE true RMSE",
        "ATDE network / five-point, same pairs (rad)",
        "ATDE network, all pairs / five-point, its ok pairs (rad)",
    ]
    n = f"{summary.get('n_snippets', 0)} x {length}" if length else str(summary.get("n_snippets", 0))
    same = (
        f"{_f(summary.get('atde_common_mean'))} / {_f(summary.get('atde_five_point_common_mean'))} "
        f"({summary.get('n_pairs_common', 0)} pairs)"
    )
    each = (
        f"{_f(summary.get('atde_mean'))} ({summary.get('n_pairs', 0)}) / "
        f"{_f(summary.get('atde_five_point_mean'))} ({summary.get('n_pairs_five_point', 0)})"
    )
    rows = [[n, ate, rmse, same, each]]
    return _table(header, rows)


def baseline_table(report: Mapping) -> str:
    """The ``by_baseline`` bins of a report as a markdown table: per bin the pairs, the median
    rotation, and the ATDE median / mean (pairs) of the five-point algorithm, the network and
    the reference predictors that the report has."""
    bins = report.get("by_baseline", {}).get("bins", [])
    names = [("atde_five_point", "five-point"), ("atde", "network")]
    names += [(f"atde_{n}", n.replace("_", " ")) for n in report.get("reference_predictors", {})]
    names = [(k, t) for k, t in names if any(b.get(f"n_{k}") for b in bins)]
    header = ["baseline (m)", "pairs", "median rot (deg)"] + [f"ATDE {t} med / mean (n)" for _, t in names]
    rows = []
    for b in bins:
        span = f"{b['lo']:g}-{b['hi']:g}" if b["hi"] is not None else f">= {b['lo']:g}"
        rot = b.get("rotation_rad_median")
        cells = [span, str(b["n_pairs"]), _f(None if rot is None else math.degrees(rot), 2)]
        for k, _ in names:
            cells.append(f"{_f(b.get(f'{k}_median'))} / {_f(b.get(f'{k}_mean'))} ({b.get(f'n_{k}', 0)})")
        rows.append(cells)
    return _table(header, rows)


def reference_table(report: Mapping) -> str:
    """The report's ``reference_predictors`` beside its own ATE / ATDE, as a markdown table: what
    poses that look at no image score on the same snippets."""
    rows = []
    if report.get("ate_mean") is not None or report.get("atde_mean") is not None:
        rows.append(("evaluated", report))
    rows += [
        (name.replace("_", " ") + " (no image)", v)
        for name, v in report.get("reference_predictors", {}).items()
    ]
    header = ["poses", "ATE sqrt(sum e^2)/n", "ATE true RMSE", "ATDE mean (rad)"]
    return _table(
        header,
        [
            [
                name,
                f"{_f(v.get('ate_mean'))} +- {_f(v.get('ate_std'))}",
                _f(v.get("ate_rmse_mean")),
                _f(v.get("atde_mean")),
            ]
            for name, v in rows
        ],
    )


def moving_table(summary: Mapping[str, Any]) -> str:
    """Moving-object ROC AUC: pooled over all pixels and mean over frames, per score map."""
    rows = []
    for name, s in summary.items():
        if isinstance(s, Mapping):
            rows.append(
                [name, _f(s.get("auc_overall")), _f(s.get("auc_frame_mean")), str(s.get("n_frames", 0))]
            )
    return _table(["score", "AUC (all pixels)", "AUC (mean over frames)", "frames"], rows)


def pointcloud_table(summary: Mapping[str, Any]) -> str:
    keys = ["chamfer", "pred_to_gt", "gt_to_pred", "icp_rmse", "icp_fitness"]
    return _table(
        ["", *keys, "frames"],
        [["mean", *(_f(summary.get(k)) for k in keys), str(summary.get("n_frames", 0))]],
    )
