"""The SfMLearner++ objective and the SfMLearner baseline's terms, as pure functions.

Public face: ``ObjectiveConfig``, ``ObjectiveOutput``, ``compute_objective``, ``Objective`` and the
presets ``VARIANTS`` / ``variant_config``; the terms live in ``losses.photometric``,
``losses.epipolar``, ``losses.smoothness`` and ``losses.explainability``.
"""

from losses.objective import Objective, ObjectiveConfig, ObjectiveOutput, compute_objective
from losses.variants import VARIANTS, variant_config, variant_names

__all__ = [
    "Objective",
    "ObjectiveConfig",
    "ObjectiveOutput",
    "compute_objective",
    "VARIANTS",
    "variant_config",
    "variant_names",
]
