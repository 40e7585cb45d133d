"""Where the evidence of one snippet comes from: its five-point E, its DIS flow and the motion
class of each pixel, each with its per-scene cache (read through ``workbench.data.caches``).

- E (:func:`snippet_essential`): the scene's five-point cache if it has a usable one, else the
  five-point algorithm on the fly, else the ground-truth poses; ``e_source`` (one of
  :data:`E_SOURCES`) says which.
- the flow-epipolar residual (:func:`snippet_flow_residual`): Sampson px of each pixel's DIS flow
  correspondence under that E (``workbench.flow_kernels``); flow from the scene's flow cache, else
  DIS on the fly; ``flow_source`` (one of :data:`FLOW_SOURCES`) says which.
- the motion class of each pixel of the target (:func:`snippet_motion_classes`, codes of
  ``workbench.data.epipolar_truth``, names :data:`MOTION_CLASSES`).

Each cache is kept in memory per file and modification time (loading checks every frame), in a
bounded thread-safe cache (``workbench.memo``: the app's threads share it).
Shapes: S sources, (H, W) the scene's image size.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from workbench.data.caches import E_SOURCES
from workbench.memo import BoundedCache

__all__ = [
    "E_SOURCES",
    "ESSENTIAL_CACHES",
    "FLOW_CACHES",
    "FLOW_SOURCES",
    "MOTION_CLASSES",
    "snippet_essential",
    "snippet_flow_residual",
    "snippet_motion_classes",
]

FLOW_SOURCES = ("flow cache", "DIS on the fly", "none")
"""Where the flow of the flow-epipolar residual came from."""

MOTION_CLASSES = ("across", "along", "with-camera")
"""The motion classes of workbench.data.epipolar_truth (codes 1, 2, 3), in that order."""


def snippet_essential(
    scene, target: int, sources: Sequence[int], images: dict[int, np.ndarray] | None = None
):
    """E for the diagnostics of one snippet: the scene's five-point cache if it has a usable one,
    else the five-point algorithm on the fly (needs `images`: frame index -> (H, W, 3) uint8), else
    the ground-truth poses. -> (E (S,3,3) float32, E_valid (S,) bool, e_source in E_SOURCES)."""
    from workbench.errors import WorkbenchError

    S = len(sources)
    offsets = [s - target for s in sources]
    length, stride = S + 1, max(abs(o) for o in offsets) // max(S // 2, 1)
    cache = _essential_cache(scene, length, stride)
    if cache is not None:
        try:
            E, ok = cache.for_snippet(target, sources)
            return np.asarray(E, np.float32), np.asarray(ok, bool), "five-point cache"
        except WorkbenchError:
            pass
    if images is not None:
        from workbench.essentials import estimate_or_none

        Es, ok = [], []
        for s in sources:
            est = estimate_or_none(images[target], images[s], scene.K)
            Es.append(np.zeros((3, 3), np.float32) if est is None or not est.ok else est.E.astype(np.float32))
            ok.append(est is not None and est.ok)
        if any(ok) or scene.poses is None:
            return np.stack(Es), np.array(ok, bool), "five-point on the fly"
    if scene.poses is not None:
        import torch

        from workbench.geometry import essential_from_pose, relative_pose

        P = torch.as_tensor(scene.poses)
        E = essential_from_pose(relative_pose(P[target].expand(S, 4, 4), P[list(sources)])).numpy()
        ok = np.abs(E).sum((1, 2)) > 0  # no translation: no epipolar constraint
        return E.astype(np.float32), ok, "ground-truth poses"
    return np.zeros((S, 3, 3), np.float32), np.zeros(S, bool), "none"


ESSENTIAL_CACHES = BoundedCache(32)
"""The five-point caches loaded, keyed by (file, modification time): shared by the app's threads
(``workbench.memo``), and bounded, since a long-running app goes through every scene of a
dataset (the least recently used goes first)."""


def _essential_cache(scene, length: int, stride: int):
    """The scene's five-point cache, or None where it has none that matches its frames
    (kept per file and modification time: loading checks every frame's content)."""
    from workbench.data import caches
    from workbench.errors import WorkbenchError

    path = caches.essential_cache_path(scene, length, stride)
    if not path.is_file():
        return None
    key = (str(path), path.stat().st_mtime_ns)

    def load():
        try:
            return caches.load_essential_cache(scene, length, stride)
        except WorkbenchError:
            return None

    return ESSENTIAL_CACHES.get_or_make(key, load)


def snippet_flow_residual(
    scene,
    target: int,
    sources: Sequence[int],
    E: np.ndarray,
    E_valid: np.ndarray,
    images: dict[int, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, str]:
    """The flow-epipolar residual of one snippet at the scene's image size: Sampson px of each
    pixel's DIS flow correspondence under the snippet's five-point E
    (``workbench.flow_kernels.flow_epipolar_residual``). Flow from the scene's flow cache
    (``sfmwb flow DATA``), else DIS on the fly (needs `images`: frame index -> (H, W, 3) uint8;
    a few ms a pair at 64x208), else none.

    E: (S, 3, 3), E_valid: (S,) as :func:`snippet_essential` ->
    (residual (S, H, W) float32, NaN where no flow or no E; valid (S, H, W) bool; flow_source in
    FLOW_SOURCES)."""
    from workbench import flow_kernels
    from workbench.errors import WorkbenchError

    S = len(sources)
    offsets = [s - target for s in sources]
    length, stride = S + 1, max(abs(o) for o in offsets) // max(S // 2, 1)
    cache = _flow_cache(scene, length, stride)
    flows, source = [], "flow cache"
    for s in sources:
        f = None
        if cache is not None:
            try:
                f = cache.for_pair(target, s)
            except WorkbenchError:  # a pair the cache lacks: the on-the-fly flow below
                f = None
        if f is None:
            if images is None:
                H, W = scene.read_image(target).shape[:2]
                return np.full((S, H, W), np.nan, np.float32), np.zeros((S, H, W), bool), "none"
            f = flow_kernels.dis_flow(images[target], images[s])
            source = "DIS on the fly"
        flows.append(f)
    res = np.full((S, *flows[0].shape[:2]), np.nan, np.float32)
    for i, (f, e, ok) in enumerate(zip(flows, E, E_valid, strict=True)):
        if ok:
            res[i] = flow_kernels.flow_epipolar_residual(f, np.asarray(e, np.float64), scene.K)
    return res, np.isfinite(res), source


FLOW_CACHES = BoundedCache(1)
"""The DIS flow caches loaded, keyed as :data:`ESSENTIAL_CACHES`: one scene's at a time, since
they hold the largest arrays here."""


def _flow_cache(scene, length: int, stride: int):
    """The scene's DIS flow cache, or None where it has none that matches its frames
    (kept per file and modification time, like the five-point cache)."""
    from workbench.data import caches
    from workbench.errors import WorkbenchError

    path = caches.flow_cache_path(scene, length, stride)
    if not path.is_file():
        return None
    key = (str(path), path.stat().st_mtime_ns)

    def load():
        try:
            return caches.load_flow_cache(scene, length, stride)
        except WorkbenchError:
            return None

    return FLOW_CACHES.get_or_make(key, load)


def snippet_motion_classes(
    scene, target: int, sources: Sequence[int], motion: np.ndarray
) -> np.ndarray | None:
    """Per-pixel motion class of a snippet's target (codes of workbench.data.epipolar_truth: 0
    static or unknown, 1 across, 2 along, 3 with-camera), or None where the scene has no
    ``epipolar/``. An object's class over the snippet: across where it is across against any
    source i +- 1 that has a file, else along where it is along against any, else with-camera
    (an epipolar test over the snippet sees what it sees against one source).

    motion: (H, W) ids of the target -> (H, W) int8. A damaged file raises WorkbenchError naming it."""
    from workbench.data.epipolar_truth import CLASS_ACROSS, CLASS_ALONG, CLASS_WITH_CAMERA

    if not scene.has_epipolar:
        return None
    near = [d for d, o in (("next", 1), ("prev", -1)) if 0 <= target + o < len(scene)]
    dirs = [d for d in near if target + (1 if d == "next" else -1) in sources] or near
    if not dirs:
        return np.zeros(np.shape(motion), np.int8)
    maps = [scene.read_epipolar(target, d).class_map(motion) for d in dirs]
    stack = np.stack(maps)
    out = np.zeros(stack.shape[1:], np.int8)
    for code in (CLASS_WITH_CAMERA, CLASS_ALONG, CLASS_ACROSS):  # later codes win
        out[(stack == code).any(0)] = code
    return out
