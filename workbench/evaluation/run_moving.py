"""`sfmwb eval depth --moving`: moving objects on the frames of a depth evaluation that have a
motion mask: how well each evidence map finds them (ROC AUC against the static pixels), per motion
class, and the depth on them (abs rel on moving vs static pixels, hole rate). Every map, E, flow
and motion class comes from ``workbench.diagnostics.diagnose_scene_snippet`` (what the recorder
and the app show); the AUC is :mod:`workbench.diagnostics.moving`'s, the depth errors
:mod:`workbench.evaluation.holes`'s. This module picks the frames and pools them.

Report keys (under ``moving``; each ``<evidence>`` a summary ``{auc_overall, auc_frame_mean,
n_frames, per_frame, roc}``, ``auc_overall`` pooling every scored pixel, ``auc_frame_mean`` the mean of
the per-frame AUCs). Evidence (``diagnostics.EVIDENCE``, higher = more likely moving):
``epipolar_weight`` (the weight ``ours`` would give the network's warp residual),
``explainability_inverted`` (checkpoints with a mask), ``auto_mask`` (monodepth2's margin of the
network's warp, warp error - identity error) and ``flow_residual`` (Sampson px of the DIS flow
under the five-point E; needs no network, so prediction folders get it too; a prediction
folder with snippet poses (``poses/``) gets the warp's ``epipolar_weight`` and ``auto_mask``). The top-level
``moving.<evidence>`` are all moving pixels against static ones (the keys of earlier versions);
``moving.by_class.<class>.<evidence>`` the pixels of one motion class (``across``, ``along``,
``with-camera``, ``diagnostics.MOTION_CLASSES``, from the scene's ``epipolar/``; ``all`` repeats
the top level) against the static pixels, other movers left out; absent without ``epipolar/``.
``moving.depth`` (checkpoints and prediction folders alike: it needs only depth):
``abs_rel_moving``, ``abs_rel_static``, ``hole_rate``, ``n_moving``, ``n_static``, ``n_holes``,
``scale`` pooled pixel-weighted over the images, and ``per_frame`` (one row an image with its
``frame``); ``moving.by_class.<class>.depth``: ``abs_rel_moving``, ``hole_rate``, ``n_moving``,
``n_holes`` of that class's pixels. Where the inputs came from: ``five_point`` ("cache", or
"computed on the fly for N frames", ...), ``e_sources`` ({``diagnostics.E_SOURCES`` name: frames}),
``flow`` ({``diagnostics.FLOW_SOURCES`` name: frames}). A damaged ``epipolar/`` file stops the
run with a WorkbenchError naming it.

:func:`run_moving` takes the depth run's typed config (``EvalDepthConfig``: the images, the
checkpoint or predictions, the protocol of the holes) and, from ``run_depth``, the inputs it
has already read; :func:`moving_report` is the computation on given images and predictions.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.depth_metrics import DepthEvalConfig
from workbench.errors import WorkbenchError
from workbench.evaluation.config import EvalDepthConfig
from workbench.evaluation.holes import NO_CROP
from workbench.evaluation.items import DepthItem

__all__ = ["run_moving", "moving_report"]


def run_moving(cfg: EvalDepthConfig, inputs=None, maps_out: dict | None = None) -> dict:
    """The moving-object report (keys: the module docstring) of the depth evaluation `cfg`: its
    images, checkpoint or predictions (with a prediction folder's snippet poses), the holes
    scored under its first cap, crop and scaling. inputs: the
    ``workbench.evaluation.run_inputs.DepthInputs`` of `cfg` where the caller has read them
    (``run_depth``), else read here; maps_out as :func:`moving_report`'s."""
    if inputs is None:
        from workbench.evaluation.run_inputs import depth_inputs

        inputs = depth_inputs(cfg)
    protocol = DepthEvalConfig(
        max_depth=float(cfg.max_depth[0]), crop=cfg.applied_crop, median_scaling=cfg.median_scaling
    )
    return moving_report(
        inputs.model,
        inputs.items,
        maps_out=maps_out,
        preds=inputs.preds,
        length=inputs.length,
        pose_dir=inputs.pose_dir,
        depth_cfg=protocol,
    )


def moving_report(
    model,
    items: Sequence[DepthItem],
    stride: int = 1,
    maps_out: dict | None = None,
    preds=None,
    depth_cfg: DepthEvalConfig = NO_CROP,
    length: int = 3,
    pose_dir: Path | None = None,
) -> dict:
    """The moving-object report (keys: the module docstring) on the frames of `items` that have a
    motion mask: evidence AUCs on those with a full snippet, depth errors on all of them.

    model: a LoadedModel, or None for a prediction folder (then only the flow residual among the
    evidence maps, and those of the warp where `pose_dir` has the snippet's pose file); preds:
    workbench.evaluation.predictions.Predictions of `items` (the depth keys; None: none);
    depth_cfg: the depth protocol of the holes; length: snippet length without a model; pose_dir:
    a prediction folder's SfMLearner snippet files (``<scene>/%06d.txt``, `sfmwb predict`'s
    OUT/poses). maps_out, if given, receives {label: {motion_mask, epipolar_weight, flow_residual,
    auto_mask_margin: (h, w)}} (those computed; :func:`_recorded_maps`) at the
    model's size (for the recording)."""
    from workbench.data.snippets import source_offsets
    from workbench.diagnostics import MOTION_CLASSES, diagnose_scene_snippet, snippet_motion_classes
    from workbench.diagnostics.moving import MovingAccumulator, at_size, class_against_static
    from workbench.evaluation.holes import moving_depth_errors, pool_moving_depth

    L = model.num_views if model is not None else length
    offsets = source_offsets(L, stride)
    acc: dict[str, dict[str, MovingAccumulator]] = {}  # evidence -> {"all" or class: accumulator}
    depth_all, depth_rows = [], []
    depth_cls: dict[str, list] = {c: [] for c in MOTION_CLASSES}
    e_sources: dict[str, int] = {}
    flow_sources: dict[str, int] = {}
    any_classes = False

    def add(name: str, label: str, score, ok, motion, classes) -> None:
        by = acc.setdefault(name, {})
        by.setdefault("all", MovingAccumulator(name)).add(label, score, motion, ok)
        if classes is None:
            return
        for code, cls in enumerate(MOTION_CLASSES, start=1):
            labels, keep = class_against_static(motion, classes, code, ok)
            by.setdefault(cls, MovingAccumulator(name)).add(label, score, labels, keep)

    if items and not any(item.scene is not None and item.load_motion is not None for item in items):
        # asked for and nothing to score: a silent empty report would read as 'no movers found'
        first = next((item.scene.path for item in items if item.scene is not None), "the dataset")
        raise WorkbenchError(
            f"{first}: --moving needs motion masks (motion/%06d.png), and no frame of the split has "
            "them (real video has none); drop --moving"
        )
    for k, item in enumerate(items):
        scene = item.scene
        if scene is None or item.load_motion is None:
            continue
        t = item.index
        srcs = [t + o for o in offsets]
        motion0 = item.load_motion().astype(np.int32)
        pred = None if preds is None else np.asarray(preds.get(k), np.float32)
        ev = None
        if min(srcs) >= 0 and max(srcs) < len(scene):  # a full snippet: its evidence, from one call
            prediction = None
            if model is None and pose_dir is not None and pred is not None:
                prediction = _prediction_of(pose_dir, scene, t, srcs, pred)
            ev = diagnose_scene_snippet(scene, t, offsets, model=model, prediction=prediction, motion=motion0)
            classes0 = ev.classes
        else:
            classes0 = snippet_motion_classes(scene, t, srcs, motion0)
        any_classes |= classes0 is not None
        if preds is not None:
            gt = item.load_gt()
            mot_gt = at_size(motion0, gt.shape)
            cls_gt = None if classes0 is None else at_size(classes0, gt.shape)
            r = moving_depth_errors(gt, pred, mot_gt > 0, depth_cfg)
            depth_all.append(r)
            depth_rows.append({"frame": item.label, **r.as_dict()})
            for code, cls in enumerate(MOTION_CLASSES, start=1):
                if cls_gt is not None:
                    depth_cls[cls].append(moving_depth_errors(gt, pred, cls_gt == code, depth_cfg))
        if ev is None:
            continue
        e_sources[ev.e_source] = e_sources.get(ev.e_source, 0) + 1
        flow_sources[ev.flow_source] = flow_sources.get(ev.flow_source, 0) + 1
        evidence = ev.evidence()
        motion = ev.motion_at_maps()
        classes = ev.classes_at_maps()
        for name, (s, v) in evidence.items():
            add(name, item.label, s, v, motion, classes)
        if maps_out is not None:
            maps_out[item.label] = _recorded_maps(evidence, motion)
    out: dict = {name: by["all"].summary() for name, by in acc.items()}
    if any_classes:
        out["by_class"] = {
            cls: {name: by[cls].summary() for name, by in acc.items() if cls in by} for cls in MOTION_CLASSES
        }
        out["by_class"]["all"] = {name: out[name] for name in acc}
    if preds is not None:
        out["depth"] = {**pool_moving_depth(depth_all).as_dict(), "per_frame": depth_rows}
        for cls, results in depth_cls.items():
            if any_classes:
                p = pool_moving_depth(results)
                out["by_class"][cls]["depth"] = {
                    k: getattr(p, k) for k in ("abs_rel_moving", "hole_rate", "n_moving", "n_holes")
                }
        if any_classes:
            out["by_class"]["all"]["depth"] = {k: v for k, v in out["depth"].items() if k != "per_frame"}
    said = {
        "five-point on the fly": "computed on the fly",
        "ground-truth poses": "from the ground-truth poses",
    }
    parts = [
        f"{said.get(src, src)} for {n} frames" for src, n in e_sources.items() if src != "five-point cache"
    ]
    out["five_point"] = "; ".join(parts) or "cache"
    out["e_sources"] = e_sources
    out["flow"] = flow_sources
    return out


def _recorded_maps(evidence: dict, motion: np.ndarray) -> dict[str, np.ndarray]:
    """What the evaluation recording shows of one frame's evidence (workbench.recording.evaluation
    ``log_frame``'s keywords): the epipolar weight (1 where none), the flow residual and the
    auto-mask margin (NaN where none), each where computed, and the motion mask."""
    out: dict[str, np.ndarray] = {"motion_mask": motion}
    for name, key, fill in (
        ("epipolar_weight", "epipolar_weight", 1.0),
        ("flow_residual", "flow_residual", np.nan),
        ("auto_mask", "auto_mask_margin", np.nan),
    ):
        if name in evidence:
            s, v = evidence[name]
            out[key] = np.where(v, s, fill).astype(np.float32)
    return out


def _prediction_of(pose_dir: Path, scene, t: int, srcs: list[int], pred: np.ndarray):
    """A prediction folder's depth of target t with its snippet poses, as ``diagnostics.Prediction``,
    or None where it has no pose file (then the flow evidence only)."""
    from workbench.diagnostics import Prediction
    from workbench.evaluation.predictions import find_snippet_file, read_snippet_file
    from workbench.geometry_np import src_tgt_from_snippet

    frames = sorted([t, *srcs])
    f, _ = find_snippet_file(pose_dir, scene.name, frames[0])
    if f is None:
        return None
    _, poses = read_snippet_file(f, len(frames))
    T_src_tgt = src_tgt_from_snippet(poses, frames.index(t))
    return Prediction(depth=np.asarray(pred, np.float32), T_src_tgt=T_src_tgt)
