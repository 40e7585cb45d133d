"""`sfmwb eval pose`: snippet ATE / ATDE (:mod:`workbench.evaluation.pose`) over every snippet of
the sequences, the poses from a checkpoint, a folder of SfMLearner snippet files, or the
five-point algorithm alone, into the report (DEVELOPERS.md, "Evaluation reports")."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from workbench.errors import WorkbenchError
from workbench.evaluation.items import PoseSequence

__all__ = ["run_pose"]


def _snippets(seq: PoseSequence, L: int, stride: int) -> list[list[int]]:
    """Positions (into seq.frames) of every snippet of L frames with frame stride `stride` whose
    frame numbers are consecutive in steps of `stride` (no gap in a trimmed copy)."""
    from workbench.data.snippets import check_snippet_options

    check_snippet_options(L, stride)
    pos = {f: k for k, f in enumerate(seq.frames)}
    out = []
    for f in seq.frames:
        want = [f + j * stride for j in range(L)]
        if all(w in pos for w in want):
            out.append([pos[w] for w in want])
    return out


def run_pose(
    sequences: Sequence[PoseSequence],
    model=None,
    pred_dir: Path | None = None,
    length: int | None = None,
    stride: int = 1,
    five_point: str = "auto",
    progress: Callable[[int, int], None] | None = None,
    trajectory_out: list | None = None,
) -> dict:
    """Snippet ATE / ATDE over every snippet of the sequences.

    trajectory_out, if given, receives (scene, frames, T_world_gt (n, 4, 4), T_first_pred (n, 4, 4),
    scale) per predicted snippet (for the recording's trajectories).

    model: a LoadedModel, or pred_dir: SfMLearner snippet files (``DIR/<scene>/%06d.txt`` or
    ``DIR/%06d.txt``), or neither (five-point only). five_point: 'auto' (use a scene's cache where
    there is one), 'on' (cache, else compute on the fly), 'off'.
    """
    from workbench.evaluation.essentials import SceneEssentialCaches
    from workbench.evaluation.pose import evaluate_snippet, summarize
    from workbench.evaluation.predictions import (
        find_snippet_file,
        read_snippet_file,
        snippet_length,
        snippet_pose_dir,
    )
    from workbench.geometry_np import snippet_from_src_tgt

    if model is not None:
        L = model.num_views
        if length is not None and length != L:
            raise WorkbenchError(
                f"{model.path}: the pose net takes {L}-frame snippets, not --length {length}"
            )
    elif pred_dir is not None:
        pred_dir = snippet_pose_dir(pred_dir)
        L = length or snippet_length(pred_dir)
    else:
        L = length or 3
        if five_point == "off":
            raise WorkbenchError("nothing to evaluate: give --checkpoint, --predictions or --five-point")
        five_point = "on"
    target_index = L // 2
    results = []
    n_missing = 0
    missing: list[str] = []
    fp_status: dict[str, int] = {}
    all_snips = [(seq, s) for seq in sequences for s in _snippets(seq, L, stride)]
    if not all_snips:
        raise WorkbenchError(
            f"no complete {L}-frame snippet (stride {stride}) in "
            + ", ".join(f"{s.name} ({len(s.frames)} frames)" for s in sequences)
        )
    caches = SceneEssentialCaches(L, stride)
    for n, (seq, pos) in enumerate(all_snips):
        frames = [seq.frames[p] for p in pos]
        T_gt = seq.poses[pos]
        pred = None
        imgs = None
        if model is not None:
            imgs = [seq.read_image(p) for p in pos]
            pred = snippet_from_src_tgt(model.predict_poses(imgs), target_index)
        elif pred_dir is not None:
            f, expected = find_snippet_file(pred_dir, seq.name, frames[0])
            if f is None:
                n_missing += 1
                missing.append(str(expected))
                continue
            _, pred = read_snippet_file(f, expected_lines=L)
        fp_t = None
        if five_point != "off":
            fp_t = _five_point_t(seq, pos, target_index, five_point, caches, fp_status, imgs)
        res = evaluate_snippet(seq.name, frames, T_gt, pred, target_index, fp_t)
        results.append(res)
        if trajectory_out is not None and pred is not None:
            trajectory_out.append((seq.name, frames, T_gt, pred, res.scale))
        if progress:
            progress(n + 1, len(all_snips))
    if not results:
        raise WorkbenchError(
            f"{pred_dir}: no snippet file matches a snippet of the ground truth "
            f"(expected e.g. {pred_dir / all_snips[0][0].name / f'{all_snips[0][0].frames[0]:06d}.txt'})"
        )
    report = summarize(results)
    report.update(
        {
            "length": L,
            "stride": stride,
            "target_index": target_index,
            "source": (
                f"checkpoint {model.path}"
                if model is not None
                else f"snippet files {pred_dir}"
                if pred_dir is not None
                else "five-point only"
            ),
            "n_missing_files": n_missing,
            "missing_files": missing[:100],
            "five_point_status": fp_status,
            "formulas": {
                "ate": "SfMLearner: sqrt(sum_i ||s pred_i - gt_i||^2) / n, first poses aligned, "
                "least-squares s",
                "ate_rmse": "true RMSE: sqrt(sum_i ||s pred_i - gt_i||^2 / n)",
                "atde": "angle (rad) between predicted and true translation directions of T_src_tgt, "
                "per pair",
            },
            "snippets": [r.to_json() for r in results],
        }
    )
    return report


def _five_point_t(seq, pos, target_index, mode, caches, status, imgs):
    """(S, 3) five-point T_src_tgt translations of a snippet (NaN rows where unusable), or None
    (mode 'auto' and no cache). status counts the pairs by five-point status."""
    from workbench import fivepoint
    from workbench.evaluation.essentials import estimate_or_none

    tgt = pos[target_index]
    srcs = [p for k, p in enumerate(pos) if k != target_index]
    cache = caches.get(seq.scene) if seq.scene is not None else None
    out = np.full((len(srcs), 3), np.nan)
    if cache is not None:
        for k, s in enumerate(srcs):
            j = cache.pair_index(tgt, s)
            st = int(cache.status[j])
            status[fivepoint.STATUS_NAMES.get(st, str(st))] = (
                status.get(fivepoint.STATUS_NAMES.get(st, str(st)), 0) + 1
            )
            if st == fivepoint.STATUS_OK:
                out[k] = cache.t[j]
        return out
    if mode != "on":
        return None
    by_pos = dict(zip(pos, imgs, strict=True)) if imgs is not None else {}
    img_t = by_pos.get(tgt) if tgt in by_pos else seq.read_image(tgt)
    for k, s in enumerate(srcs):
        img_s = by_pos.get(s) if s in by_pos else seq.read_image(s)
        est = estimate_or_none(img_t, img_s, seq.K)
        name = ("failed" if est is None else est.status_name) + " (on the fly)"
        status[name] = status.get(name, 0) + 1
        if est is not None and est.ok:
            out[k] = est.t
    return out
