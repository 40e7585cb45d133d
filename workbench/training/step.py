"""One path from a batch to its objective, and the optimiser step the trainer takes.

    outputs = forward(nets, batch, autocast)          # ModelOutputs: disps, pose_vec, T_src_tgt, masks
    objective = score(ocfg, outputs, batch)            # ObjectiveOutput: total, terms, maps
    result = TrainStep(nets, opt, ocfg, ...)(batch)    # forward, score, backward, Adam; or a skip

The trainer's step and validation, and benchmarks/train_step.py, all go through these, so the
objective is called with its nine arguments in one place (:func:`score`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from typing import Any

import torch
import torch.nn as nn

from workbench.training.observers import ModelOutputs

__all__ = ["forward", "score", "StepResult", "TrainStep", "NonFiniteObjective"]


def forward(
    nets: nn.Module, batch: dict[str, torch.Tensor], autocast: Callable[[], Any] = nullcontext
) -> ModelOutputs:
    """The networks on a batch (``tgt_img`` (B,3,H,W), ``src_imgs`` (B,S,3,H,W)), outputs in fp32.

    -> ModelOutputs(disps: 4 x (B,1,H/2^l,W/2^l), pose_vec (B,S,6), T_src_tgt (B,S,4,4),
    exp_masks: 4 x (B,S,H/2^l,W/2^l) or None). Gradients flow unless called under no_grad.
    """
    from workbench.geometry import pose_vec_to_mat

    with autocast():
        disps, pose_vec, masks = nets(batch["tgt_img"], batch["src_imgs"])
    disps = [d.float() for d in disps]
    pose_vec = pose_vec.float()
    masks = None if masks is None else [m.float() for m in masks]
    return ModelOutputs(disps=disps, pose_vec=pose_vec, T_src_tgt=pose_vec_to_mat(pose_vec), exp_masks=masks)


def score(
    ocfg: Any, outputs: ModelOutputs, batch: dict[str, torch.Tensor], objective_fn: Callable | None = None
):
    """The objective of `ocfg` (losses.objective.ObjectiveConfig) on a batch and its outputs
    -> ObjectiveOutput. `objective_fn(outputs, batch, ocfg)` defaults to
    losses.objective.compute_objective."""
    if objective_fn is None:
        from losses.objective import compute_objective as objective_fn
    return objective_fn(outputs, batch, ocfg)


class NonFiniteObjective:
    """Stands in for the ObjectiveOutput of a step whose network outputs were not finite."""

    total = torch.tensor(float("nan"))
    terms: dict = {}
    maps: dict = {}


def _all_finite(tensors: Sequence[torch.Tensor]) -> bool:
    return all(bool(torch.isfinite(t.detach()).all()) for t in tensors)


@dataclasses.dataclass
class StepResult:
    outputs: ModelOutputs
    objective: Any
    loss: float
    grad_norm: float
    finite: bool
    """False: the step was skipped (non-finite loss or gradient); weights and buffers unchanged."""


class TrainStep:
    """The trainer's optimiser step: forward, objective, backward, Adam.

    A non-finite loss or gradient skips the step and leaves every parameter and buffer as it
    was (the training-mode forward updates batch norm's running statistics, which would carry
    NaN into the next checkpoint). `all_true(flag)` agrees a flag across processes (DDP).
    """

    def __init__(
        self,
        model: nn.Module,
        nets: nn.Module,
        optimizer: torch.optim.Optimizer,
        ocfg: Any,
        autocast: Callable[[], Any] = nullcontext,
        objective_fn: Callable | None = None,
        all_true: Callable[[bool], bool] = bool,
    ):
        self.model, self.opt, self.ocfg = model, optimizer, ocfg
        self.autocast, self.objective_fn, self.all_true = autocast, objective_fn, all_true
        self.params = [p for p in nets.parameters() if p.requires_grad]
        self.buffers = [b for b in nets.buffers() if b is not None]

    def __call__(self, batch: dict[str, torch.Tensor]) -> StepResult:
        saved_buffers = [b.detach().clone() for b in self.buffers]
        outputs = forward(self.model, batch, self.autocast)
        try:
            obj = score(self.ocfg, outputs, batch, self.objective_fn)
            loss = float(obj.total.detach())
        except RuntimeError:
            # a loss term that refuses NaN input (binary cross-entropy of the explainability
            # mask): a non-finite step like any other
            if _all_finite([*outputs.disps, outputs.pose_vec, *(outputs.exp_masks or [])]):
                raise
            obj, loss = NonFiniteObjective(), float("nan")
        finite = self.all_true(math.isfinite(loss))
        grad_norm = float("nan")
        if finite:
            self.opt.zero_grad(set_to_none=True)
            obj.total.backward()
            grad_norm = float(torch.nn.utils.clip_grad_norm_(self.params, float("inf")))
            finite = self.all_true(math.isfinite(grad_norm))
            if finite:
                self.opt.step()
        if not finite:
            with torch.no_grad():
                for b, old in zip(self.buffers, saved_buffers, strict=True):
                    b.copy_(old)
            self.opt.zero_grad(set_to_none=True)
        return StepResult(outputs, obj, loss, grad_norm, finite)
