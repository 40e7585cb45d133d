"""Dense correspondences from OpenCV's DIS optical flow, and the flow-epipolar residual.

DIS (Kroeger et al., ECCV 2016, ``cv2.DISOpticalFlow_create``) on the grey target and source
gives, per target pixel, a displacement to the source: ``p_s = p_t + flow(p_t)``. Under the
five-point E of the pair, the **flow-epipolar residual** is the Sampson distance of that
correspondence in pixels (``F = K^-T E K^-1``, ``workbench.geometry_np.sampson_error``): ~0 where
the flow is right and the pixel is static, large where the pixel moves across its epipolar line.

The per-scene cache of the flows is written by ``workbench.dense_flow``; its format and reader
live in ``workbench.data.caches``. This module imports only numpy and OpenCV (no torch, no data
or cache code), so the data layer (the dataset's flow residual, the thinning of static frames)
can use it.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import cv2
import numpy as np

from workbench.errors import WorkbenchError
from workbench.geometry_np import fundamental_from_essential, pixel_grid, sampson_error

__all__ = ["DIS_PRESETS", "FlowConfig", "dis_flow", "flow_epipolar_residual"]

DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}
"""OpenCV's DIS presets by name (``FlowConfig.preset``)."""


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
        if self.preset not in DIS_PRESETS:
            raise WorkbenchError(
                f"{what}: preset must be one of {', '.join(DIS_PRESETS)}, got {self.preset!r}"
            )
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
    dis = cv2.DISOpticalFlow_create(DIS_PRESETS[config.preset])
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
    r = sampson_error(fundamental_from_essential(E, K), p_s, p_t)
    return np.abs(r).reshape(H, W).astype(np.float32)
