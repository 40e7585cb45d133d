"""Which model source a ``--model NAME=PATH`` names: a predictions folder (holds depth.npy,
:class:`~workbench.app.folder_source.PredictionsSource`), a bare predictions array ``.npy``
(:class:`~workbench.app.folder_source.PredictionsArraySource`) or a checkpoint file
(:class:`~workbench.app.checkpoint.CheckpointSource`)."""

from __future__ import annotations

from pathlib import Path

from workbench.app.checkpoint import CheckpointSource
from workbench.app.folder_source import PredictionsArraySource, PredictionsSource
from workbench.app.predictions import ModelSource
from workbench.errors import WorkbenchError

__all__ = ["parse_model_arg", "make_source"]


def parse_model_arg(text: str, option: str = "--model") -> tuple[str, Path]:
    """``NAME=PATH`` -> (name, path)."""
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise WorkbenchError(f"{option} {text!r}: expected NAME=PATH")
    return name, Path(path)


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
