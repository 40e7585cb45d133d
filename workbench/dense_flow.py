"""Dense correspondences from OpenCV's DIS optical flow, their per-scene cache, and the
flow-epipolar residual (issue 15's evidence maps).

DIS (Kroeger et al., ECCV 2016, ``cv2.DISOpticalFlow_create``) on the grey target and source
gives, per target pixel, a displacement to the source: ``p_s = p_t + flow(p_t)``. Under the
five-point E of the pair, the **flow-epipolar residual** is the Sampson distance of that
correspondence in pixels (``F = K^-T E K^-1``, workbench.fivepoint.sampson_errors): ~0 where
the flow is right and the pixel is static, large where the pixel moves across its epipolar line.

Cache, per scene, beside the five-point cache and under the same rules:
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

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import cv2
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
from workbench.errors import WorkbenchError
from workbench.fivepoint import sampson_errors
from workbench.geometry_np import fundamental_from_essential, pixel_grid

__all__ = [
    "CACHE_FORMAT",
    "CACHE_VERSION",
    "PRESETS",
    "FlowConfig",
    "dis_flow",
    "flow_epipolar_residual",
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
PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


@dataclasses.dataclass(frozen=True)
class FlowConfig:
    """Settings of the DIS flow (OpenCV's names)."""

    preset: Literal["ultrafast", "fast", "medium"] = "medium"
    """DIS preset: patch size, stride and iterations of OpenCV's presets."""
    finest_scale: int | None = 0
    """Finest pyramid level computed: 0 = full resolution (the default: on the synthetic world
    it halves the static-pixel flow error of the medium preset's own level 1, which upsamples
    the flow of the half-size image, for 1.7x the time); None: the preset's."""
    variational_iterations: int | None = None
    """Iterations of the variational refinement at each level (None: the preset's, 5)."""

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def validate(self, what: str = "flow") -> None:
        if self.preset not in PRESETS:
            raise WorkbenchError(f"{what}: preset must be one of {', '.join(PRESETS)}, got {self.preset!r}")
        for name in ("finest_scale", "variational_iterations"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
                raise WorkbenchError(f"{what}: {name} must be a non-negative integer, got {v!r}")


def _grey(name: str, img: np.ndarray) -> np.ndarray:
    img = np.asarray(img)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise WorkbenchError(f"{name}: expected an (H, W, 3) uint8 RGB image, got {img.dtype} {img.shape}")
    return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)


def dis_flow(img_tgt: np.ndarray, img_src: np.ndarray, config: FlowConfig = FlowConfig()) -> np.ndarray:
    """DIS flow from the target to the source.

    img_tgt, img_src: (H, W, 3) uint8 RGB of one size -> (H, W, 2) float32 [du, dv], so that
    ``img_src[v + dv, u + du] ~ img_tgt[v, u]``.
    """
    g_t, g_s = _grey("target image", img_tgt), _grey("source image", img_src)
    if g_t.shape != g_s.shape:
        raise WorkbenchError(f"target and source differ in size: {g_t.shape} vs {g_s.shape}")
    dis = cv2.DISOpticalFlow_create(PRESETS[config.preset])
    if config.finest_scale is not None:
        dis.setFinestScale(config.finest_scale)
    if config.variational_iterations is not None:
        dis.setVariationalRefinementIterations(config.variational_iterations)
    return dis.calc(g_t, g_s, None).astype(np.float32, copy=False)


def flow_epipolar_residual(flow: np.ndarray, E: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Sampson distance in pixels of each flow correspondence under E.

    flow: (H, W, 2) target -> source; E: (3, 3) with ``p~_s^T E p~_t = 0`` (the five-point E of
    the pair); K: (3, 3) -> (H, W) float32 (NaN where the flow is). Zero for E = 0: callers
    leave out pairs without a usable E.
    """
    H, W = flow.shape[:2]
    if flow.shape != (H, W, 2):
        raise ValueError(f"flow must be (H, W, 2), got {flow.shape}")
    p_t = pixel_grid(H, W).reshape(-1, 3)
    p_s = p_t.copy()
    p_s[:, :2] += flow.reshape(-1, 2)
    r = sampson_errors(fundamental_from_essential(E, K), p_t, p_s)
    return np.abs(r).reshape(H, W).astype(np.float32)


# --------------------------------------------------------------------------------------------
# The per-scene cache
# --------------------------------------------------------------------------------------------


def flow_fingerprint(scene: SceneData, length: int, stride: int, config: FlowConfig = FlowConfig()) -> dict:
    """What a flow cache must match: frame names and content, image size, snippet options, DIS
    settings (the format: workbench.data.caches.flow_cache_fingerprint)."""
    return flow_cache_fingerprint(scene, length, stride, config.as_dict())


def compute_flows(
    scene: SceneData, pairs: Sequence[tuple[int, int]], config: FlowConfig = FlowConfig()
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
    config: FlowConfig = FlowConfig(),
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
