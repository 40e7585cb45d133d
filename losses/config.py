"""The objective's typed configuration, without torch (``sfmwb train`` builds its options from it).

``ObjectiveConfig`` says what ``losses.objective.compute_objective`` computes; the presets by name
are ``losses.variants.OBJECTIVE_PRESETS``. A run's is
``workbench.training.config.TrainConfig.objective_config``: complete, nested in the run's config
(its variant's preset with the run's overrides, made once when the TrainConfig is), dumped with it
to config.json and loaded back by ``TrainConfig.from_dict``.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Literal

from workbench.cli_types import Number, finite_float, int_range

__all__ = ["ObjectiveConfig", "DEFAULT_MAX_RESIDUAL", "objective_field_help"]

DEFAULT_MAX_RESIDUAL = 5.0
"""The paper's bound on the epipolar residual before exp: weights <= e^5."""


def _f(default: Any, help: str, type: Number | None = None) -> Any:
    """A field with its help and, for a number, its range as a workbench.cli_types validator:
    the `sfmwb train` option's argparse type and the check of ``__post_init__``."""
    metadata = {"help": help} if type is None else {"help": help, "type": type}
    return dataclasses.field(default=default, metadata=metadata)


_WEIGHT = finite_float(0.0)  # a term's weight: 0 turns it off
_POSITIVE = finite_float(0.0, min_inclusive=False)


