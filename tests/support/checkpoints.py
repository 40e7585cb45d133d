"""Checkpoints of untrained networks for the tests (real files, the trainer's format)."""

from __future__ import annotations

from pathlib import Path


def random_checkpoint(
    path: Path,
    height: int = 32,
    width: int = 96,
    pose_net: str = "PoseNet",
    variant: str = "ours",
    seed: int = 0,
    step: int = 0,
    arch: dict | None = None,
) -> Path:
    """Save a checkpoint of freshly initialised networks at `path`: DispNet + `pose_net` (3 views,
    batch norm), or `arch` where given (models.arch's keys)."""
    import torch

    from models.arch import build_networks
    from workbench.training.checkpoint import make_checkpoint, save_checkpoint

    torch.manual_seed(seed)
    arch = arch or {
        "depth_net": "DispNet",
        "depth_batch_norm": True,
        "normalize_output": False,
        "pose_net": pose_net,
        "pose_batch_norm": True,
        "num_views": 3,
    }
    depth, pose = build_networks(arch)
    ckpt = make_checkpoint(
        step=step,
        variant=variant,
        config={"height": height, "width": width},
        arch=arch,
        depth_net=depth.state_dict(),
        pose_net=pose.state_dict(),
    )
    return save_checkpoint(path, ckpt)
