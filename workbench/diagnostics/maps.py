"""The maps the workbench shows for a model on a snippet, for every variant, from one place.

    outputs, diag = diagnose_snippet(model, images, K, E, E_valid, e_source)   # one forward
    scores = diag.moving_scores(0)                                             # per-pixel scores
    aucs = frame_aucs(diag, motion)                                            # moving-object AUC

(E, the flow and the motion classes of a snippet come from ``workbench.diagnostics.sources``;
``workbench.diagnostics.evidence.diagnose_scene_snippet`` gives all of it for a scene's frame.)

Everything is built on :func:`workbench.training.step.forward` and :func:`~workbench.training.
step.score`: the maps are the objective's own scale-0 maps (``ObjectiveOutput.maps``), so what
``sfmwb eval depth --moving``, the training recorder and the app show is what the loss saw.
On top of them this module adds what the loss of a variant does not need but the workbench
shows for every variant:

- the epipolar residual under the five-point E even where the variant does not weight by it
  (``e_source`` says where E came from);
- the weight ``ours`` would apply to that residual (``ours_weight``), beside the weight the
  variant applies (``applied_weight``: all ones for variants that do not weight);
- the per-pixel moving-object scores (their AUCs: ``workbench.diagnostics.moving``);
- monodepth2's auto-mask margin of the network's warp (``losses.automask``); and, for
  ``ours-flow``, the flow-epipolar residual its objective reads (the caller's, from the flow
  cache, else DIS on the fly).

Shapes: B batch, S sources, maps at the model's input size (H, W).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.diagnostics.moving import source_mean
from workbench.diagnostics.sources import E_SOURCES

if TYPE_CHECKING:  # pragma: no cover
    import torch

__all__ = [
    "MOVING_SCORES",
    "EVIDENCE",
    "Diagnostics",
    "objective_for",
    "ours_weight",
    "from_objective",
    "batch_e_source",
    "diagnose",
    "snippet_batch",
    "ModelNetworks",
    "diagnose_snippet",
    "diagnose_prediction",
    "snippet_score_maps",
]

MOVING_SCORES = ("epipolar_weight", "explainability_inverted")
"""The moving-object scores: the weight ``ours`` would apply (higher = off the epipolar lines),
and 1 - the explainability mask (variants with a mask); both averaged over the valid sources."""

EVIDENCE = (*MOVING_SCORES, "auto_mask", "flow_residual")
"""Every moving-object evidence map (higher = more likely moving): the two MOVING_SCORES, the
auto-mask margin of the network's warp (:meth:`Diagnostics.evidence`; >= 0 is monodepth2's
"static relative to the camera"), and the flow-epipolar residual in Sampson px
(``sources.snippet_flow_residual``, averaged over the sources with a five-point E)."""


@dataclasses.dataclass(frozen=True)
class Diagnostics:
    """The maps of one batch (detached tensors, scale 0).

    warped (B,S,3,H,W); photometric_error (B,S,1,H,W) before weighting; valid (B,S,1,H,W) bool;
    src_pixels (B,S,2,H,W) [u, v]; residual (B,S,1,H,W) under the five-point E (0 where no E);
    applied_weight (B,S,1,H,W) the variant's photometric weight (ones where it does not weight
    by the residual; the explainability mask is separate); ours_weight (B,S,1,H,W) the weight
    ``ours`` would apply; explainability (B,S,1,H,W) or None; E_valid (B,S) bool.
    weighting: the variant's ('epipolar', 'explainability', 'none'); e_source: one of E_SOURCES.
    auto_mask_margin (B,1,H,W) or None: ``losses.automask.auto_mask_margin`` of the warp (min over
    sources; -inf where no source is valid).
    """

    warped: torch.Tensor
    photometric_error: torch.Tensor
    valid: torch.Tensor
    src_pixels: torch.Tensor
    residual: torch.Tensor
    applied_weight: torch.Tensor
    ours_weight: torch.Tensor
    explainability: torch.Tensor | None
    E_valid: torch.Tensor
    weighting: str
    e_source: str
    auto_mask_margin: torch.Tensor | None = None

    @property
    def weights_by_residual(self) -> bool:
        """Whether the variant's own weight is the epipolar one (else it is all ones)."""
        return self.weighting == "epipolar"

    def moving_scores(self, b: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per-pixel moving-object scores of item b: {name: (score (H, W) float64, NaN where no
        source is valid; any-valid (H, W) bool)}, names from MOVING_SCORES. The epipolar score
        averages the sources with a five-point E only (a frame without one has no score)."""
        valid = self.valid[b, :, 0].cpu().numpy()
        # a source without a five-point E has weight 1 everywhere: no evidence, left out
        with_E = valid & self.E_valid[b].cpu().numpy()[:, None, None]
        out = {"epipolar_weight": source_mean(self.ours_weight[b, :, 0].cpu().numpy(), with_E)}
        if self.explainability is not None:
            out["explainability_inverted"] = source_mean(
                1.0 - self.explainability[b, :, 0].cpu().numpy(), valid
            )
        return out

    def evidence(self, b: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """:meth:`moving_scores` and the auto-mask margin ("auto_mask", where computed) of item b,
        same form (the names of EVIDENCE that come from the network's warp)."""
        out = self.moving_scores(b)
        if self.auto_mask_margin is not None:
            m = self.auto_mask_margin[b, 0].cpu().numpy().astype(np.float64)
            ok = np.isfinite(m)
            out["auto_mask"] = (np.where(ok, m, np.nan), ok)
        return out

    def numpy(self, b: int = 0) -> dict[str, np.ndarray]:
        """Item b as numpy: each map (S, H, W) (warped (S, H, W, 3) in [-1, 1]), E_valid (S,)."""
        out = {
            "warped": self.warped[b].permute(0, 2, 3, 1).cpu().numpy(),
            "src_pixels": self.src_pixels[b].cpu().numpy(),
            "E_valid": self.E_valid[b].cpu().numpy(),
        }
        for name in ("photometric_error", "valid", "residual", "applied_weight", "ours_weight"):
            out[name] = getattr(self, name)[b, :, 0].cpu().numpy()
        if self.explainability is not None:
            out["explainability"] = self.explainability[b, :, 0].cpu().numpy()
        return out


def objective_for(variant: str, config: dict | None = None, has_mask: bool = True, source: str = ""):
    """The ObjectiveConfig a checkpoint of `variant` was trained with. config: the run's config
    as saved (TrainConfig.to_dict()): its resolved ``objective_config`` where it has one, else
    its ``objective`` KEY=VALUE overrides (older checkpoints: a dict of overrides); loaded by
    ``TrainConfig.from_stored``, so one that does not load raises WorkbenchError naming
    `source` (the checkpoint) and the field, never the preset in its place. No config (empty):
    the variant's preset, or None for a variant this version does not know. A mask variant
    whose pose net has no mask is scored without one (an imported SfmLearner-Pytorch pose net)."""
    from workbench.training.config import PRESETS, TrainConfig

    if config:
        cfg = TrainConfig.from_stored(
            {**config, "variant": variant}, source or "the stored config"
        ).objective_config
    elif variant in PRESETS:
        cfg = PRESETS[variant].objective_config
    else:
        return None
    if cfg.weighting == "explainability" and not has_mask:
        cfg = dataclasses.replace(cfg, weighting="none")
    return cfg


def ours_weight(residual: torch.Tensor, E_valid: torch.Tensor) -> torch.Tensor:
    """The weight ``ours`` applies to a residual: residual (B,S,1,H,W), E_valid (B,S) -> (B,S,1,H,W)
    ``exp(min(r / T, max_residual))`` with ours' T and bound, 1 where there is no E."""
    from losses.epipolar import epipolar_weight
    from losses.variants import variant_config

    ours = variant_config("ours")
    B, S = E_valid.shape
    r = residual.reshape(B * S, *residual.shape[2:])
    w, _ = epipolar_weight(r / ours.residual_temperature, E_valid.reshape(B * S).bool(), ours.max_residual)
    return w.reshape(residual.shape)


def from_objective(
    objective, batch: dict[str, Any], weighting: str, e_source: str, outputs=None
) -> Diagnostics:
    """The Diagnostics of an objective already computed on `batch` (the trainer's step: the
    recorder reads this, nothing is recomputed). weighting: that of the ObjectiveConfig it was
    computed with; e_source: where the batch's E came from (:func:`batch_e_source`); outputs:
    the ModelOutputs, whose explainability mask is shown where the variant does not use it."""
    maps = objective.maps
    explainability = maps.get("explainability")
    if explainability is None and outputs is not None and outputs.exp_masks is not None:
        explainability = outputs.exp_masks[0].detach().unsqueeze(2)  # (B, S, 1, H, W)
    E_valid = batch["E_valid"].bool()
    residual = maps["epipolar_residual"]
    margin = None
    if "tgt_img" in batch and "src_imgs" in batch:
        import torch

        from losses.automask import auto_mask_margin

        with torch.no_grad():
            margin = auto_mask_margin(
                batch["tgt_img"], batch["src_imgs"], maps["warped"], maps["valid"].bool()
            )
    return Diagnostics(
        warped=maps["warped"],
        photometric_error=maps["photometric_error"],
        valid=maps["valid"].bool(),
        src_pixels=maps["src_pixels"],
        residual=residual,
        applied_weight=maps["epipolar_weight"],
        ours_weight=ours_weight(residual, E_valid.to(residual.device)),
        explainability=explainability,
        E_valid=E_valid,
        weighting=weighting,
        e_source=e_source,
        auto_mask_margin=margin,
    )


def batch_e_source(batch: dict[str, Any], b: int = 0) -> str:
    """Where item b's E came from: the batch's ``E_source`` (an index into E_SOURCES) where the
    dataset says, else the five-point cache where it has a usable E (the trainer loads E only
    from the cache), else none."""
    code = batch.get("E_source")
    if code is not None:
        return E_SOURCES[int(code[b])]
    return "five-point cache" if bool(batch["E_valid"][b].any()) else "none"


def diagnose(ocfg, outputs, batch: dict[str, Any], e_source: str):
    """score() of `ocfg` on a batch and its ModelOutputs -> (ObjectiveOutput, Diagnostics)."""
    import torch

    from workbench.training.step import score

    with torch.no_grad():
        objective = score(ocfg, outputs, batch)
    return objective, from_objective(objective, batch, ocfg.weighting, e_source, outputs)


def snippet_batch(
    images: Sequence[np.ndarray], K: np.ndarray, E: np.ndarray, E_valid: np.ndarray, height: int, width: int
) -> dict[str, torch.Tensor]:
    """One snippet as a batch of one at the model's size.

    images: L (H0, W0, 3) uint8 RGB in temporal order, target in the middle; K: (3, 3) at
    (H0, W0); E: (S, 3, 3) five-point E (normalised coordinates: any image size); E_valid: (S,)
    -> tgt_img (1,3,h,w), src_imgs (1,S,3,h,w), K (1,3,3) at (h, w), E_ts (1,S,3,3), E_valid (1,S).
    """
    import torch

    from workbench.geometry import scale_intrinsics
    from workbench.inference import images_to_tensor

    H0, W0 = images[0].shape[:2]
    x = images_to_tensor(images, height, width)  # (L, 3, h, w)
    mid = len(images) // 2
    K_hw = scale_intrinsics(torch.as_tensor(np.asarray(K, np.float64)), width / W0, height / H0)
    E = np.nan_to_num(np.asarray(E, np.float32))
    return {
        "tgt_img": x[mid : mid + 1],
        "src_imgs": torch.cat([x[:mid], x[mid + 1 :]]).unsqueeze(0),
        "K": K_hw.float()[None],
        "E_ts": torch.from_numpy(E)[None],
        "E_valid": torch.from_numpy(np.asarray(E_valid, bool))[None],
    }


class ModelNetworks:
    """A LoadedModel's two networks in the shape training.step.forward calls (the trainer has its
    own nn.Module, training.trainer.Networks)."""

    def __init__(self, model):
        self.model = model

    def __call__(self, tgt, srcs):
        disps = self.model.depth_net(tgt)
        out = self.model.pose_net(tgt, srcs)
        return (disps, out[0], out[1]) if isinstance(out, tuple) else (disps, out, None)


def diagnose_snippet(
    model,
    images: Sequence[np.ndarray],
    K: np.ndarray,
    E: np.ndarray,
    E_valid: np.ndarray,
    e_source: str,
    ocfg=None,
    flow_residual: np.ndarray | None = None,
):
    """A loaded checkpoint (workbench.inference.LoadedModel) on one snippet: each network runs
    once. images, K, E, E_valid as :func:`snippet_batch`; ocfg: the objective to score with
    (default: the checkpoint's own, :func:`objective_for`: a stored config that does not load is
    a WorkbenchError naming the checkpoint; a variant this version does not know, saved without
    a config, is scored as 'none', so its residual maps still exist); flow_residual: (S, H0, W0) from
    :func:`snippet_flow_residual` where the caller has it (an ours-flow objective needs it; without
    it DIS runs on the fly).
    -> (ModelOutputs of the batch of one, Diagnostics)."""
    import torch

    from losses.objective import ObjectiveConfig
    from workbench.training.step import forward

    if ocfg is None:
        ocfg = objective_for(model.variant, model.config, model.has_explainability, source=str(model.path))
    batch = snippet_batch(images, K, E, E_valid, model.height, model.width)
    if ocfg is not None and ocfg.moving_evidence in ("flow", "flow+automask"):  # ours-flow
        batch["flow_residual"] = _flow_residual_batch(
            images, K, E, E_valid, model.height, model.width, flow_residual
        )
    batch = {k: v.to(model.device) for k, v in batch.items()}
    with torch.no_grad():
        outputs = forward(ModelNetworks(model), batch)
    if ocfg is None:
        ocfg = ObjectiveConfig(weighting="none", num_scales=len(outputs.disps))
    _, diag = diagnose(ocfg, outputs, batch, e_source)
    return outputs, diag


def _flow_residual_batch(
    images: Sequence[np.ndarray],
    K: np.ndarray,
    E: np.ndarray,
    E_valid: np.ndarray,
    height: int,
    width: int,
    full: np.ndarray | None = None,
):
    """ours-flow's input for one snippet, as the training batch has it: (1, S, 1, h, w) Sampson px
    of the flow under E at the model size (pixels scaled with the resize); 0 without E or flow.
    full: (S, H0, W0) at the images' size where the caller has it (:func:`snippet_flow_residual`:
    the flow cache, NaN where none); else DIS on the fly."""
    import cv2
    import torch

    from workbench import flow_kernels

    mid = len(images) // 2
    W0 = images[0].shape[1]
    srcs = [im for i, im in enumerate(images) if i != mid]
    maps = []
    for k, src in enumerate(srcs):
        r = np.zeros((height, width), np.float32)
        if E_valid[k]:
            f = full[k] if full is not None else None
            if f is None:
                f = flow_kernels.flow_epipolar_residual(
                    flow_kernels.dis_flow(images[mid], src), np.asarray(E[k]), K
                )
            r = cv2.resize(np.nan_to_num(f) * (width / W0), (width, height), interpolation=cv2.INTER_AREA)
        maps.append(r)
    return torch.from_numpy(np.stack(maps).astype(np.float32))[None, :, None]


def diagnose_prediction(
    depth: np.ndarray,
    T_src_tgt: np.ndarray,
    images: Sequence[np.ndarray],
    K: np.ndarray,
    E: np.ndarray,
    E_valid: np.ndarray,
    e_source: str,
) -> Diagnostics:
    """Predictions without networks (an SfMLearner-format folder) on one snippet, scored as a
    model without weighting at one scale, at the images' own size.

    depth: (H, W) target depth > 0; T_src_tgt: (S, 4, 4); images, K, E, E_valid as
    :func:`snippet_batch` -> Diagnostics (applied_weight all ones)."""
    import torch

    from losses.objective import ObjectiveConfig
    from workbench.training.observers import ModelOutputs

    H, W = images[0].shape[:2]
    batch = snippet_batch(images, K, E, E_valid, H, W)
    # torch.tensor copies: the depth may be a read-only memmap of the app's cache
    d = torch.tensor(np.asarray(depth, np.float32)).clamp(min=1e-6)[None, None]  # (1, 1, H, W)
    T = torch.tensor(np.asarray(T_src_tgt, np.float32))[None]  # (1, S, 4, 4)
    # no pose vector: the objective reads only the matrices
    outputs = ModelOutputs(disps=[1.0 / d], pose_vec=None, T_src_tgt=T, exp_masks=None)
    _, diag = diagnose(ObjectiveConfig(weighting="none", num_scales=1), outputs, batch, e_source)
    return diag


def snippet_score_maps(
    model,
    images: list[np.ndarray],
    K: np.ndarray,
    E: np.ndarray,
    E_valid: np.ndarray,
    e_source: str = "five-point cache",
) -> dict:
    """A loaded model (workbench.inference.LoadedModel) on one snippet -> the score maps of
    ``sfmwb eval depth --moving`` (the maps the recorder and the app show).

    images: L (H, W, 3) uint8 RGB, target in the middle; K: (3, 3) at that size; E: (S, 3, 3)
    five-point essential matrices; E_valid: (S,) bool -> {"epipolar_weight": (S, h, w) the weight
    ``ours`` would apply, "valid": (S, h, w) bool, "epipolar_valid": valid on the sources with an
    E (where the epipolar score is taken), "explainability": (S, h, w) or absent} at the model's
    input size h x w.
    """
    _, diag = diagnose_snippet(model, images, K, E, E_valid, e_source)
    maps = diag.numpy(0)
    out = {
        "epipolar_weight": maps["ours_weight"],
        "valid": maps["valid"],
        "epipolar_valid": maps["valid"] & maps["E_valid"][:, None, None],
    }
    if "explainability" in maps:
        out["explainability"] = maps["explainability"]
    return out
