"""Observer hooks of the trainer: how progress bars, logs and the Rerun recorder watch training.

The trainer calls every observer once per step with the batch, the networks' outputs and the
objective's output; observers run in the main process, on rank 0 only, and never recompute the
objective (everything they show is in what they are given). An observer that raises is
reported once and dropped; training goes on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import torch

from workbench.training.config import TrainConfig

__all__ = ["RunInfo", "StepInfo", "ModelOutputs", "TrainObserver", "BaseObserver", "run_config"]


@dataclasses.dataclass(frozen=True)
class RunInfo:
    """What an observer learns at the start: the run's typed config (its objective is
    ``config.objective_config``), where the run lives, the first step (> 0 after --resume),
    the scene names of the training set, the precision.

    ``config`` given as a plain dump (``TrainConfig.to_dict()``'s form) is typed here, once, with
    ``variant`` where the dump has none; one that does not load raises WorkbenchError naming
    the field (``TrainConfig.from_stored``), never a preset in its place."""

    config: TrainConfig
    out: str
    start_step: int
    total_steps: int
    variant: str
    scene_names: tuple[str, ...] = ()
    world_size: int = 1
    precision: str = "fp32"
    """The precision the networks run in (--precision auto resolved for the device)."""
    channels_last: bool = False
    """Whether the fine layers run channels-last (set, or measured on the device: layout_choice)."""

    def __post_init__(self) -> None:
        if isinstance(self.config, Mapping):
            typed = TrainConfig.from_stored({"variant": self.variant, **self.config}, "the run info's config")
            object.__setattr__(self, "config", typed)
        elif not isinstance(self.config, TrainConfig):
            raise TypeError(f"RunInfo.config is a TrainConfig, got {type(self.config).__name__}")


def run_config(run_info: Any) -> TrainConfig | None:
    """The typed config an observer was started with: a RunInfo's, or that of a plain run-info
    dict (``{"variant": ..., "config": {...}}``, as tools and tests pass), typed as RunInfo
    types it; None for no run info or a dict without a variant."""
    if isinstance(run_info, RunInfo):
        return run_info.config
    if isinstance(run_info, Mapping) and run_info.get("variant"):
        stored = run_info.get("config") or {}
        return TrainConfig.from_stored(
            {"variant": str(run_info["variant"]), **stored}, "the run info's config"
        )
    return None


@dataclasses.dataclass(frozen=True)
class StepInfo:
    """One optimiser step. step counts from 1; skipped: the loss was non-finite and no update
    was made; loss: the objective's total as a float (NaN/inf when skipped)."""

    step: int
    lr: float
    grad_norm: float
    step_time: float
    samples_per_s: float
    skipped: bool
    loss: float = float("nan")
    epoch: int = 0


@dataclasses.dataclass(frozen=True)
class ModelOutputs:
    """The networks' outputs of a step (the training step's with their graph; what observers get: detached).

    disps: list of 4 (B, 1, H/2^l, W/2^l); pose_vec: (B, S, 6); T_src_tgt: (B, S, 4, 4);
    exp_masks: list of 4 (B, S, H/2^l, W/2^l) or None (no explainability decoder).
    """

    disps: list[torch.Tensor]
    pose_vec: torch.Tensor
    T_src_tgt: torch.Tensor
    exp_masks: list[torch.Tensor] | None = None


@runtime_checkable
class TrainObserver(Protocol):
    def on_start(self, run_info: RunInfo) -> None: ...

    def on_step(
        self, info: StepInfo, batch: dict[str, torch.Tensor], model_out: ModelOutputs, objective: Any
    ) -> None: ...

    def on_validation(self, step: int, val_loss: float) -> None: ...

    def on_end(self) -> None: ...


class BaseObserver:
    """No-op implementations; subclass and override what you need."""

    def on_start(self, run_info: RunInfo) -> None:
        pass

    def on_step(
        self, info: StepInfo, batch: dict[str, torch.Tensor], model_out: ModelOutputs, objective: Any
    ) -> None:
        pass

    def on_validation(self, step: int, val_loss: float) -> None:
        pass

    def on_end(self) -> None:
        pass
