"""The objective presets by name: the five rows of the paper's ablation (method.md section 3,
Table 3 of the paper), the paper's exact form, and SfmLearner-Pytorch's shipped recipe.

| name                   | weighting      | smoothness                 | unit-mean | mask     | BN* |
|------------------------|----------------|----------------------------|-----------|----------|-----|
| ``sfmlearner``         | explainability | 2nd order, disp, 0.5/2^l   | no        | reg. 0.2 | no  |
| ``sfmlearner-noexp``   | none           | 2nd order, disp, 0.5/2^l   | no        | no       | no  |
| ``epi-only``           | epipolar       | edge-aware 1st, 0.2/2^l    | no        | no       | no  |
| ``norm-only``          | none           | edge-aware 1st, 0.2/2^l    | yes       | no       | no  |
| ``ours``               | epipolar       | edge-aware 1st, 0.2/2^l    | yes       | no       | no  |
| ``ours-paper``         | epipolar       | edge-aware 1st, 0.2/2^l    | yes       | no       | yes |
| ``sfmlearner-pytorch`` | explainability | 2nd order, DEPTH, 0.1/2.3^l | no       | reg. 0.2 | no  |
| ``ours-flow``          | epipolar x moving evidence | edge-aware 1st, 0.2/2^l | yes | no   | no  |

These are the objectives; a whole preset (objective plus the training settings in which a
variant differs) is ``workbench.training.config.PRESETS``. *batch norm lives there, not in the
objective: ``ours-paper``'s preset turns it on. ``ours-paper`` is the paper as written (batch
norm on every non-output layer of both nets); ``ours`` is the same objective on SfMLearner's
networks without batch norm, the smallest change that makes it learn at least as fast as
``sfmlearner-pytorch`` at batch 4 (docs/results.md section 1a).

``sfmlearner`` is SfMLearner-TF's recipe, the baseline the paper compared against.
``sfmlearner-pytorch`` is SfmLearner-Pytorch's README recipe (``train.py -m 0.2 -s 0.1``; not in
the paper): smoothness on depth = 1/disparity, its weight divided by 2.3 per scale, and the
photometric mean over all pixels with the invalid ones counted as 0. Every preset sums the
photometric term over the source views (eq. 3).

``ours-flow`` is ``ours`` with the paper's stated intent carried out ("give moving objects a lower
weight", which exp(r) of the network's own warp does not do: docs/results.md), from the dense
flow (evidence that does not depend on the networks) and monodepth2's auto-mask: the
photometric weight of a pixel and source is

    w = exp(min(r, 5)) * exp(-r_flow / 1 px) * [not auto-masked]

with r the paper's algebraic residual of the warp, r_flow the Sampson distance in pixels of the
pixel's DIS optical-flow correspondence to the five-point epipolar line (``sfmwb flow``; 0 where
the pair has no E), and the auto-mask of monodepth2 (the pixel is left out where the unwarped
sources match the target at least as well as the warps: objects moving with the camera, a
camera standing still). Both factors are computed without gradient; at scale l the flow factor
is area-downsampled and the auto-mask recomputed from that scale's images.
"""

from __future__ import annotations

import dataclasses

from losses.config import ObjectiveConfig
from workbench.errors import WorkbenchError

__all__ = ["OBJECTIVE_PRESETS", "variant_config", "variant_names"]

OBJECTIVE_PRESETS: dict[str, ObjectiveConfig] = {
    "ours": ObjectiveConfig(
        weighting="epipolar", smoothness="edge_aware", smooth_weight=0.2, normalize_disp=True
    ),
    "ours-paper": ObjectiveConfig(
        weighting="epipolar", smoothness="edge_aware", smooth_weight=0.2, normalize_disp=True
    ),
    "epi-only": ObjectiveConfig(
        weighting="epipolar", smoothness="edge_aware", smooth_weight=0.2, normalize_disp=False
    ),
    "norm-only": ObjectiveConfig(
        weighting="none", smoothness="edge_aware", smooth_weight=0.2, normalize_disp=True
    ),
    "sfmlearner-noexp": ObjectiveConfig(
        weighting="none", smoothness="second_order", smooth_weight=0.5, normalize_disp=False
    ),
    "sfmlearner": ObjectiveConfig(
        weighting="explainability",
        smoothness="second_order",
        smooth_weight=0.5,
        normalize_disp=False,
        exp_weight=0.2,
    ),
    "sfmlearner-pytorch": ObjectiveConfig(
        weighting="explainability",
        smoothness="second_order",
        smooth_target="depth",
        smooth_weight=0.1,
        smooth_decay=2.3,
        normalize_disp=False,
        exp_weight=0.2,
        photometric_mean="all",
    ),
    "ours-flow": ObjectiveConfig(
        weighting="epipolar",
        smoothness="edge_aware",
        smooth_weight=0.2,
        normalize_disp=True,
        moving_evidence="flow+automask",
        flow_tau_px=1.0,
    ),
}


def variant_names() -> list[str]:
    return list(OBJECTIVE_PRESETS)


def variant_config(name: str, **overrides) -> ObjectiveConfig:
    """The preset `name`, with fields replaced by `overrides` (e.g. ``residual="sampson"``)."""
    if name not in OBJECTIVE_PRESETS:
        raise WorkbenchError(f"unknown variant {name!r}; choose one of {', '.join(OBJECTIVE_PRESETS)}")
    fields = {f.name for f in dataclasses.fields(ObjectiveConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise WorkbenchError(f"unknown objective option(s) {unknown}; known: {sorted(fields)}")
    return dataclasses.replace(OBJECTIVE_PRESETS[name], **overrides)
