"""A run's validation score: the objective's loss and photometric term averaged over the val
batches (through the one batch path, workbench.training.step), and the held-out depth score of
the val scenes with depth (workbench.training.heldout)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from workbench.interrupts import deferred_batches
from workbench.training.config import TrainConfig
from workbench.training.run_data import to_device
from workbench.training.step import forward, score

__all__ = ["validation_scores"]


def _photometric_total(obj: Any) -> float:
    """The sum of the objective's photometric terms over the scales (``photometric/{l}``)."""
    return float(sum(float(v) for k, v in obj.terms.items() if k.startswith("photometric/")))


def validation_scores(
    nets: Any,
    val_loader: Any,
    cfg: TrainConfig,
    autocast: Callable[[], Any],
    objective_fn: Callable[..., Any],
    device: torch.device,
    depth_scenes: Sequence[Any] = (),
) -> dict[str, float]:
    """{"loss", "photometric"}: per-sample means over the first cfg.val_batches val batches (all
    when 0), and ``depth_<metric>`` of the held-out depth score where `depth_scenes` is not empty.
    `nets` (workbench.training.trainer.Networks) are scored in eval mode and left in train mode."""
    nets.eval()
    total, photo, n = 0.0, 0.0, 0
    with torch.no_grad():
        for i, vb in enumerate(deferred_batches(val_loader)):
            if cfg.val_batches and i >= cfg.val_batches:
                break
            vb = to_device(vb, device)
            obj = score(cfg.objective_config, forward(nets, vb, autocast), vb, objective_fn)
            bsz = vb["tgt_img"].shape[0]
            total += float(obj.total) * bsz
            photo += _photometric_total(obj) * bsz
            n += bsz
    result = {"loss": total / max(n, 1), "photometric": photo / max(n, 1)}
    if depth_scenes:
        from workbench.training.heldout import heldout_depth_score

        scored = heldout_depth_score(
            nets.depth_net,
            depth_scenes,
            cfg.height,
            cfg.width,
            device,
            max_frames=cfg.val_depth_frames,
        )
        result.update({f"depth_{k}": v for k, v in scored.items()})
    nets.train()
    return result
