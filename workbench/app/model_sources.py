"""Which model source the PATH of a ``--model NAME=PATH`` names (the split:
``workbench.named_paths``): a predictions folder (holds depth.npy,
:class:`~workbench.app.folder_source.PredictionsSource`), a bare predictions array ``.npy``
(:class:`~workbench.app.folder_source.PredictionsArraySource`) or a checkpoint file
(:class:`~workbench.app.checkpoint_source.CheckpointSource`)."""

from __future__ import annotations

from pathlib import Path

from workbench.app.checkpoint_source import CheckpointSource
from workbench.app.folder_source import PredictionsArraySource, PredictionsSource
from workbench.app.prediction_types import ModelSource
from workbench.errors import WorkbenchError

__all__ = ["make_source"]


def make_source(name: str, path: Path) -> ModelSource:
    """A predictions folder (holds depth.npy), a bare predictions array (.npy) or a checkpoint file."""
    path = Path(path)
    if path.is_dir():
        return PredictionsSource(name, path)
    if path.is_file() and path.suffix.lower() == ".npy":
        return PredictionsArraySource(name, path)
    if path.is_file():
        return CheckpointSource(name, path)
    raise WorkbenchError(
        f"{path}: model {name!r} not found (give a checkpoint file, a predictions folder or a .npy array)"
    )
