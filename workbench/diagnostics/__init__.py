"""THE evidence of any checkpoint (or predictions) on a snippet: eval, the recorder, the app and
the figure scripts read it here, and none of them assembles it.

- :mod:`~workbench.diagnostics.evidence`: ``diagnose_scene_snippet(scene, t, offsets, *,
  model=None, prediction=None) -> SnippetEvidence``, the whole chain for a frame of a scene
  (E -> flow -> the model's maps -> motion classes -> AUC), the objective and the evidence
  given the same E and flow.
- :mod:`~workbench.diagnostics.maps`: the :class:`Diagnostics` maps of a batch (the objective's
  own, plus what every variant shows), ``diagnose_snippet``, ``diagnose_prediction``,
  ``from_objective`` (the recorder's view of a training step), ``objective_for``.
- :mod:`~workbench.diagnostics.sources`: a snippet's E, flow-epipolar residual and motion
  classes, with their caches (formats: ``workbench.data.caches``).
- :mod:`~workbench.diagnostics.moving`: ROC, AUC per frame, pooled and per motion class.
"""

from workbench.diagnostics import maps
from workbench.diagnostics.evidence import Prediction, SnippetEvidence, diagnose_scene_snippet
from workbench.diagnostics.maps import (  # noqa: F401 (re-exported: maps.__all__)
    EVIDENCE,
    MOVING_SCORES,
    Diagnostics,
    ModelNetworks,
    batch_e_source,
    diagnose,
    diagnose_prediction,
    diagnose_snippet,
    from_objective,
    objective_for,
    ours_weight,
    snippet_batch,
    snippet_score_maps,
)
from workbench.diagnostics.moving import frame_aucs
from workbench.diagnostics.sources import (
    E_SOURCES,
    FLOW_SOURCES,
    MOTION_CLASSES,
    snippet_essential,
    snippet_flow_residual,
    snippet_motion_classes,
)

__all__ = [
    *maps.__all__,  # the maps of a batch, every name of maps' own face
    "Prediction",
    "SnippetEvidence",
    "diagnose_scene_snippet",
    "frame_aucs",
    "E_SOURCES",
    "FLOW_SOURCES",
    "MOTION_CLASSES",
    "snippet_essential",
    "snippet_flow_residual",
    "snippet_motion_classes",
]
