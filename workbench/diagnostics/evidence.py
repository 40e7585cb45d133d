"""All the evidence of one snippet of a scene, from one call: what eval, the app, the recordings
and the figure scripts show of a frame.

    ev = diagnose_scene_snippet(scene, t, offsets, model=model)      # or prediction=Prediction(...)
    ev.E, ev.e_source; ev.flow_residual, ev.flow_source; ev.classes   # the snippet's sources
    ev.outputs, ev.diagnostics                                        # the network's maps
    ev.evidence()            # {evidence name: (score, ok)} at the maps' size (diagnostics.EVIDENCE)
    ev.aucs("epipolar_weight")                    # (AUC, per-class AUCs or None) at that size

The chain is snippet -> E (:func:`~workbench.diagnostics.sources.snippet_essential`) -> flow
residual under that E (:func:`~workbench.diagnostics.sources.snippet_flow_residual`) -> the model's
forward and objective (:func:`~workbench.diagnostics.maps.diagnose_snippet`), given the same E and
the same flow residual, so an ``ours-flow`` objective weighs with the flow the evidence shows ->
motion classes (:func:`~workbench.diagnostics.sources.snippet_motion_classes`) -> AUC
(``workbench.diagnostics.moving``). Nothing here computes a map of its own.

Shapes: S sources, (H0, W0) the scene's image size, (h, w) the maps' size (the model's input size
for a checkpoint, the images' for predictions without networks).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from workbench.diagnostics.maps import Diagnostics
from workbench.diagnostics.moving import at_size, class_aucs, frame_auc, source_mean

__all__ = ["Prediction", "SnippetEvidence", "diagnose_scene_snippet", "has_motion_at", "motion_or_none"]


def has_motion_at(scene, t: int) -> bool:
    """Whether frame t of `scene` (workbench.data.folders.SceneData) has a ground-truth motion
    mask: its ``motion/`` file. A dataset without ``motion/`` has none; a frame without a file has
    no mask (so no moving-object AUC there), whatever the other frames have."""
    return scene.motion_path(t).is_file()


def motion_or_none(scene, t: int) -> np.ndarray | None:
    """The motion mask of frame t of `scene`: (H0, W0) int32 object ids, 0 static, or None where
    the frame has none (:func:`has_motion_at`). A damaged file raises the WorkbenchError of
    ``SceneData.read_motion`` naming it."""
    return scene.read_motion(t) if has_motion_at(scene, t) else None


@dataclasses.dataclass(frozen=True)
class Prediction:
    """Predictions without networks on one snippet (an SfMLearner-format folder): depth (h, w) > 0
    of the target, resized to the images' size (bilinear, ``depth_metrics.resize_depth``);
    T_src_tgt (S, 4, 4), or None where there are no snippet poses (then only the flow evidence,
    which needs no network)."""

    depth: np.ndarray
    T_src_tgt: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class SnippetEvidence:
    """The evidence of target `target` with sources `sources` (in the order of the offsets).

    images: frame index -> (H0, W0, 3) uint8; E (S, 3, 3) float32, E_valid (S,) bool, e_source in
    E_SOURCES; flow_residual (S, H0, W0) float32 Sampson px, NaN where no flow or no E,
    flow_valid (S, H0, W0) bool, flow_source in FLOW_SOURCES; motion (H0, W0) int32 ids or None
    (no ``motion/`` file); classes (H0, W0) int8 codes or None (no ``epipolar/``, or no motion);
    K (3, 3) at (H0, W0); outputs (ModelOutputs of the batch of one) and diagnostics (the
    Diagnostics) where a model or a prediction with poses was given, else None.
    """

    target: int
    sources: tuple[int, ...]
    images: dict[int, np.ndarray]
    E: np.ndarray
    E_valid: np.ndarray
    e_source: str
    flow_residual: np.ndarray
    flow_valid: np.ndarray
    flow_source: str
    motion: np.ndarray | None
    classes: np.ndarray | None
    K: np.ndarray
    outputs: Any = None
    diagnostics: Diagnostics | None = None

    def with_model(self, model) -> SnippetEvidence:
        """This evidence with the maps of `model` (a workbench.inference.LoadedModel) on the snippet:
        its forward and its own objective, given this E and this flow residual (``ours-flow``)."""
        from workbench.diagnostics.maps import diagnose_snippet

        outputs, diag = diagnose_snippet(
            model, self.snippet, self.K, self.E, self.E_valid, self.e_source, flow_residual=self.flow_residual
        )
        return dataclasses.replace(self, outputs=outputs, diagnostics=diag)

    def with_prediction(self, prediction: Prediction) -> SnippetEvidence:
        """This evidence with the maps of the warp of `prediction` (none without its poses)."""
        if prediction.T_src_tgt is None:
            return dataclasses.replace(self, outputs=None, diagnostics=None)
        from workbench.depth_metrics import resize_depth
        from workbench.diagnostics.maps import diagnose_prediction

        depth = resize_depth(np.asarray(prediction.depth, np.float32), self.images[self.target].shape[:2])
        diag = diagnose_prediction(
            depth, prediction.T_src_tgt, self.snippet, self.K, self.E, self.E_valid, self.e_source
        )
        return dataclasses.replace(self, outputs=None, diagnostics=diag)

    @property
    def snippet(self) -> list[np.ndarray]:
        """The snippet's images in temporal order, target in the middle (as the networks take it)."""
        mid = len(self.sources) // 2
        return [self.images[i] for i in (*self.sources[:mid], self.target, *self.sources[mid:])]

    @property
    def size(self) -> tuple[int, int]:
        """(h, w) of the maps: the Diagnostics', else the motion mask's, else the images'."""
        if self.diagnostics is not None:
            h, w = self.diagnostics.valid.shape[-2:]
            return int(h), int(w)
        if self.motion is not None:
            return tuple(self.motion.shape)
        return tuple(self.images[self.target].shape[:2])

    def flow_score(self) -> tuple[np.ndarray, np.ndarray]:
        """The flow-epipolar residual averaged over the sources with an E, at the images' size ->
        (score (H0, W0) float64, NaN where none; ok (H0, W0) bool)."""
        return source_mean(self.flow_residual, self.flow_valid)

    @functools.cached_property
    def _evidence(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        out = self.diagnostics.evidence(0) if self.diagnostics is not None else {}
        score, ok = self.flow_score()
        shape = self.size
        out["flow_residual"] = (at_size(score, shape), at_size(ok, shape))
        return out

    def evidence(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{name: (score (h, w) float64, NaN where none; ok (h, w) bool)} of every evidence map
        computed (names of diagnostics.EVIDENCE: the network's where there are diagnostics, and
        ``flow_residual`` always), at the maps' size."""
        return dict(self._evidence)

    def motion_at_maps(self) -> np.ndarray | None:
        """The motion ids at the maps' size (nearest), or None."""
        return None if self.motion is None else at_size(self.motion, self.size)

    def classes_at_maps(self) -> np.ndarray | None:
        """The motion classes at the maps' size (nearest), or None."""
        return None if self.classes is None else at_size(self.classes, self.size)

    def aucs(self, name: str) -> tuple[float, np.ndarray | None]:
        """Moving-object AUC of evidence `name` on this frame, all movers against the static pixels,
        and per motion class ((3,) across, along, with-camera; None without classes), at the maps'
        size; (NaN, None) without a motion mask or without that evidence."""
        motion = self.motion_at_maps()
        if motion is None or name not in self._evidence:
            return float("nan"), None
        score, ok = self._evidence[name]
        classes = self.classes_at_maps()
        by_class = None if classes is None else class_aucs(score, ok, motion, classes)
        return frame_auc(score, motion, ok), by_class


def diagnose_scene_snippet(
    scene,
    t: int,
    offsets: Sequence[int],
    *,
    model=None,
    prediction: Prediction | None = None,
    read_image: Callable[[int], np.ndarray] | None = None,
    motion: np.ndarray | None = None,
    skip_damaged_epipolar: bool = False,
) -> SnippetEvidence:
    """The evidence of target `t` of `scene` (workbench.data.folders.SceneData) with sources
    ``t + offsets``: E, flow, motion classes and, with `model` (a workbench.inference.LoadedModel)
    or `prediction`, the maps of its warp, all from the same E and the same flow residual.

    read_image: frame index -> (H0, W0, 3) uint8 (default ``scene.read_image``); motion: the
    target's ids (H0, W0) where the caller has read them (default: the scene's ``motion/`` file,
    None without one); skip_damaged_epipolar: a damaged ``epipolar/`` file gives classes None
    (the app shows the rest) instead of the WorkbenchError naming it (eval stops).
    WorkbenchError where the target has no full snippet."""
    from workbench.diagnostics.sources import snippet_essential, snippet_flow_residual, snippet_motion_classes
    from workbench.errors import WorkbenchError

    srcs = tuple(int(t) + int(o) for o in offsets)
    if not srcs or min(srcs) < 0 or max(srcs) >= len(scene):
        raise WorkbenchError(
            f"{scene.path}: frame {t} has no full snippet with offsets {list(offsets)} "
            f"(the scene has {len(scene)} frames)"
        )
    read = read_image if read_image is not None else scene.read_image
    images = {i: read(i) for i in sorted({int(t), *srcs})}
    E, E_valid, e_source = snippet_essential(scene, t, list(srcs), images)
    res, res_ok, flow_source = snippet_flow_residual(scene, t, list(srcs), E, E_valid, images)
    if motion is None:
        motion = motion_or_none(scene, t)
    motion = None if motion is None else np.asarray(motion).astype(np.int32)
    classes = None
    if motion is not None:
        try:
            classes = snippet_motion_classes(scene, t, list(srcs), motion)
        except WorkbenchError:
            if not skip_damaged_epipolar:
                raise
    ev = SnippetEvidence(
        target=int(t),
        sources=srcs,
        images=images,
        E=E,
        E_valid=E_valid,
        e_source=e_source,
        flow_residual=res,
        flow_valid=res_ok,
        flow_source=flow_source,
        motion=motion,
        classes=classes,
        K=np.asarray(scene.K),
    )
    if model is not None:
        return ev.with_model(model)
    if prediction is not None:
        return ev.with_prediction(prediction)
    return ev
