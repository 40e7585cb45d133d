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
) -> Path:
    """Save a step-0 checkpoint of freshly initialised DispNet + `pose_net` (3 views) at `path`."""
    import torch

    from models.arch import build_networks
    from workbench.training.checkpoint import make_checkpoint, save_checkpoint

    torch.manual_seed(seed)
    arch = {
        "depth_net": "DispNet",
        "depth_batch_norm": True,
        "normalize_output": False,
        "pose_net": pose_net,
        "pose_batch_norm": True,
        "num_views": 3,
    }
    depth, pose = build_networks(arch)
    ckpt = make_checkpoint(
        step=0,
        variant=variant,
        config={"height": height, "width": width},
        arch=arch,
        depth_net=depth.state_dict(),
        pose_net=pose.state_dict(),
    )
    return save_checkpoint(path, ckpt)
