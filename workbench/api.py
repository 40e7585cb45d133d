"""The Python face of ``sfmwb`` for notebooks and scripts: the typed configs the command line
builds, handed to the same runs, with the reports returned instead of printed.

    from workbench import api

    cfg = api.TrainConfig.preset("ours", data="kitchen", out="runs/k", steps=200, height=96, width=128)
    result = api.train(cfg)                       # sfmwb train kitchen --out runs/k --variant ours ...
    report = api.evaluate_depth(api.EvalDepthConfig(data="kitchen", split="val",
                                                    checkpoint=str(result.out / "best.pt")))
    ev = api.diagnose_scene_snippet("kitchen/heldout_p0", 10, model=result.out / "best.pt")

- :func:`train`: ``sfmwb train`` (``workbench.training.trainer.train``, with the recording the
  config asks for) -> ``TrainResult``; the run folder is the command's (DEVELOPERS.md,
  "Training run").
- :func:`evaluate_depth`, :func:`evaluate_pose`: ``sfmwb eval depth|pose`` (``run_depth`` /
  ``run_pose`` of ``workbench.evaluation``) -> the JSON report as a dict of plain Python values
  (NaN as None), the same dict ``--json`` writes, and written there too where ``cfg.json`` is set.
- :func:`diagnose_scene_snippet`: the evidence of one snippet (``workbench.diagnostics``), taking
  a scene folder and a checkpoint path as well as loaded ones.
- :func:`load_train_config`, :func:`load_eval_config`: a TOML or JSON config file, as
  ``--config`` reads it (``--print-config`` writes one; ``cfg.to_toml()`` does too for a
  TrainConfig).

Every call checks what ``sfmwb`` checks before it runs: no output (``out``, ``json``,
``record``, ``ply``) is one of the config's inputs or lies among an input folder's own files
(``workbench.output_paths``). Faults are ``WorkbenchError``, one line naming the file and what is
wrong.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar

from workbench.cli_types import PathType
from workbench.config_files import check_fields, read_config_file
from workbench.data.folders import SceneData, load_scene
from workbench.data.snippets import source_offsets
from workbench.diagnostics.evidence import Prediction, SnippetEvidence
from workbench.diagnostics.evidence import diagnose_scene_snippet as _diagnose
from workbench.errors import WorkbenchError
from workbench.evaluation.config import EvalDepthConfig, EvalPoseConfig
from workbench.evaluation.report import clean_json, write_report
from workbench.inference import LoadedModel, load_model
from workbench.output_paths import OUTPUT_DESTS, refuse_outputs_among_inputs
from workbench.training.config import PRESETS, TrainConfig
from workbench.training.trainer import TrainResult

__all__ = [
    "TrainConfig",
    "PRESETS",
    "EvalDepthConfig",
    "EvalPoseConfig",
    "TrainResult",
    "SnippetEvidence",
    "Prediction",
    "SceneData",
    "LoadedModel",
    "load_train_config",
    "load_eval_config",
    "train",
    "evaluate_depth",
    "evaluate_pose",
    "diagnose_scene_snippet",
    "load_scene",
    "load_model",
]

_T = TypeVar("_T")

EVAL_CONFIGS: dict[str, type] = {"depth": EvalDepthConfig, "pose": EvalPoseConfig}
"""``sfmwb eval WHAT`` -> the config class of WHAT."""


# --------------------------------------------------------------------------------------------
# config files
# --------------------------------------------------------------------------------------------


def load_train_config(
    path: str | Path, *, data: str | Path | None = None, out: str | Path | None = None
) -> TrainConfig:
    """The TrainConfig of a TOML or JSON config file, as ``sfmwb train DATA --out RUN --config
    FILE`` resolves it with no other option: the file's fields over the variant's preset, its
    ``[objective_config]`` over the variant's objective, ``init`` made absolute. `data`, `out`:
    the command line's DATA and RUN (None keeps the file's). Raises WorkbenchError
    ``FILE: ...`` where the file cannot be read or a field does not fit."""
    cfg = _from_file(path, lambda: TrainConfig.from_file(path))
    changes = {name: str(v) for name, v in (("data", data), ("out", out)) if v is not None}
    return cfg.replace(**changes).with_absolute_init()


def load_eval_config(
    path: str | Path, what: Literal["depth", "pose"] = "depth"
) -> EvalDepthConfig | EvalPoseConfig:
    """The EvalDepthConfig (`what` "depth") or EvalPoseConfig ("pose") of a TOML or JSON config
    file, as ``sfmwb eval WHAT --config FILE`` resolves it with no other option (the fields it
    leaves out take their defaults). Raises WorkbenchError ``FILE: ...`` where the file cannot be
    read, a field does not fit, or the fields do not make a run (e.g. no ``data``)."""
    if what not in EVAL_CONFIGS:
        raise WorkbenchError(f"{path}: an evaluation is one of {', '.join(EVAL_CONFIGS)}, not {what!r}")
    cls = EVAL_CONFIGS[what]
    return _from_file(path, lambda: cls(**check_fields(cls, read_config_file(path), path)))


def _from_file(path: str | Path, make: Callable[[], _T]) -> _T:
    """make(), with a WorkbenchError that does not name `path` (a combination of fields the
    config refuses) prefixed by it."""
    try:
        return make()
    except WorkbenchError as e:
        message = str(e)
        raise WorkbenchError(message if message.startswith(str(path)) else f"{path}: {message}") from None


# --------------------------------------------------------------------------------------------
# runs
# --------------------------------------------------------------------------------------------


def train(cfg: TrainConfig, *, resume: bool = False, observers: Sequence[Any] = ()) -> TrainResult:
    """Train the run `cfg` (continue ``cfg.out``/last.pt exactly with `resume`), as ``sfmwb
    train``: the run folder gets config.json, metrics.jsonl, last.pt and best.pt; with
    ``cfg.record`` the Rerun recording too. observers: more ``training.observers`` hooks
    (``on_start``, ``on_step``, ``on_validation``, ``on_end``). -> TrainResult: ``step`` reached,
    ``last_loss``, ``best_val_loss`` (None without validation), ``out`` (the run folder).

    A run whose every save was refused (non-finite weights) returns with no last.pt in ``out``.
    Ctrl-C (KeyboardInterrupt) ends the step, saves last.pt and raises. Raises WorkbenchError
    before anything is written where the settings, the data or the run folder do not fit."""
    from workbench.training.trainer import train as run_training

    _refuse_outputs_among_inputs(cfg)
    recording = []
    if cfg.record:  # checked now (a bad target fails in seconds), opened when training starts
        from workbench.recording.training import RecordingObserver

        recording.append(RecordingObserver.for_config(cfg))
    return run_training(cfg, resume=resume, observers=[*recording, *observers])


def evaluate_depth(cfg: EvalDepthConfig) -> dict[str, Any]:
    """The depth evaluation `cfg`, as ``sfmwb eval depth``: the report (keys: DEVELOPERS.md,
    "Reports": ``abs_rel`` ... ``a3`` under the first cap, ``caps``, ``images``, ``protocol``;
    ``moving`` and ``pointclouds`` where asked) as plain Python values, NaN as None, the dict
    ``--json`` writes; written to ``cfg.json`` where set, PLY files under ``cfg.ply``, the
    recording at ``cfg.record``."""
    from workbench.evaluation.run_depth import run_depth

    return _evaluate(cfg, run_depth)


def evaluate_pose(cfg: EvalPoseConfig) -> dict[str, Any]:
    """The pose evaluation `cfg`, as ``sfmwb eval pose``: the report (``ate_mean``, ``ate_std``,
    ``ate_rmse_mean``, ``atde_*``, ``n_snippets``, ``snippets``, per pair against the true
    baseline; ``n_missing_files`` where snippet files were missing) as plain Python values, NaN
    as None; written to ``cfg.json`` where set."""
    from workbench.evaluation.run_pose import run_pose

    return _evaluate(cfg, run_pose)


def _evaluate(cfg: Any, run: Callable[[Any], dict]) -> dict[str, Any]:
    _refuse_outputs_among_inputs(cfg)
    report = clean_json(run(cfg))
    if cfg.json:
        write_report(cfg.json, report)
    return report


def diagnose_scene_snippet(
    scene: str | Path | SceneData,
    t: int,
    *,
    model: str | Path | LoadedModel | None = None,
    prediction: Prediction | None = None,
    offsets: Sequence[int] | None = None,
    length: int = 3,
    stride: int = 1,
    device: str | None = None,
) -> SnippetEvidence:
    """The evidence of target frame `t` of `scene` (a scene folder, or its SceneData):
    ``workbench.diagnostics.diagnose_scene_snippet`` with the model loaded and the offsets made.

    model: a checkpoint path (loaded on `device`, default cuda where available) or a LoadedModel
    (``load_model``: load once, diagnose many frames); prediction: depth and poses without
    networks instead. offsets: the sources relative to `t`; default the snippet of the model's
    length (else `length`) at `stride`, e.g. [-1, 1].

    -> SnippetEvidence: ``E`` (S, 3, 3), ``e_source``, ``flow_residual`` (S, H0, W0) Sampson px,
    ``motion`` / ``classes`` where the scene has them; with a model ``outputs`` and
    ``diagnostics`` (its warp, errors, weights); ``evidence()`` {name: (score, ok)} and
    ``aucs(name)``. Raises WorkbenchError where `t` has no full snippet or a file does not read."""
    if not isinstance(scene, SceneData):
        scene = load_scene(scene)
    if model is not None and not isinstance(model, LoadedModel):
        model = load_model(model, device)
    if offsets is None:
        offsets = source_offsets(model.num_views if model is not None else length, stride)
    return _diagnose(scene, t, offsets, model=model, prediction=prediction)


def _refuse_outputs_among_inputs(cfg: Any) -> None:
    """What ``sfmwb`` checks of every command line (``output_paths.check_command_outputs``), for
    a config: its output fields (those named in ``OUTPUT_DESTS``) against its input paths
    (``data`` and the fields typed as paths). WorkbenchError naming both fields."""
    outputs: dict[str, str] = {}
    inputs: dict[str, str] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if not isinstance(value, str) or not value:
            continue
        name = f"{type(cfg).__name__}.{f.name}"
        if f.name in OUTPUT_DESTS:
            outputs[name] = value
        elif f.name == "data" or isinstance(f.metadata.get("type"), PathType):
            inputs[name] = value
    refuse_outputs_among_inputs(outputs, inputs)
