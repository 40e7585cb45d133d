"""What the app holds per model and scene, and the protocol of a model source (types only: the
sources, the maps and the cache import this module, it imports none of them)."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from workbench.app.dataset_root import Dataset
    from workbench.data.folders import SceneData

__all__ = ["Progress", "tqdm_progress", "SceneMaps", "RawPredictions", "ScenePredictions", "ModelSource"]

Progress = Callable[[str, int], "object"]  # (description, total) -> tqdm-like (update(), close())


def tqdm_progress(desc: str, total: int):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, leave=False)


@dataclasses.dataclass
class SceneMaps:
    """N frames, S sources, at the display size (H, W); NaN where a frame is no target or a
    pixel has no valid warp.

    residual, photometric: (N, S, H, W) the epipolar residual of the warp under E (NaN also where
        the pair has no E) and the photometric error before weighting
    src_pixels: (N, S, 2, H, W) float32 [u, v] where each target pixel lands in each source
    ours_log_weight: (N, H, W) log of the weight ``ours`` would apply, averaged over the valid
        sources (the moving-object score of ``sfmwb eval``): what every model's warp "would see"
    applied_log_weight: (N, H, W) log of the variant's own weight (same average), or None where
        the variant does not weight by the residual
    explainability: (N, H, W) mask averaged over the sources, or None
    E: (N, S, 3, 3) float64 the E the residual used, NaN where none
    auc: (N,) moving-object AUC of ours_log_weight's score; auc_explainability: (N,) or None
    e_source: where E came from (workbench.diagnostics.E_SOURCES; several joined by ' + ')
    weighting: the variant's weighting ('epipolar', 'explainability', 'none')
    auto_mask: (N, H, W) the auto-mask margin of the warp (``Diagnostics.evidence``; >= 0: masked
        out) and flow_residual: (N, H, W) the flow-epipolar residual in Sampson px, mean over the
        sources with an E (``workbench.diagnostics.snippet_flow_residual``); None in older caches
    auc_by_class: (N, 3) float64 the AUC of the same score per motion class (columns across,
        along, with-camera: ``workbench.diagnostics.MOTION_CLASSES``, the classes of
        ``snippet_motion_classes``): that class's moving pixels against the static ones (motion
        id 0), other movers left out; NaN where the frame has no pixel of the class; None where
        the scene has no ``epipolar/`` ground truth, or in older caches
    """

    residual: np.ndarray
    photometric: np.ndarray
    src_pixels: np.ndarray
    ours_log_weight: np.ndarray
    applied_log_weight: np.ndarray | None
    explainability: np.ndarray | None
    E: np.ndarray
    auc: np.ndarray
    auc_explainability: np.ndarray | None
    e_source: str
    weighting: str
    auto_mask: np.ndarray | None = None
    flow_residual: np.ndarray | None = None
    auc_by_class: np.ndarray | None = None

    ARRAYS = (
        "residual",
        "photometric",
        "src_pixels",
        "ours_log_weight",
        "applied_log_weight",
        "explainability",
        "E",
        "auc",
        "auc_explainability",
        "auto_mask",
        "flow_residual",
        "auc_by_class",
    )


@dataclasses.dataclass
class RawPredictions:
    """What a source predicts for one scene of N frames with S sources per snippet.

    depth: (N, H, W) float32 metres (up to scale), NaN rows where there is no prediction
    T_src_tgt: (N, S, 4, 4) float64, NaN where the frame is no snippet target or has no pose
    maps: the diagnostics maps where the source made them in the same pass (a checkpoint), else
        None (made from depth and poses by ``workbench.app.scene_maps.maps_of_predictions``)
    """

    depth: np.ndarray
    T_src_tgt: np.ndarray
    maps: SceneMaps | None = None


@dataclasses.dataclass
class ScenePredictions:
    """One model on one scene, as the app uses it (arrays may be read-only memory maps).

    depth: (N, H, W) float32, NaN rows where no prediction; has_depth: (N,) bool
    T_src_tgt: (N, S, 4, 4) float64, NaN where none
    maps: SceneMaps (residual, weights, warps, E and its source), or None
        where the model has no poses or there is no E
    metrics: per-frame arrays (N,), NaN where undefined: abs_rel, sq_rel, rmse, a1, scale
        (median(gt) / median(pred)), auc (moving-object AUC of the weight ``ours`` would apply),
        auc_across, auc_along, auc_with-camera (the same AUC per motion class, from
        ``SceneMaps.auc_by_class``)
    """

    depth: np.ndarray
    has_depth: np.ndarray
    T_src_tgt: np.ndarray
    maps: SceneMaps | None
    metrics: dict[str, np.ndarray]

    @property
    def e_source(self) -> str:
        return self.maps.e_source if self.maps is not None else "none"


class ModelSource(Protocol):
    """Where a model's predictions come from."""

    name: str
    kind: str  # "checkpoint" or "predictions"
    path: Path

    def fingerprint(self) -> str:
        """Changes whenever the predictions would change (file contents, sizes, times)."""

    def cache_root(self) -> Path:
        """Folder beside the model where the app may cache what it derives."""

    def check(self, dataset: Dataset) -> None:
        """Raise WorkbenchError if this model cannot describe `dataset` (e.g. other frames)."""

    def predict_scene(
        self, scene: SceneData, offsets: Sequence[int], progress: Progress
    ) -> RawPredictions | None:
        """Predictions for one scene, or None where the model has none for it."""
