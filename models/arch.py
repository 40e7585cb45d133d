"""Architecture records: the plain dict a checkpoint stores to rebuild its networks.

{"depth_net": "DispNet", "depth_batch_norm": bool, "normalize_output": bool,
 "pose_net": "PoseNet" | "PoseExpNet", "pose_batch_norm": bool, "num_views": int}
and, optionally, "disp_mean": float (the normalised disparity's mean; 1 when absent).
"""

from __future__ import annotations

from typing import Any

import torch.nn as nn

from models.dispnet import DispNet
from models.posenet import PoseExpNet, PoseNet

__all__ = ["ARCH_KEYS", "build_networks", "check_arch"]

ARCH_KEYS = ("depth_net", "depth_batch_norm", "normalize_output", "pose_net", "pose_batch_norm", "num_views")


def check_arch(arch: Any, where: str = "checkpoint") -> dict[str, Any]:
    """Validate an architecture record; raises ValueError naming what is wrong."""
    if not isinstance(arch, dict):
        raise ValueError(f"{where}: 'arch' must be a dict, got {type(arch).__name__}")
    missing = [k for k in ARCH_KEYS if k not in arch]
    if missing:
        raise ValueError(f"{where}: 'arch' lacks {missing}")
    if arch["depth_net"] != "DispNet":
        raise ValueError(f"{where}: unknown depth net {arch['depth_net']!r}")
    if arch["pose_net"] not in ("PoseNet", "PoseExpNet"):
        raise ValueError(f"{where}: unknown pose net {arch['pose_net']!r}")
    return arch


def build_networks(arch: dict[str, Any]) -> tuple[DispNet, nn.Module]:
    """(depth_net, pose_net) for an architecture record, freshly initialised."""
    check_arch(arch)
    depth = DispNet(
        batch_norm=bool(arch["depth_batch_norm"]),
        normalize_output=bool(arch["normalize_output"]),
        output_mean=float(arch.get("disp_mean", 1.0)),
    )
    pose_cls = PoseExpNet if arch["pose_net"] == "PoseExpNet" else PoseNet
    pose = pose_cls(num_views=int(arch["num_views"]), batch_norm=bool(arch["pose_batch_norm"]))
    return depth, pose
