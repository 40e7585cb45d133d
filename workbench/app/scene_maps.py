"""The diagnostics maps of one model on one scene, frame by frame, at the size the app shows.

Every map, E, flow, motion class and AUC comes from ``workbench.diagnostics`` (one
``diagnose_scene_snippet`` call per snippet target, the call ``sfmwb eval depth --moving``
makes, so an ``ours-flow`` model is scored with the flow eval scores it with): the app resizes the
maps for display and keeps per-frame arrays; it computes none of them itself. The moving-object
AUC of each frame is taken at the maps' own size, before resizing, the way eval takes it; where
the scene has motion classes (a synthetic world with ``epipolar/``), so is the AUC per class
(across, along, with-camera), each class's movers against the static pixels, as the eval's
``moving.by_class`` takes it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from workbench.app.prediction_types import Progress, RawPredictions, SceneMaps
from workbench.data.folders import SceneData
from workbench.data.resize import resize_nearest
from workbench.depth_metrics import resize_depth

__all__ = [
    "SceneMapsBuilder",
    "motion_at",
    "motion_classes_of",
    "maps_of_predictions",
    "snippet_targets_of",
    "log_score",
]


def motion_at(motion: np.ndarray, h: int, w: int) -> np.ndarray:
    """Motion ids (H, W) at the maps' size (h, w), nearest neighbour (as eval resizes them)."""
    return resize_nearest(np.asarray(motion).astype(np.int32), h, w)


def motion_classes_of(scene: SceneData, t: int, srcs: Sequence[int], motion: np.ndarray | None):
    """The motion class of each pixel of target t (H, W) int8 (``snippet_motion_classes`` with the
    snippet's sources `srcs`), or None where there is no motion, no ``epipolar/`` or a damaged
    epipolar file (the rest of the maps still come)."""
    from workbench.diagnostics import snippet_motion_classes
    from workbench.errors import WorkbenchError

    if motion is None:
        return None
    try:
        return snippet_motion_classes(scene, t, srcs, motion)
    except WorkbenchError:
        return None


