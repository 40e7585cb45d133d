"""A training run's data: the train and val snippet datasets (workbench.data.dataset), the
resumable sampler that fixes the data order, their loaders, the val scenes whose depth scores the
held-out depth (workbench.training.heldout), and moving a batch onto the device."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from workbench.errors import WorkbenchError
from workbench.training.config import TrainConfig

__all__ = ["RunData", "make_run_data", "to_device"]


@dataclasses.dataclass
class RunData:
    """What :func:`make_run_data` builds. val_ds, val_loader: None without a val.txt;
    depth_scenes: the val scenes with depth, [] when there are none or validation scores no depth."""

    train_ds: Any
    val_ds: Any | None
    sampler: Any
    loader: torch.utils.data.DataLoader
    val_loader: torch.utils.data.DataLoader | None
    depth_scenes: list


def _essential_caches_present(data: str, split: str, length: int, stride: int) -> bool:
    """Whether every scene of the split has its five-point cache: then E is loaded for the
    diagnostics (residual maps, weight statistics) even where the loss does not use it."""
    from workbench.data.folders import list_scenes
    from workbench.fivepoint import cache_path, check_cache

    try:
        scenes = list_scenes(data, split)
    except WorkbenchError:
        return False
    # a stale cache (another version of the frames) is refused where the loss needs E; for the
    # diagnostics alone it is simply not used
    return bool(scenes) and all(
        cache_path(sc, length, stride).is_file() and check_cache(sc, length, stride) is None for sc in scenes
    )


def to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    """The batch's tensors on `device` (non-blocking to CUDA, from the loader's pinned memory)."""
    nb = device.type == "cuda"
    return {k: v.to(device, non_blocking=nb) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def make_run_data(cfg: TrainConfig, ctx: Any) -> RunData:
    """The datasets, sampler and loaders of the run `cfg` on this process (`ctx`:
    workbench.training.distributed: its rank, world size and device)."""
    from workbench.data.dataset import ResumableSampler, SnippetDataset

    needs_E = cfg.variant_spec.needs_essential
    want_gt = cfg.record is not None
    snippet = (cfg.length, cfg.stride)
    load_E = needs_E or _essential_caches_present(cfg.data, "train", *snippet)
    train_ds = SnippetDataset(
        cfg.data,
        "train",
        cfg.height,
        cfg.width,
        cfg.length,
        cfg.stride,
        augment=cfg.augment,
        scale_max=cfg.scale_max,
        scale_per_axis=cfg.scale_per_axis,
        flip=cfg.flip,
        essential=load_E,
        ground_truth=want_gt,
        seed=cfg.seed,
        # a recording shows every variant's residual: E from the GT poses where there is no cache
        essential_from_poses=want_gt,
        flow=cfg.variant_spec.needs_flow,
    )
    val_ds = None
    if (Path(cfg.data) / "val.txt").is_file():
        val_ds = SnippetDataset(
            cfg.data,
            "val",
            cfg.height,
            cfg.width,
            cfg.length,
            cfg.stride,
            augment=False,
            essential=load_E and (needs_E or _essential_caches_present(cfg.data, "val", *snippet)),
            ground_truth=False,
            seed=cfg.seed,
            flow=cfg.variant_spec.needs_flow,
        )
    sampler = ResumableSampler(len(train_ds), cfg.batch_size, cfg.seed, ctx.rank, ctx.world_size)
    depth_scenes = []
    if val_ds is not None and cfg.val_depth_frames > 0:
        from workbench.training.heldout import scenes_with_depth

        depth_scenes = scenes_with_depth(val_ds.scenes)
    loader = torch.utils.data.DataLoader(
        train_ds,
        batch_size=cfg.batch_size,
        sampler=sampler,
        num_workers=cfg.workers,
        drop_last=True,
        pin_memory=ctx.device.type == "cuda",
        persistent_workers=False,
    )
    val_loader = None
    if val_ds is not None:
        val_loader = torch.utils.data.DataLoader(
            val_ds,
            batch_size=cfg.batch_size,
            shuffle=False,
            num_workers=min(cfg.workers, 1),
            drop_last=False,
        )
    return RunData(train_ds, val_ds, sampler, loader, val_loader, depth_scenes)
