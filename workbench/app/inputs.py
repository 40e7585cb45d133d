"""What `sfmwb app` was given and everything loaded before the server starts: the dataset
(an error there stops the app), each model's predictions and each recording (an error there is
reported and that input is left out)."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path

from workbench.app.cache import load_model_predictions
from workbench.app.dataset_root import Dataset, open_dataset
from workbench.app.model_sources import make_source
from workbench.app.prediction_types import ScenePredictions
from workbench.data.snippets import source_offsets
from workbench.errors import WorkbenchError

__all__ = ["AppConfig", "AppModel", "AppInputs", "load_inputs"]


@dataclasses.dataclass(frozen=True)
class AppConfig:
    """What `sfmwb app` was given."""

    data: Path
    models: tuple[tuple[str, Path], ...] = ()
    recordings: tuple[Path, ...] = ()
    evals: tuple[tuple[str, Path], ...] = ()
    """(model name, `sfmwb eval depth --json` report): that model's per-frame metrics from it."""
    host: str = "127.0.0.1"
    port: int = 8080
    snippet_length: int = 3
    stride: int = 1


@dataclasses.dataclass
class AppModel:
    """One model as the app shows it: its name, the kind of source and its predictions (not
    workbench.inference.LoadedModel, the networks a checkpoint holds)."""

    name: str
    kind: str
    path: Path
    predictions: dict[str, ScenePredictions]
    metrics_from: Path | None = None  # the eval report its per-frame metrics come from, if any

    def scene(self, name: str) -> ScenePredictions | None:
        return self.predictions.get(name)


@dataclasses.dataclass
class AppInputs:
    """Everything loaded before the server starts; `problems` lists the inputs left out."""

    dataset: Dataset
    models: list[AppModel]
    offsets: list[int]
    recordings: list = dataclasses.field(default_factory=list)
    problems: list[str] = dataclasses.field(default_factory=list)


def load_inputs(
    config: AppConfig, log: Callable[[str], None] = lambda m: print(m, file=sys.stderr), progress=None
) -> AppInputs:
    """Open the dataset (an error here stops the app) and each model and recording (an error
    there is reported and that input is left out)."""
    dataset = open_dataset(config.data)
    offsets = source_offsets(config.snippet_length, config.stride)
    inputs = AppInputs(dataset=dataset, models=[], offsets=offsets)
    names = [n for n, _ in config.models]
    if len(set(names)) != len(names):
        raise WorkbenchError(f"--model names must differ, got {names}")
    for name, path in config.models:
        try:
            source = make_source(name, path)
            for w in getattr(source, "warnings", ()):  # e.g. NaN rows in a predictions folder
                inputs.problems.append(f"model {name!r}: {w}")
                log(f"warning: {w}")
            kwargs = {} if progress is None else {"progress": progress}
            preds = load_model_predictions(source, dataset, offsets, log=log, **kwargs)
            inputs.models.append(AppModel(name, source.kind, Path(path), preds))
        except WorkbenchError as e:
            msg = f"model {name!r} left out: {e}"
            inputs.problems.append(msg)
            log(f"warning: {msg}")
    for name, path in config.evals:
        model = next((m for m in inputs.models if m.name == name), None)
        try:
            if model is None:
                raise WorkbenchError(f"no model named {name!r} (give it with --model {name}=PATH)")
            from workbench.app.eval_report import apply_eval_metrics, read_eval_metrics

            n = apply_eval_metrics(model.predictions, read_eval_metrics(Path(path), dataset))
            model.metrics_from = Path(path)
            log(f"model {name!r}: metrics of {n} frames from {path}")
        except WorkbenchError as e:
            msg = f"eval report {path} left out: {e}"
            inputs.problems.append(msg)
            log(f"warning: {msg}")
    for path in config.recordings:
        try:
            from workbench.app.recordings import load_recording

            inputs.recordings.append(load_recording(Path(path), dataset))
        except WorkbenchError as e:
            msg = f"recording {path} left out: {e}"
            inputs.problems.append(msg)
            log(f"warning: {msg}")
    return inputs