@dataclasses.dataclass(frozen=True)
class ObjectiveConfig:
    """What the objective computes; presets in ``losses.variants.OBJECTIVE_PRESETS``. Each field's help
    (``metadata["help"]``) is also its ``sfmwb train`` option's help (``--max-residual``)."""

    weighting: Literal["epipolar", "explainability", "none"] = _f(
        "epipolar",
        "How each pixel's photometric error is weighted: exp(epipolar residual) (the paper), SfMLearner's "
        "explainability mask, or not at all.",
    )
    smoothness: Literal["edge_aware", "second_order"] = _f(
        "edge_aware",
        "Edge-aware first order on inverse depth (eq. 5) or SfMLearner's second order on disparity.",
    )
    smooth_weight: float = _f(
        0.2, "lambda_smooth at scale 0; scale l uses smooth_weight / smooth_decay^l.", _WEIGHT
    )
    normalize_disp: bool = _f(
        True,
        "Unit-mean inverse depth. Applied by the DispNet (the trainer builds it with ``normalize_output = "
        "normalize_disp``); the objective takes disparities as given.",
    )
    normalized_disp_mean: float = _f(
        1.0,
        "With normalize_disp: the mean each inverse-depth map is normalised to (the paper: 1). The pose "
        "net's output is scaled by 0.01 (SfMLearner), so the mean sets which translation scale the pose net "
        "must reach: SfMLearner's unnormalised disparity starts at 10 * sigmoid(0) = 5.",
        _POSITIVE,
    )
    exp_weight: float = _f(
        0.2, "Weight of the explainability regulariser at every scale ('explainability' only).", _WEIGHT
    )
    residual: Literal["algebraic", "sampson", "sampson_px"] = _f(
        "algebraic",
        "Epipolar residual: the paper's algebraic |p~_s^T E p~_t|, or the Sampson distance in normalised "
        "units or in pixels of the scale (extensions).",
    )
    max_residual: float = _f(
        DEFAULT_MAX_RESIDUAL,
        "Bound on r / residual_temperature before exp (weight <= exp(max_residual)); see losses.epipolar.",
        _POSITIVE,
    )
    residual_temperature: float = _f(
        1.0,
        "w = exp(min(r / T, max_residual)): T < 1 sharpens a residual that is small in its units.",
        _POSITIVE,
    )
    weight_norm: Literal["none", "mean"] = _f(
        "none", "'mean': divide the epipolar weight by its (detached) mean over each image's valid pixels."
    )
    source_reduction: Literal["sum", "mean", "min"] = _f(
        "sum",
        "Photometric term over the source views: summed (eq. 3, SfMLearner-TF and -Pytorch), averaged, or "
        "'min': per target pixel the smallest weighted error among the sources whose warp is valid there "
        "(monodepth2's per-pixel minimum reprojection; pixels with no valid source take no part), then "
        "the mean over pixels. A minimum has about 1/S of a sum's magnitude (S sources), so smooth_weight "
        "weighs about S times more against it.",
    )
    photometric_mean: Literal["valid", "all"] = _f(
        "valid",
        "Per-source mean over valid pixels, or over all pixels with invalid ones as 0 (SfmLearner-Pytorch).",
    )
    smooth_target: Literal["disparity", "depth"] = _f(
        "disparity",
        "What the smoothness is applied to: the (normalised) disparity, or the depth 1/disparity.",
    )
    smooth_decay: float = _f(
        2.0,
        "Scale l's smoothness weight is smooth_weight / smooth_decay^l (SfmLearner-Pytorch: 2.3).",
        _POSITIVE,
    )
    moving_evidence: Literal["none", "flow", "automask", "flow+automask"] = _f(
        "none",
        "ours-flow: turn the photometric weight of moving pixels down. 'flow': times exp(-r_flow / "
        "flow_tau_px), r_flow the Sampson distance (px, scale 0) of the pixel's DIS flow correspondence to "
        "the five-point epipolar line (batch key flow_residual, from `sfmwb flow`); 'automask': times 0 "
        "where the unwarped sources match the target at least as well as the warps (monodepth2's "
        "auto-mask: objects moving with the camera, a still camera); or both.",
    )
    flow_tau_px: float = _f(
        1.0,
        "With moving_evidence 'flow': the residual (px) at which a pixel's weight falls to 1/e.",
        _POSITIVE,
    )
    num_scales: int = _f(4, "Scales of the disparity pyramid the objective expects.", int_range(1, 6))
    coarse_intrinsics: Literal["half_pixel", "scaled"] = _f(
        "half_pixel",
        "K of the coarse loss scales: 'half_pixel' is the K of the area-downsampled images (cx' = "
        "(cx + 0.5) / 2^l - 0.5); 'scaled' divides K's first two rows by 2^l, principal point "
        "included, as SfmLearner-Pytorch does (off by up to 0.44 px of scale 3).",
    )
    padding_mode: Literal["zeros", "border"] = _f(
        "zeros", "grid_sample padding for the warp (invalid pixels are excluded either way)."
    )

    def __post_init__(self):
        hints = typing.get_type_hints(ObjectiveConfig)
        for f in dataclasses.fields(self):
            allowed = typing.get_args(hints[f.name]) if typing.get_origin(hints[f.name]) is Literal else ()
            if allowed and getattr(self, f.name) not in allowed:
                raise ValueError(
                    f"ObjectiveConfig.{f.name} must be one of {allowed}, got {getattr(self, f.name)!r}"
                )
        for f in dataclasses.fields(self):  # a KEY=VALUE of the wrong type names both
            value, hint = getattr(self, f.name), hints[f.name]
            if hint in (int, float) and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise ValueError(f"{f.name}={value!r}: must be {'an integer' if hint is int else 'a number'}")
            if hint is int and not isinstance(value, int):
                raise ValueError(f"{f.name}={value!r}: must be an integer")
            if hint is float and not math.isfinite(value):
                raise ValueError(f"{f.name}={value!r}: must be a finite number")
            if hint is bool and not isinstance(value, bool):
                raise ValueError(f"{f.name}={value!r}: must be true or false")
        for f in dataclasses.fields(self):  # the ranges: the validators of the train options
            check = f.metadata.get("type")
            if check is not None and (problem := check.problem(getattr(self, f.name))):
                raise ValueError(f"ObjectiveConfig.{f.name} {problem}")

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def objective_field_help() -> dict[str, str]:
    """Field name -> help text of every ObjectiveConfig field."""
    return {f.name: f.metadata["help"] for f in dataclasses.fields(ObjectiveConfig)}
