"""SfmLearner-Pytorch's checkpoint files as an sfmwb checkpoint (`sfmwb import-checkpoint`,
workbench.study.reference's runs): its networks, read and checked by
models.sfmlearner_import, wrapped in this project's checkpoint format with the config that
evaluation needs (variant, views, the image size it was trained at)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models.sfmlearner_import import read_sfmlearner_networks
from workbench.training.checkpoint import make_checkpoint
from workbench.training.config import TrainConfig

__all__ = ["import_sfmlearner"]


def import_sfmlearner(
    dispnet_path: str | Path, posenet_path: str | Path, height: int = 128, width: int = 416
) -> dict[str, Any]:
    """Build an sfmwb checkpoint dict from SfmLearner-Pytorch's two files. height, width: the
    image size it was trained at (its default 128x416), which evaluation feeds it."""
    nets = read_sfmlearner_networks(dispnet_path, posenet_path)
    variant = "sfmlearner" if nets.with_mask else "sfmlearner-noexp"
    cfg = TrainConfig(variant=variant, length=nets.num_views, batch_norm="off", height=height, width=width)
    arch = {
        "depth_net": "DispNet",
        "depth_batch_norm": False,
        "normalize_output": False,
        "pose_net": type(nets.pose_net).__name__,
        "pose_batch_norm": False,
        "num_views": nets.num_views,
    }
    return make_checkpoint(
        step=0,
        variant=variant,
        config=cfg.to_dict(),
        arch=arch,
        depth_net=nets.depth_net.state_dict(),
        pose_net=nets.pose_net.state_dict(),
        imported_from={
            "dispnet": str(Path(dispnet_path).resolve()),
            "posenet": str(Path(posenet_path).resolve()),
            "dispnet_epoch": nets.dispnet_epoch,
            "posenet_epoch": nets.posenet_epoch,
        },
    )
