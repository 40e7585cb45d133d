"""`sfmwb eval pose`: snippet ATE / ATDE (:mod:`workbench.evaluation.pose`) over every snippet of
the sequences, the poses from a checkpoint, a folder of SfMLearner snippet files, or the
five-point algorithm alone, into the report (DEVELOPERS.md, "Reports"). :func:`run_pose` takes
the run's whole typed config (``workbench.evaluation.config.EvalPoseConfig``) and records it
where asked; :func:`pose_report` is the computation on given sequences.

The report's keys. Summary (``pose.summarize``; the app and the demo read these, keep them):
``ate_mean``, ``ate_std``, ``ate_rmse_mean``, ``ate_rmse_std``, ``atde_mean``, ``atde_std``,
``atde_five_point_mean``, ``atde_five_point_std``, ``n_snippets``, ``n_pairs``,
``n_pairs_five_point``, ``atde_common_mean``, ``atde_five_point_common_mean``,
``n_pairs_common``; the run: ``length``, ``stride``, ``target_index``, ``source``,
``n_missing_files``, ``missing_files``, ``five_point_status`` (pairs per five-point status),
``formulas``; ``snippets`` (one dict per snippet: ``scene``, ``frames``, ``target_index``,
``ate``, ``ate_rmse``, ``scale``, ``atde``, ``atde_five_point``, and, added with the baseline
breakdown, ``baseline_m`` and ``rotation_rad`` per source).

The baseline breakdown (``pose.summarize_pairs``; every key new, none of the above changed):

- ``pairs``: one row per (target, source) pair: ``scene``, ``target``, ``source``, ``offset``
  (source - target in frames), ``baseline_m`` (length of the true T_src_tgt translation, metres),
  ``rotation_rad`` (angle of its rotation), ``atde``, ``atde_five_point``,
  ``atde_zero_motion`` (always None: no direction) and ``atde_constant_forward``; None where a
  method has nothing for the pair.
- ``by_baseline``, ``by_rotation``: ``{"quantity", "unit", "edges", "bins"}`` with the bins of
  ``pose.binned_atde`` over ``pose.BASELINE_EDGES_M`` / ``pose.ROTATION_EDGES_RAD`` (non-empty
  bins only; ``hi`` None is the open last bin): ``lo``, ``hi``, ``n_pairs``, ``motion_median``,
  ``n_atde``, ``atde_median``, ``atde_mean`` and the same for ``atde_five_point``,
  ``atde_zero_motion``, ``atde_constant_forward`` and the other motion quantity
  (``rotation_rad_*`` in by_baseline, ``baseline_m_*`` in by_rotation), then ``n_common``,
  ``atde_common_mean``, ``atde_five_point_common_mean``.
- ``reference_predictors``: ``zero_motion`` and ``constant_forward`` (``pose.reference_snippet``:
  poses that look at no image, scored on the same snippets): ``ate_mean``, ``ate_std``,
  ``ate_rmse_mean``, ``atde_mean``, ``atde_median``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from workbench.errors import WorkbenchError
from workbench.evaluation.config import EvalPoseConfig
from workbench.evaluation.items import PoseSequence

__all__ = ["run_pose", "pose_report", "predict_snippet"]


def run_pose(cfg: EvalPoseConfig) -> dict:
    """The report of the pose evaluation `cfg` (keys: the module docstring): the sequences of
    ``kitti_odometry`` (one sequence, its ``frames``, camera ``cam``) or of ``data`` (its split),
    the poses of ``checkpoint`` or ``predictions`` or the five-point algorithm alone; the
    recording at ``cfg.record`` (the first scene's chained snippets against the ground truth,
    and the tables) where asked. The JSON report is the caller's to write."""
    from workbench.evaluation.items import folder_pose_sequences, odometry_pose_sequence, parse_frame_range
    from workbench.evaluation.report import pose_summary
    from workbench.evaluation.run_inputs import check_outputs, load_checkpoint, progress_printer, recording

    check_outputs(cfg)
    if cfg.kitti_odometry:
        root = Path(cfg.kitti_odometry)
        cam = cfg.cam if cfg.cam is not None else _odometry_cam(root, cfg.sequence)
        seqs = [odometry_pose_sequence(root, cfg.sequence, parse_frame_range(cfg.frames), cam=cam)]
    else:
        seqs = folder_pose_sequences(Path(cfg.data), cfg.split)
    model = load_checkpoint(cfg)
    with recording(cfg, "eval pose") as recorder:
        traj: list = []
        rep = pose_report(
            seqs,
            model=model,
            pred_dir=Path(cfg.predictions) if cfg.predictions else None,
            length=cfg.length,
            stride=cfg.stride,
            five_point="on" if cfg.five_point else "auto",
            progress=progress_printer(cfg),
            trajectory_out=traj if recorder is not None else None,
        )
        if recorder is not None:
            _record_trajectory(recorder, traj, cfg.stride)
            recorder.log_summary(pose_summary(rep))
    return rep


