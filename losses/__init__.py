"""The SfMLearner++ objective and the SfMLearner baseline's terms, as pure functions.

Public face: ``ObjectiveConfig``, ``ObjectiveOutput``, ``compute_objective(outputs, batch, cfg)``
(``objective_of_tensors`` for the tensors themselves), ``Objective`` and the
presets ``OBJECTIVE_PRESETS`` / ``variant_config``; the terms live in ``losses.photometric``,
``losses.epipolar``, ``losses.smoothness`` and ``losses.explainability``. The names are resolved
on first use, so that ``losses.config`` and ``losses.variants`` (no torch) load without torch:
``sfmwb train --help`` builds its options from them.
"""

import importlib

_HOME = {
    "Objective": "losses.objective",
    "ObjectiveOutput": "losses.objective",
    "compute_objective": "losses.objective",
    "objective_of_tensors": "losses.objective",
    "ObjectiveConfig": "losses.config",
    "OBJECTIVE_PRESETS": "losses.variants",
    "variant_config": "losses.variants",
    "variant_names": "losses.variants",
}

__all__ = list(_HOME)


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module 'losses' has no attribute {name!r}")
    return getattr(importlib.import_module(_HOME[name]), name)
