"""The per-scene cache of DIS optical flow: computed for every snippet pair and written.

The flow and the flow-epipolar residual themselves are ``workbench.flow_kernels``. Cache, per
scene, beside the five-point cache and under the same rules:
``<scene>/flow_dis_L{length}_s{stride}.npz`` (written atomically) with arrays ``targets (P,)``,
``sources (P,)`` (the snippet pairs of workbench.data.snippets.snippet_pairs, in that order),
``flow (P, H, W, 2) float32`` [du, dv] target -> source, and ``meta``, a JSON string with the
fingerprint (format, version, frame names and each frame's size and CRC-32, image size, snippet
options, DIS settings). A cache that does not match the scene on disk or the settings asked for
is refused with the command that rebuilds it (``sfmwb flow DATA --force``). The format and its
reader live in ``workbench.data.caches`` (beside the data, which reads it); this module computes
and writes.

Like workbench.fivepoint this module imports only numpy and OpenCV.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.atomic import atomic_save_npz
from workbench.data.caches import (
    FLOW_CACHE_FORMAT,
    FLOW_CACHE_VERSION,
    FlowCache,
    check_flow_cache,
    flow_cache_fingerprint,
    flow_cache_path,
    image_size,
    load_flow_cache,
)
from workbench.data.folders import SceneData, read_image
from workbench.flow_kernels import FlowConfig, dis_flow

__all__ = [
    "CACHE_FORMAT",
    "CACHE_VERSION",
    "flow_cache_path",
    "flow_fingerprint",
    "compute_flows",
    "write_flow_cache",
    "FlowCache",
    "load_flow_cache",
    "check_flow_cache",
]

CACHE_FORMAT = FLOW_CACHE_FORMAT
CACHE_VERSION = FLOW_CACHE_VERSION
_DEFAULTS = FlowConfig()  # frozen: one instance serves as every default


# --------------------------------------------------------------------------------------------
# The per-scene cache
# --------------------------------------------------------------------------------------------


def flow_fingerprint(scene: SceneData, length: int, stride: int, config: FlowConfig = _DEFAULTS) -> dict:
    """What a flow cache must match: frame names and content, image size, snippet options, DIS
    settings (the format: workbench.data.caches.flow_cache_fingerprint)."""
    return flow_cache_fingerprint(scene, length, stride, config.as_dict())


def compute_flows(
    scene: SceneData, pairs: Sequence[tuple[int, int]], config: FlowConfig = _DEFAULTS
) -> np.ndarray:
    """DIS flows of `pairs` (target, source) of a scene, each frame read once.
    -> (P, H, W, 2) float32. An unreadable frame raises WorkbenchError naming it."""
    images: dict[int, np.ndarray] = {}

    def img(i: int) -> np.ndarray:
        if i not in images:
            images[i] = read_image(scene.image_paths[i])
        return images[i]

    flows = [dis_flow(img(t), img(s), config) for t, s in pairs]
    if not flows:
        size = image_size(scene) or [0, 0]
        return np.zeros((0, size[0], size[1], 2), np.float32)
    return np.stack(flows)


def write_flow_cache(
    scene: SceneData,
    length: int,
    stride: int,
    pairs: Sequence[tuple[int, int]],
    flows: np.ndarray,
    config: FlowConfig = _DEFAULTS,
) -> Path:
    """Write the flow cache of one scene atomically. pairs (P,) and flows (P, H, W, 2) in one order."""
    if len(pairs) != len(flows):
        raise ValueError(f"{len(pairs)} pairs but {len(flows)} flows")
    pairs_a = np.asarray(pairs, dtype=np.int64).reshape(len(pairs), 2)
    return atomic_save_npz(
        flow_cache_path(scene, length, stride),
        targets=pairs_a[:, 0],
        sources=pairs_a[:, 1],
        flow=np.asarray(flows, np.float32),
        meta=np.array(json.dumps(flow_fingerprint(scene, length, stride, config))),
    )
