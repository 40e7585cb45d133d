"""Import SfmLearner-Pytorch checkpoints (method.md section 7) into this project's format.

Their files are ``torch.save({'epoch': e, 'state_dict': sd})``: ``dispnet_model_best.pth.tar``
(DispNetS, no batch norm) and ``exp_pose_model_best.pth.tar`` (PoseExpNet, no batch norm, with
or without the mask decoder; their published one takes 5 frames). The number of views follows
from ``conv1.0.weight.shape[1] / 3``; a mask decoder present makes the variant ``sfmlearner``,
absent ``sfmlearner-noexp``. Every key and shape is checked against our networks.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from models.dispnet import DispNet
from models.posenet import PoseExpNet, PoseNet, num_views_from_state_dict
from workbench.atomic import load_torch_file
from workbench.errors import WorkbenchError

__all__ = ["read_sfmlearner_state_dict", "check_state_dict", "SfmLearnerNetworks", "read_sfmlearner_networks"]


def read_sfmlearner_state_dict(path: str | Path) -> tuple[dict[str, torch.Tensor], int | None]:
    """(state_dict, epoch) of an SfmLearner-Pytorch file (a bare state dict is accepted too)."""
    path = Path(path)
    obj = load_torch_file(path, "torch file")
    epoch = None
    if isinstance(obj, dict) and "state_dict" in obj:
        epoch = obj.get("epoch")
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise WorkbenchError(f"{path}: expected {{'epoch', 'state_dict'}} or a state dict of tensors")
    # nn.DataParallel prefixes every key with 'module.'
    sd = {k[len("module.") :] if k.startswith("module.") else k: v for k, v in obj.items()}
    return sd, (int(epoch) if isinstance(epoch, (int, float)) else None)


def check_state_dict(path: str | Path, model: torch.nn.Module, sd: dict[str, torch.Tensor]) -> None:
    """Raise WorkbenchError naming the first key that is missing, unexpected, or of another shape."""
    ours = model.state_dict()
    for k, v in ours.items():
        if k not in sd:
            raise WorkbenchError(f"{path}: key {k!r} missing (expected shape {tuple(v.shape)})")
        if tuple(sd[k].shape) != tuple(v.shape):
            raise WorkbenchError(
                f"{path}: key {k!r} has shape {tuple(sd[k].shape)}, "
                f"{type(model).__name__} expects {tuple(v.shape)}"
            )
    extra = sorted(set(sd) - set(ours))
    if extra:
        raise WorkbenchError(f"{path}: unexpected keys for {type(model).__name__}: {extra[:5]}")


@dataclasses.dataclass(frozen=True)
class SfmLearnerNetworks:
    """The two networks of SfmLearner-Pytorch's files, loaded into this project's modules."""

    depth_net: DispNet
    pose_net: torch.nn.Module
    with_mask: bool
    num_views: int
    dispnet_epoch: int | None
    posenet_epoch: int | None


def read_sfmlearner_networks(dispnet_path: str | Path, posenet_path: str | Path) -> SfmLearnerNetworks:
    """Load SfmLearner-Pytorch's two files into DispNet and PoseExpNet / PoseNet (no batch norm),
    every key and shape checked (WorkbenchError naming the file). The checkpoint format around
    them is the training layer's: workbench.training.imported."""
    disp_sd, disp_epoch = read_sfmlearner_state_dict(dispnet_path)
    pose_sd, pose_epoch = read_sfmlearner_state_dict(posenet_path)

    depth = DispNet(batch_norm=False, normalize_output=False)
    check_state_dict(dispnet_path, depth, disp_sd)

    if "conv1.0.weight" not in pose_sd or pose_sd["conv1.0.weight"].dim() != 4:
        raise WorkbenchError(f"{posenet_path}: key 'conv1.0.weight' missing: not a PoseExpNet state dict")
    channels = int(pose_sd["conv1.0.weight"].shape[1])
    if channels % 3 or channels < 6:
        raise WorkbenchError(f"{posenet_path}: conv1.0.weight takes {channels} channels, not 3 per view")
    num_views = num_views_from_state_dict(pose_sd)
    with_mask = any(k.startswith("predict_mask") for k in pose_sd)
    pose = (PoseExpNet if with_mask else PoseNet)(num_views=num_views, batch_norm=False)
    check_state_dict(posenet_path, pose, pose_sd)
    depth.load_state_dict(disp_sd)
    pose.load_state_dict(pose_sd)
    return SfmLearnerNetworks(depth, pose, with_mask, num_views, disp_epoch, pose_epoch)
