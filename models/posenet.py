"""The pose nets: SfMLearner's pose net, without (PoseNet) and with (PoseExpNet) the
explainability-mask decoder (method.md sections 1 and 7).

Input: the target and the sources concatenated on channels, target first (3 N channels for N
views). Seven stride-2 convolutions (16..256 channels), a 1x1 convolution to 6 (N-1) numbers,
averaged over space and scaled by 0.01 (SfMLearner). Each 6-vector is ``[tx, ty, tz, rx, ry, rz]``
of ``T_src_tgt`` (target -> source, ``workbench.geometry.pose_vec_to_mat``), the convention
SfmLearner-Pytorch uses too, so its weights need no conversion.

With ``batch_norm=False`` the keys are those of SfmLearner-Pytorch's PoseExpNet
(``conv{1..7}.0``, ``pose_pred``, and for the mask ``upconv{5..1}.0``, ``predict_mask{4..1}``);
PoseNet holds the subset without the mask decoder.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from models.init import xavier_init

__all__ = ["PoseNet", "PoseExpNet", "POSE_SCALE", "num_views_from_state_dict"]

POSE_SCALE = 0.01
CONV_PLANES = (16, 32, 64, 128, 256, 256, 256)
CONV_KERNELS = (7, 5, 3, 3, 3, 3, 3)
UPCONV_PLANES = (256, 128, 64, 32, 16)


def num_views_from_state_dict(state_dict: dict) -> int:
    """The number of views a pose net state dict was built for: conv1's input channels / 3."""
    return int(state_dict["conv1.0.weight"].shape[1]) // 3


def _conv(cin: int, cout: int, k: int, bn: bool) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, k, stride=2, padding=(k - 1) // 2)]
    if bn:
        layers.append(nn.BatchNorm2d(cout))
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def _upconv(cin: int, cout: int, bn: bool) -> nn.Sequential:
    layers: list[nn.Module] = [nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1)]
    if bn:
        layers.append(nn.BatchNorm2d(cout))
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def _check_inputs(name: str, num_views: int, tgt: torch.Tensor, srcs: torch.Tensor) -> None:
    B, _, H, W = tgt.shape
    if tgt.dim() != 4 or tgt.shape[1] != 3:
        raise ValueError(f"{name}: tgt must be (B, 3, H, W), got {tuple(tgt.shape)}")
    if srcs.shape != (B, num_views - 1, 3, H, W):
        raise ValueError(
            f"{name}: srcs must be (B, {num_views - 1}, 3, H, W) = {(B, num_views - 1, 3, H, W)}, "
            f"got {tuple(srcs.shape)}"
        )


class PoseNet(nn.Module):
    """SfMLearner's pose net without the mask decoder.

    forward(tgt (B, 3, H, W), srcs (B, S, 3, H, W)) -> pose (B, S, 6), S = num_views - 1.
    """

    FINE_LAYERS = ("conv1", "conv2", "conv3")  # H/8 and finer (models.layout)

    def __init__(self, num_views: int = 3, batch_norm: bool = True):
        super().__init__()
        if num_views < 2:
            raise ValueError(f"num_views must be at least 2, got {num_views}")
        self.num_views = num_views
        self.batch_norm = batch_norm
        cin = 3 * num_views
        for i, (c, k) in enumerate(zip(CONV_PLANES, CONV_KERNELS, strict=False), 1):
            setattr(self, f"conv{i}", _conv(cin, c, k, batch_norm))
            cin = c
        self.pose_pred = nn.Conv2d(CONV_PLANES[-1], 6 * (num_views - 1), 1)
        xavier_init(self)

    def _encode(self, tgt: torch.Tensor, srcs: torch.Tensor) -> list[torch.Tensor]:
        _check_inputs(type(self).__name__, self.num_views, tgt, srcs)
        x = torch.cat([tgt, srcs.flatten(1, 2)], 1)  # (B, 3N, H, W), target first
        feats = []
        for i in range(1, 8):
            if i == 4:
                x = x.contiguous()  # the deep layers run contiguous (models.layout)
            x = getattr(self, f"conv{i}")(x)
            feats.append(x)
        return feats

    def _pose(self, c7: torch.Tensor) -> torch.Tensor:
        p = self.pose_pred(c7).mean(dim=(2, 3))  # (B, 6 S)
        return POSE_SCALE * p.reshape(p.shape[0], self.num_views - 1, 6)

    def forward(self, tgt: torch.Tensor, srcs: torch.Tensor) -> torch.Tensor:
        return self._pose(self._encode(tgt, srcs)[-1])


class PoseExpNet(PoseNet):
    """SfMLearner's pose net with the explainability-mask decoder.

    forward(tgt (B, 3, H, W), srcs (B, S, 3, H, W)) -> (pose (B, S, 6),
    exp_masks: list of 4 (B, S, H/2^l, W/2^l) in (0, 1), l = 0..3).
    """

    FINE_LAYERS = (
        *PoseNet.FINE_LAYERS,
        *(f"upconv{i}" for i in (3, 2, 1)),
        *(f"predict_mask{i}" for i in (3, 2, 1)),
    )

    def __init__(self, num_views: int = 3, batch_norm: bool = True):
        super().__init__(num_views, batch_norm)
        up_in = (CONV_PLANES[4],) + UPCONV_PLANES[:-1]
        for n, (ci, co) in zip(range(5, 0, -1), zip(up_in, UPCONV_PLANES, strict=False), strict=False):
            setattr(self, f"upconv{n}", _upconv(ci, co, batch_norm))
        for n, c in zip(range(4, 0, -1), UPCONV_PLANES[1:], strict=False):
            setattr(self, f"predict_mask{n}", nn.Conv2d(c, num_views - 1, 3, padding=1))
        xavier_init(self)

    def forward(self, tgt: torch.Tensor, srcs: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        c1, c2, c3, c4, c5, _, c7 = self._encode(tgt, srcs)
        pose = self._pose(c7)

        def crop(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
            return x[:, :, : ref.shape[2], : ref.shape[3]]

        u5 = crop(self.upconv5(c5), c4)
        u4 = crop(self.upconv4(u5), c3)  # H/8
        u3 = crop(self.upconv3(u4), c2)  # H/4
        u2 = crop(self.upconv2(u3), c1)  # H/2
        u1 = crop(self.upconv1(u2), tgt)  # H
        masks = [
            torch.sigmoid(self.predict_mask1(u1)),
            torch.sigmoid(self.predict_mask2(u2)),
            torch.sigmoid(self.predict_mask3(u3)),
            torch.sigmoid(self.predict_mask4(u4)),
        ]
        return pose, masks