def log_score(score: np.ndarray) -> np.ndarray:
    """log of a weight score >= 1 (0 = on the epipolar lines); NaN stays NaN. The app keeps the
    log (about the residual r behind w = exp(r)), which its colour maps show on a log scale."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(np.maximum(score, 1.0))


class SceneMapsBuilder:
    """Collects the Diagnostics of each snippet target of a scene into a SceneMaps."""

    def __init__(self, n: int, S: int, H: int, W: int, weighting: str, has_explainability: bool):
        nan = np.float32(np.nan)
        self.H, self.W = H, W
        self.weighting = weighting
        self.residual = np.full((n, S, H, W), nan, np.float32)  # residuals of 1e-5 are common
        self.photometric = np.full((n, S, H, W), nan, np.float16)
        self.src_pixels = np.full((n, S, 2, H, W), nan, np.float32)
        # float32: the weights sit just above 1 and their logs near 0, where float16 is coarse
        self.ours = np.full((n, H, W), nan, np.float32)
        self.applied = np.full((n, H, W), nan, np.float32) if weighting == "epipolar" else None
        self.expl = np.full((n, H, W), nan, np.float16) if has_explainability else None
        self.E = np.full((n, S, 3, 3), np.nan)
        self.auc = np.full(n, np.nan)
        self.auc_expl = np.full(n, np.nan) if has_explainability else None
        self.auc_by_class = np.full((n, 3), np.nan)
        self.has_classes = False  # some frame had motion classes (else auc_by_class is None)
        self.e_sources: set[str] = set()
        self.auto_mask = np.full((n, H, W), nan, np.float32)
        self.flow = np.full((n, H, W), nan, np.float32)

    def _show(self, x: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
        """(..., h, w) at the model's size -> (..., H, W) bilinear, NaN where `valid` (nearest) is False."""

        lead, (h, w) = x.shape[:-2], x.shape[-2:]
        ok = np.isfinite(x) if valid is None else (np.asarray(valid, bool) & np.isfinite(x))
        if (h, w) == (self.H, self.W):
            return np.where(ok, x, np.nan).astype(np.float32)
        flat = np.nan_to_num(x.reshape(-1, h, w).astype(np.float32))
        okf = ok.reshape(-1, h, w).astype(np.uint8)
        out = np.empty((len(flat), self.H, self.W), np.float32)
        for k in range(len(flat)):
            v = resize_depth(flat[k], (self.H, self.W))
            m = resize_nearest(okf[k], self.H, self.W).astype(bool)
            out[k] = np.where(m, v, np.nan)
        return out.reshape(*lead, self.H, self.W)

    def add(self, ev) -> None:
        """The evidence of one snippet target (a ``workbench.diagnostics.SnippetEvidence`` with
        diagnostics: maps at the model's size h x w, a batch of one)."""
        from workbench.diagnostics.moving import source_mean

        t, diag = ev.target, ev.diagnostics
        evidence = diag.evidence(0)
        if "auto_mask" in evidence:
            self.auto_mask[t] = self._show(*evidence["auto_mask"])
        self.flow[t] = self._show(*ev.flow_score())

        m = diag.numpy(0)
        S, h, w = m["valid"].shape
        valid = m["valid"]
        has_E = m["E_valid"][:, None, None]
        self.residual[t] = self._show(m["residual"], valid & has_E)
        self.photometric[t] = self._show(m["photometric_error"], valid)
        pix = self._show(m["src_pixels"], np.repeat(valid[:, None], 2, 1))  # (S, 2, H, W) model pixels
        # half-pixel aligned resize: u' = (u + 0.5) W / w - 0.5
        self.src_pixels[t, :, 0] = (pix[:, 0] + 0.5) * (self.W / w) - 0.5
        self.src_pixels[t, :, 1] = (pix[:, 1] + 0.5) * (self.H / h) - 0.5
        self.E[t] = np.where(has_E, ev.E, np.nan)
        scores = diag.moving_scores(0)
        score, ok = scores["epipolar_weight"]
        self.ours[t] = self._show(log_score(score), ok)
        if self.applied is not None:
            applied, ok_a = source_mean(m["applied_weight"], valid)
            self.applied[t] = self._show(log_score(applied), ok_a)
        if ev.motion is not None:
            self.auc[t], by_class = ev.aucs("epipolar_weight")
            if by_class is not None:
                self.has_classes = True
                self.auc_by_class[t] = by_class
        if self.expl is not None and "explainability_inverted" in scores:
            inv, ok_e = scores["explainability_inverted"]
            self.expl[t] = self._show(1.0 - inv, ok_e)
            if ev.motion is not None:
                self.auc_expl[t] = ev.aucs("explainability_inverted")[0]
        self.e_sources.add(diag.e_source)

    def build(self) -> SceneMaps:
        return SceneMaps(
            residual=self.residual,
            photometric=self.photometric,
            src_pixels=self.src_pixels,
            ours_log_weight=self.ours,
            applied_log_weight=self.applied,
            explainability=self.expl,
            E=self.E,
            auc=self.auc,
            auc_explainability=self.auc_expl,
            e_source=" + ".join(sorted(self.e_sources)) or "none",
            weighting=self.weighting,
            auto_mask=self.auto_mask,
            flow_residual=self.flow,
            auc_by_class=self.auc_by_class if self.has_classes else None,
        )


def snippet_targets_of(n: int, offsets: Sequence[int]) -> list[int]:
    """The frames of a scene of n frames that have every source of `offsets`."""
    return [t for t in range(n) if 0 <= t + min(offsets) and t + max(offsets) < n]


def maps_of_predictions(
    raw: RawPredictions,
    scene: SceneData,
    offsets: Sequence[int],
    read_image: Callable[[int], np.ndarray],
    progress: Progress,
) -> SceneMaps | None:
    """The maps of predictions without networks (depth and poses), through
    ``workbench.diagnostics.diagnose_prediction``; None where no frame has both."""
    from workbench.diagnostics import Prediction, diagnose_scene_snippet

    n, H, W = raw.depth.shape
    todo = [
        t
        for t in snippet_targets_of(n, offsets)
        if np.isfinite(raw.depth[t]).all() and np.isfinite(raw.T_src_tgt[t]).all()
    ]
    if not todo:
        return None
    b = SceneMapsBuilder(n, len(offsets), H, W, "none", False)
    bar = progress(f"epipolar maps {scene.name}", len(todo))
    for t in todo:
        ev = diagnose_scene_snippet(
            scene,
            t,
            offsets,
            prediction=Prediction(raw.depth[t], raw.T_src_tgt[t]),
            read_image=read_image,
            skip_damaged_epipolar=True,
        )
        b.add(ev)
        bar.update(1)
    bar.close()
    return b.build()
