"""The five variants of the paper's ablation (method.md section 3, Table 3 of the paper), by name.

| name               | weighting      | smoothness                  | unit-mean disp | explainability |
|--------------------|----------------|-----------------------------|----------------|----------------|
| ``sfmlearner``       | explainability | 2nd order on disp, 0.5/2^l  | no             | reg. 0.2       |
| ``sfmlearner-noexp`` | none           | 2nd order on disp, 0.5/2^l  | no             | no             |
| ``epi-only``         | epipolar       | edge-aware 1st, 0.2/2^l     | no             | no             |
| ``norm-only``        | none           | edge-aware 1st, 0.2/2^l     | yes            | no             |
| ``ours``             | epipolar       | edge-aware 1st, 0.2/2^l     | yes            | no             |
"""

from __future__ import annotations

import dataclasses

from losses.objective import ObjectiveConfig
from workbench.errors import WorkbenchError

__all__ = ["VARIANTS", "variant_config", "variant_names"]

VARIANTS: dict[str, ObjectiveConfig] = {
    "ours": ObjectiveConfig(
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
}


def variant_names() -> list[str]:
    return list(VARIANTS)


def variant_config(name: str, **overrides) -> ObjectiveConfig:
    """The preset `name`, with fields replaced by `overrides` (e.g. ``residual="sampson"``)."""
    if name not in VARIANTS:
        raise WorkbenchError(f"unknown variant {name!r}; choose one of {', '.join(VARIANTS)}")
    fields = {f.name for f in dataclasses.fields(ObjectiveConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise WorkbenchError(f"unknown objective option(s) {unknown}; known: {sorted(fields)}")
    return dataclasses.replace(VARIANTS[name], **overrides)
