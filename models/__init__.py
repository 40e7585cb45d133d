"""Networks: the depth net (DispNet) and the pose nets (PoseNet, PoseExpNet)."""

from models.arch import build_networks
from models.dispnet import DispNet
from models.posenet import PoseExpNet, PoseNet

__all__ = ["DispNet", "PoseNet", "PoseExpNet", "build_networks"]
