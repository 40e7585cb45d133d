"""`sfmwb eval depth --moving`: the moving-object AUC of a checkpoint on the frames of a depth
evaluation that have a motion mask and a full snippet. The scores and their AUC are
:mod:`workbench.evaluation.moving`'s; this module picks the snippets and their five-point E.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from workbench.evaluation.items import DepthItem

__all__ = ["run_moving"]


def run_moving(model, items: Sequence[DepthItem], stride: int = 1, maps_out: dict | None = None) -> dict:
    """Moving-object AUC on the frames of `items` that have a motion mask and a full snippet.
    E from the scene's five-point cache, computed on the fly where there is none.
    -> {score name: summary}. maps_out, if given, receives {label: (epipolar weight (h, w), motion (h, w))}
    at the model's size (for the recording)."""
    import cv2

    from workbench.data.snippets import source_offsets
    from workbench.diagnostics import snippet_score_maps
    from workbench.evaluation.essentials import SceneEssentialCaches
    from workbench.evaluation.moving import MovingAccumulator, source_mean

    L = model.num_views
    offsets = source_offsets(L, stride)
    epi = MovingAccumulator("epipolar_weight")
    exp = MovingAccumulator("explainability_inverted") if model.has_explainability else None
    caches = SceneEssentialCaches(L, stride)
    n_on_the_fly = 0
    for item in items:
        scene = item.scene
        if scene is None or item.load_motion is None:
            continue
        t = item.index
        srcs = [t + o for o in offsets]
        if min(srcs) < 0 or max(srcs) >= len(scene):
            continue
        frames = sorted([t, *srcs])
        imgs = [scene.read_image(i) for i in frames]
        cache = caches.get(scene)
        if cache is not None:
            E, E_valid = cache.for_snippet(t, srcs)
        else:
            E, E_valid = _essentials_on_the_fly(scene.K, t, srcs, dict(zip(frames, imgs, strict=True)))
            n_on_the_fly += 1
        maps = snippet_score_maps(model, imgs, scene.K, E, E_valid)
        h, w = maps["valid"].shape[1:]
        motion = cv2.resize(
            item.load_motion().astype(np.int32).astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST
        )
        score, ok = source_mean(maps["epipolar_weight"], maps["epipolar_valid"])
        epi.add(item.label, score, motion, ok)
        if maps_out is not None:
            maps_out[item.label] = (np.where(ok, score, 1.0).astype(np.float32), motion.astype(np.int32))
        if exp is not None and "explainability" in maps:
            s2, ok2 = source_mean(1.0 - maps["explainability"], maps["valid"])
            exp.add(item.label, s2, motion, ok2)
    out = {"epipolar_weight": epi.summary()}
    if exp is not None:
        out["explainability_inverted"] = exp.summary()
    out["five_point"] = "cache" if n_on_the_fly == 0 else f"computed on the fly for {n_on_the_fly} frames"
    return out


def _essentials_on_the_fly(K, t: int, srcs: Sequence[int], by_frame: dict) -> tuple[np.ndarray, np.ndarray]:
    """Five-point E of target t against each source, estimated now: K (3, 3), by_frame {frame: image}
    -> (E (S, 3, 3) float32, zeros where unusable; E_valid (S,) bool)."""
    from workbench.evaluation.essentials import estimate_or_none

    Es, valid = [], []
    for s in srcs:
        est = estimate_or_none(by_frame[t], by_frame[s], K)
        Es.append(np.zeros((3, 3), np.float32) if est is None else est.E.astype(np.float32))
        valid.append(est is not None and est.ok)
    return np.stack(Es), np.array(valid)
