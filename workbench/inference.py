"""Load a checkpoint and predict depth and poses (used by `sfmwb predict`, eval and the app).

    model = load_model("run/best.pt")          # also an imported SfmLearner-Pytorch checkpoint
    depth = model.predict_depth(images)        # list of (H, W, 3) uint8 RGB -> (N, h, w) float32
    T = model.predict_poses(snippet)           # L images, target in the middle -> (L-1, 4, 4) T_src_tgt

Images of any size are resized (area) to the model's input size ``model.height x model.width``;
callers that need another aspect crop first (:func:`center_crop_to_aspect`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from models.image_tensors import images_to_tensor
from workbench.errors import WorkbenchError

# rotation_to_quaternion is re-exported: predict writes SfMLearner's quaternions
from workbench.geometry_np import rotation_to_quaternion, snippet_from_src_tgt

__all__ = [
    "LoadedModel",
    "load_model",
    "images_to_tensor",
    "center_crop_to_aspect",
    "rotation_to_quaternion",
    "snippet_poses_from_first",
]


def center_crop_to_aspect(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """The largest centred crop of img (H, W, ...) with aspect width / height (the Make3D protocol)."""
    H, W = img.shape[:2]
    target = width / height
    if W / H > target:  # too wide: cut columns
        w = int(round(H * target))
        x0 = (W - w) // 2
        return img[:, x0 : x0 + w]
    h = int(round(W / target))
    y0 = (H - h) // 2
    return img[y0 : y0 + h]


def snippet_poses_from_first(T_src_tgt: np.ndarray) -> np.ndarray:
    """Poses of every frame of a snippet in the first frame's camera coordinates (the target in
    the middle, as :meth:`LoadedModel.predict_poses` takes it).

    T_src_tgt: (L-1, 4, 4) for the sources in temporal order -> (L, 4, 4) T_first_frame
    (:func:`workbench.geometry_np.snippet_from_src_tgt`; frame 0 is the identity).
    """
    return snippet_from_src_tgt(T_src_tgt)


@dataclasses.dataclass
class LoadedModel:
    """The networks of a checkpoint, in eval mode, with what is needed to use them."""

    depth_net: torch.nn.Module
    pose_net: torch.nn.Module
    variant: str
    arch: dict[str, Any]
    config: dict[str, Any]
    step: int
    path: Path
    device: torch.device

    @property
    def height(self) -> int:
        """The network's input height, from the run's config (checked when loaded)."""
        return int(self.config["height"])

    @property
    def width(self) -> int:
        return int(self.config["width"])

    @property
    def num_views(self) -> int:
        return int(self.arch["num_views"])

    @property
    def has_explainability(self) -> bool:
        return self.arch["pose_net"] == "PoseExpNet"

    @torch.no_grad()
    def predict_disparity(self, images: Sequence[np.ndarray], batch_size: int = 8) -> np.ndarray:
        """List of (H, W, 3) uint8 RGB -> (N, height, width) float32 scale-0 disparity."""
        out = []
        for i in range(0, len(images), batch_size):
            x = images_to_tensor(images[i : i + batch_size], self.height, self.width).to(self.device)
            out.append(self.depth_net(x)[0][:, 0].float().cpu())
        if not out:
            return np.zeros((0, self.height, self.width), np.float32)
        disp = torch.cat(out).numpy()
        self.check_finite(disp, "depth")
        return disp

    def check_finite(self, values: np.ndarray, what: str) -> None:
        """A diverged checkpoint (finite but huge weights) predicts NaN / inf: refuse it rather
        than write or score such predictions."""
        if not np.all(np.isfinite(values)):
            raise WorkbenchError(
                f"{self.path}: the {what} network predicts NaN or inf (a diverged checkpoint, step "
                f"{self.step}); train again, e.g. with a lower --lr"
            )

    def predict_depth(self, images: Sequence[np.ndarray], batch_size: int = 8) -> np.ndarray:
        """List of (H, W, 3) uint8 RGB -> (N, height, width) float32 depth = 1 / disparity
        (up to scale: evaluation scales it by the median ratio)."""
        return (1.0 / self.predict_disparity(images, batch_size)).astype(np.float32)

    @torch.no_grad()
    def predict_pose_vecs(self, snippet: Sequence[np.ndarray]) -> np.ndarray:
        """L images in temporal order, target in the middle -> (L-1, 6) pose vectors of T_src_tgt."""
        if len(snippet) != self.num_views:
            raise WorkbenchError(
                f"the pose net takes {self.num_views} views, got a snippet of {len(snippet)}"
            )
        x = images_to_tensor(snippet, self.height, self.width).to(self.device)  # (L, 3, h, w)
        mid = len(snippet) // 2
        tgt = x[mid : mid + 1]
        srcs = torch.cat([x[:mid], x[mid + 1 :]]).unsqueeze(0)  # (1, S, 3, h, w)
        out = self.pose_net(tgt, srcs)
        pose = out[0] if isinstance(out, tuple) else out
        vecs = pose[0].double().cpu().numpy()
        self.check_finite(vecs, "pose")
        return vecs

    def predict_poses(self, snippet: Sequence[np.ndarray]) -> np.ndarray:
        """L images, target in the middle -> (L-1, 4, 4) float64 T_src_tgt, sources in temporal order."""
        from workbench.geometry import pose_vec_to_mat

        return pose_vec_to_mat(torch.from_numpy(self.predict_pose_vecs(snippet))).numpy()


def _pick_device(device: str | torch.device | None) -> torch.device:
    from workbench.training.distributed import check_device

    check_device(device)
    if device is None or device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def load_model(path: str | Path, device: str | torch.device | None = None) -> LoadedModel:
    """Rebuild the networks of an sfmwb checkpoint (trained or imported), in eval mode."""
    from models.arch import build_networks
    from workbench.training.checkpoint import load_checkpoint
    from workbench.training.config import TrainConfig

    path = Path(path)
    dev = _pick_device(device)  # a bad --device fails before the file is read
    ckpt = load_checkpoint(path)  # refuses NaN / inf weights and buffers
    try:
        depth, pose = build_networks(ckpt["arch"])
    except ValueError as e:
        raise WorkbenchError(f"{path}: {e}") from None
    for name, net in (("depth_net", depth), ("pose_net", pose)):
        try:
            net.load_state_dict(ckpt[name])
        except RuntimeError as e:
            raise WorkbenchError(f"{path}: {name} does not fit its architecture: {str(e)[:300]}") from None
    # the stored config must load (its size is the network's input): no default stands in for it
    stored = ckpt["config"]
    if isinstance(stored, dict):  # the checkpoint's own variant (an imported one's config may omit it)
        stored = {**stored, "variant": ckpt["variant"]}
    config = TrainConfig.from_stored(stored, path).to_dict()
    depth.to(dev).eval()
    pose.to(dev).eval()
    return LoadedModel(depth, pose, ckpt["variant"], dict(ckpt["arch"]), config, int(ckpt["step"]), path, dev)