def _odometry_cam(root: Path, sequence: str | None) -> int:
    """The camera of an odometry sequence when --cam is not given: 2 (the left colour camera, the
    benchmark's) where its folder exists, else the one image_N/ folder there (e.g. a grayscale-only
    copy); several without image_2 ask for --cam."""
    import re

    seq_dir = root / "sequences" / sequence if (root / "sequences").is_dir() and sequence else root
    if (seq_dir / "image_2").is_dir() or not seq_dir.is_dir():
        return 2  # the loader says what is missing
    cams = sorted(int(m.group(1)) for p in seq_dir.iterdir() if (m := re.fullmatch(r"image_(\d)", p.name)))
    if len(cams) == 1:
        return cams[0]
    if cams:
        raise WorkbenchError(
            f"{seq_dir}: no image_2/; name the camera, one of --cam {', '.join(map(str, cams))}"
        )
    return 2


def _record_trajectory(recorder, traj: list, stride: int) -> None:
    """The first scene's snippets chained (each scaled by its ATE scale) against the ground truth."""
    from workbench.evaluation.pose import chain_snippets

    if not traj:
        return
    scene = traj[0][0]
    run = [t for t in traj if t[0] == scene]
    # consecutive snippets only: each starts `stride` frames after the previous one
    keep = [run[0]]
    for t in run[1:]:
        if t[1][0] != keep[-1][1][0] + stride:
            break
        keep.append(t)
    T0 = keep[0][2][0]
    pred = chain_snippets([t[3] for t in keep], [t[4] for t in keep], T0)
    gt = np.stack([t[2][0][:3, 3] for t in keep] + [keep[-1][2][1][:3, 3]])
    recorder.log_trajectories(pred, gt)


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


def predict_snippet(model, imgs: Sequence[np.ndarray]) -> np.ndarray:
    """The network's T_first_i (L, 4, 4) of a snippet of L images (H, W, 3) uint8 in temporal order.

    L equal to the pose net's W views: one call, target in the middle. Longer (L = 1 + k (W - 1)):
    k windows of W frames that share their end frames, each predicted alone and chained, so a
    3-frame net scores 5-frame snippets (as monodepth2 composes pairs); the chain's drift is
    part of what the 5-frame ATE then measures.
    """
    from workbench.geometry_np import snippet_from_src_tgt

    W = model.num_views
    if len(imgs) == W:
        return snippet_from_src_tgt(model.predict_poses(imgs), W // 2)
    if len(imgs) < W or (len(imgs) - 1) % (W - 1):
        raise ValueError(f"{len(imgs)} images: not a chain of {W}-frame windows")
    out = [np.eye(4)]
    for start in range(0, len(imgs) - 1, W - 1):
        T_win = snippet_from_src_tgt(model.predict_poses(imgs[start : start + W]), W // 2)
        out += [out[-1] @ T_win[i] for i in range(1, W)]  # out[-1]: T_first_start
    return np.stack(out)


def pose_report(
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
    from workbench.essentials import SceneEssentialCaches
    from workbench.evaluation.pose import (
        REFERENCE_PREDICTORS,
        evaluate_snippet,
        reference_snippet,
        summarize,
        summarize_pairs,
    )
    from workbench.evaluation.predictions import (
        find_snippet_file,
        read_snippet_file,
        snippet_length,
        snippet_pose_dir,
    )

    if model is not None:
        W = model.num_views
        L = length or W
        if L < W or (L - 1) % (W - 1):
            raise WorkbenchError(
                f"{model.path}: the pose net takes {W}-frame snippets; --length must be "
                f"{W} or a chain of them ({', '.join(str(1 + k * (W - 1)) for k in (2, 3))}, ...)"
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
    references: dict[str, list] = {name: [] for name in REFERENCE_PREDICTORS}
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
            pred = predict_snippet(model, imgs)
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
        for name, refs in references.items():
            refs.append(evaluate_snippet(seq.name, frames, T_gt, reference_snippet(name, L), target_index))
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
            "composed_from": model.num_views if model is not None and L != model.num_views else None,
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
                "composed": "a snippet longer than the pose net's (composed_from frames) chains its "
                "windows sharing end frames: T_first_k = T_first_start @ T_start_k",
                "atde": "angle (rad) between predicted and true translation directions of T_src_tgt, "
                "per pair",
                "baseline_m": "length (m) of the true T_src_tgt translation of the pair",
                "rotation_rad": "angle (rad) of the true T_src_tgt rotation of the pair",
            },
            "snippets": [r.to_json() for r in results],
        }
    )
    report.update(summarize_pairs(results, references))
    return report


def _five_point_t(seq, pos, target_index, mode, caches, status, imgs):
    """(S, 3) five-point T_src_tgt translations of a snippet (NaN rows where unusable), or None
    (mode 'auto' and no cache). status counts the pairs by five-point status."""
    from workbench import fivepoint_kernels as fivepoint
    from workbench.essentials import estimate_or_none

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
