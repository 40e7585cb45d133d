"""Architecture records: the plain dict a checkpoint stores to rebuild its networks.

{"depth_net": "DispNet", "depth_batch_norm": bool, "normalize_output": bool,
 "pose_net": "PoseNet" | "PoseExpNet", "pose_batch_norm": bool, "num_views": int}
and, optionally, "disp_mean": float (the normalised disparity's mean; 1 when absent).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import torch.nn as nn

from models.dispnet import DispNet
from models.posenet import PoseExpNet, PoseNet

__all__ = ["ARCH_KEYS", "ArchConfig", "build_networks", "check_arch"]

ARCH_KEYS = ("depth_net", "depth_batch_norm", "normalize_output", "pose_net", "pose_batch_norm", "num_views")


@dataclasses.dataclass(frozen=True)
class ArchConfig:
    """The typed form of an architecture record (``to_dict`` is what a checkpoint stores)."""

    depth_batch_norm: bool
    normalize_output: bool
    pose_net: Literal["PoseNet", "PoseExpNet"]
    pose_batch_norm: bool
    num_views: int
    disp_mean: float = 1.0
    depth_net: Literal["DispNet"] = "DispNet"

    def to_dict(self) -> dict[str, Any]:
        """The plain record; ``disp_mean`` only where it is not the paper's 1, so that the records
        of earlier checkpoints (which lack it) stay what they were."""
        d = {k: getattr(self, k) for k in ARCH_KEYS}
        if self.normalize_output and self.disp_mean != 1.0:
            d["disp_mean"] = float(self.disp_mean)
        return d

    @classmethod
    def from_dict(cls, arch: Any, where: str = "checkpoint") -> ArchConfig:
        check_arch(arch, where)
        return cls(
            depth_batch_norm=bool(arch["depth_batch_norm"]),
            normalize_output=bool(arch["normalize_output"]),
            pose_net=arch["pose_net"],
            pose_batch_norm=bool(arch["pose_batch_norm"]),
            num_views=int(arch["num_views"]),
            disp_mean=float(arch.get("disp_mean", 1.0)),
        )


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


def build_networks(arch: ArchConfig | dict[str, Any]) -> tuple[DispNet, nn.Module]:
    """(depth_net, pose_net) for an architecture (typed, or a checkpoint's record), freshly initialised."""
    a = arch if isinstance(arch, ArchConfig) else ArchConfig.from_dict(arch)
    depth = DispNet(
        batch_norm=a.depth_batch_norm, normalize_output=a.normalize_output, output_mean=a.disp_mean
    )
    pose_cls = PoseExpNet if a.pose_net == "PoseExpNet" else PoseNet
    return depth, pose_cls(num_views=a.num_views, batch_norm=a.pose_batch_norm)
