"""The per-scene five-point cache that training reads: the estimates of every snippet pair of a
scene (``workbench.fivepoint_kernels``: SIFT, ratio test, five-point RANSAC, the status codes),
computed and written.

The cache of a scene is ``<scene>/essential_L{length}_s{stride}.npz`` (written atomically) with
arrays ``targets (P,)``, ``sources (P,)``, ``E (P,3,3)``, ``R (P,3,3)``, ``t (P,3)``,
``inliers (P,)``, ``status (P,) int8`` and ``meta``, a JSON string with the fingerprint of the
dataset it was computed from (frame names, image size, K, snippet options, five-point settings,
and each frame's content: its size in bytes and CRC-32) and ``e_frames``, the frames E was
computed from: by default the full-size originals that ``sfmwb prepare`` recorded
(``workbench.data.originals``), whose E in normalised coordinates is the prepared frames' E.
A cache whose fingerprint does not match the scene on disk is refused, so a cache of another
version of a dataset with the same frame names (another synth seed, re-prepared frames) is
never used. The format, its reader and the status codes' storage live in ``workbench.data.caches``
(beside the data, which reads it); this module computes and writes.

This module imports only numpy and OpenCV (no torch), so the worker processes of
``sfmwb essential`` start fast.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.atomic import atomic_save_npz
from workbench.data.caches import (
    ESSENTIAL_CACHE_FORMAT,
    ESSENTIAL_CACHE_VERSION,
    EssentialCache,
    check_essential_cache,
    essential_cache_fingerprint,
    essential_cache_path,
    frame_content,
    frames_fingerprint,
    image_size,
    load_essential_cache,
    refuse_mismatch,
)
from workbench.data.folders import SceneData
from workbench.data.originals import FrameSource, frame_source
from workbench.errors import WorkbenchError

# The kernels it runs (their home: workbench.fivepoint_kernels).
from workbench.fivepoint_kernels import (
    STATUS_UNREADABLE,
    EssentialEstimate,
    Features,
    FivePointConfig,
    detect_features,
    estimate_from_features,
)

__all__ = [
    "CACHE_FORMAT",
    "CACHE_VERSION",
    "cache_path",
    "scene_fingerprint",
    "compute_pairs",
    "write_essential_cache",
    "EssentialCache",
    "load_essential_cache",
    "check_cache",
    "frame_content",
    "frames_fingerprint",
    "image_size",
    "refuse_mismatch",
]

CACHE_FORMAT = ESSENTIAL_CACHE_FORMAT
CACHE_VERSION = ESSENTIAL_CACHE_VERSION
check_cache = check_essential_cache
cache_path = essential_cache_path
_DEFAULTS = FivePointConfig()  # frozen: one instance serves as every default


def scene_fingerprint(
    scene: SceneData, length: int, stride: int, config: FivePointConfig = _DEFAULTS
) -> dict:
    """What a cache must match to be used: frame names and content, image size, K, snippet
    options, settings (the format: workbench.data.caches.essential_cache_fingerprint)."""
    return essential_cache_fingerprint(scene, length, stride, config.as_dict())


def compute_pairs(
    scene: SceneData,
    pairs: Sequence[tuple[int, int]],
    config: FivePointConfig = _DEFAULTS,
    frames: FrameSource | None = None,
) -> tuple[list[EssentialEstimate], list[str]]:
    """Five-point estimates of `pairs` (target, source) of a scene; SIFT runs once per frame.
    `frames`: where the frames are read, at which size and K (``workbench.data.originals``;
    default: the prepared frames with cam.txt's K). E in normalised coordinates is the same for
    every size, so the cache holds it for the prepared scene whichever frames gave it.
    Returns the estimates and warnings (unreadable images, named by file)."""
    frames = frames if frames is not None else frame_source(scene, "prepared")
    features: dict[int, Features | None] = {}
    warnings: list[str] = []

    def feats(i: int) -> Features | None:
        if i not in features:
            try:
                features[i] = detect_features(frames.read(i), config)
            except WorkbenchError as e:
                warnings.append(f"{e}; its pairs get status 3 (unreadable, epipolar weight 1)")
                features[i] = None
        return features[i]

    out = []
    for t, s in pairs:
        f_t, f_s = feats(t), feats(s)
        if f_t is None or f_s is None:
            out.append(EssentialEstimate.failed(STATUS_UNREADABLE))
        else:
            out.append(estimate_from_features(f_t, f_s, frames.K, config))
    return out, warnings


def write_essential_cache(
    scene: SceneData,
    length: int,
    stride: int,
    pairs: Sequence[tuple[int, int]],
    estimates: Sequence[EssentialEstimate],
    config: FivePointConfig = _DEFAULTS,
    frames: FrameSource | None = None,
) -> Path:
    """Write the cache of one scene atomically. pairs and estimates in the same order; `frames`:
    the frames they were computed from (recorded in the fingerprint's ``e_frames``)."""
    if len(pairs) != len(estimates):
        raise ValueError(f"{len(pairs)} pairs but {len(estimates)} estimates")
    P = len(pairs)
    pairs_a = np.asarray(pairs, dtype=np.int64).reshape(P, 2)
    frames = frames if frames is not None else frame_source(scene, "prepared")
    meta = {**scene_fingerprint(scene, length, stride, config), "e_frames": frames.fingerprint()}
    return atomic_save_npz(
        cache_path(scene, length, stride),
        targets=pairs_a[:, 0],
        sources=pairs_a[:, 1],
        E=np.array([e.E for e in estimates], dtype=np.float64).reshape(P, 3, 3),
        R=np.array([e.R for e in estimates], dtype=np.float64).reshape(P, 3, 3),
        t=np.array([e.t for e in estimates], dtype=np.float64).reshape(P, 3),
        inliers=np.array([e.inliers for e in estimates], dtype=np.int32).reshape(P),
        status=np.array([e.status for e in estimates], dtype=np.int8).reshape(P),
        meta=np.array(json.dumps(meta)),
    )
