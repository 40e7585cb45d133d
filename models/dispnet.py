"""The depth net: SfMLearner's DispNet (method.md sections 1 and 7).

An encoder of seven stride-2 blocks (32..512 channels, kernels 7, 5, 3, ...), a decoder of
transposed convolutions with skip links, and disparity heads at four scales. SfMLearner's
output ``10 * sigmoid(x) + 0.01``. With ``batch_norm=False`` the state_dict keys and shapes are
exactly those of SfmLearner-Pytorch's ``DispNetS`` (``conv{1..7}.{0,2}``, ``upconv{7..1}.0``,
``iconv{7..1}.0``, ``predict_disp{4..1}.0``), so its published weights load unchanged.

Any input whose height and width are divisible by 8 works: decoder outputs are cropped to the
size of the skip link they are joined with, so odd sizes deep in the encoder do no harm.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from models.init import xavier_init

__all__ = ["DispNet", "DISP_ALPHA", "DISP_BETA"]

DISP_ALPHA = 10.0  # SfMLearner: disparity = alpha * sigmoid(x) + beta
DISP_BETA = 0.01

CONV_PLANES = (32, 64, 128, 256, 512, 512, 512)
CONV_KERNELS = (7, 5, 3, 3, 3, 3, 3)
UPCONV_PLANES = (512, 512, 256, 128, 64, 32, 16)


def _conv(cin: int, cout: int, k: int, stride: int, bn: bool) -> list[nn.Module]:
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, k, stride=stride, padding=(k - 1) // 2)]
    if bn:
        layers.append(nn.BatchNorm2d(cout))
    layers.append(nn.ReLU(inplace=True))
    return layers


def _down_block(cin: int, cout: int, k: int, bn: bool) -> nn.Sequential:
    # batch_norm=False: indices 0 (conv), 1 (ReLU), 2 (conv), 3 (ReLU) as DispNetS
    return nn.Sequential(*_conv(cin, cout, k, 2, bn), *_conv(cout, cout, k, 1, bn))


def _up_block(cin: int, cout: int, bn: bool) -> nn.Sequential:
    layers: list[nn.Module] = [nn.ConvTranspose2d(cin, cout, 3, stride=2, padding=1, output_padding=1)]
    if bn:
        layers.append(nn.BatchNorm2d(cout))
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def _crop_like(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Crop (B, C, h, w) to ref's spatial size (h >= ref's h, w >= ref's w)."""
    return x[:, :, : ref.shape[2], : ref.shape[3]]


class DispNet(nn.Module):
    """DispNet: img (B, 3, H, W) in [-1, 1] -> list of 4 disparities (B, 1, H/2^l, W/2^l), l = 0..3.

    batch_norm: batch norm after every non-output convolution (the paper); False gives
        SfmLearner-Pytorch's DispNetS layout exactly.
    normalize_output: divide each disparity map by its per-image mean (unit-mean inverse depth).
    output_mean: with normalize_output, the mean each map is given instead of 1.
    """

    # the layers at H/8 and finer (models.layout: channels-last candidates)
    FINE_LAYERS = (
        *(f"conv{i}" for i in (1, 2, 3)),
        *(f"upconv{i}" for i in (3, 2, 1)),
        *(f"iconv{i}" for i in (3, 2, 1)),
        *(f"predict_disp{i}" for i in (3, 2, 1)),
    )

    def __init__(self, batch_norm: bool = True, normalize_output: bool = False, output_mean: float = 1.0):
        super().__init__()
        self.batch_norm = batch_norm
        self.normalize_output = normalize_output
        self.output_mean = float(output_mean)
        cin = 3
        for i, (c, k) in enumerate(zip(CONV_PLANES, CONV_KERNELS, strict=False), 1):
            setattr(self, f"conv{i}", _down_block(cin, c, k, batch_norm))
            cin = c
        up_in = (CONV_PLANES[6],) + UPCONV_PLANES[:-1]
        for n, (ci, co) in zip(range(7, 0, -1), zip(up_in, UPCONV_PLANES, strict=False), strict=False):
            setattr(self, f"upconv{n}", _up_block(ci, co, batch_norm))
        # iconv inputs: upconv output + skip (+ upsampled disparity for the 3 finest)
        skips = (
            CONV_PLANES[5],
            CONV_PLANES[4],
            CONV_PLANES[3],
            CONV_PLANES[2],
            CONV_PLANES[1],
            CONV_PLANES[0],
            0,
        )
        extra = (0, 0, 0, 0, 1, 1, 1)
        for n, co, s, e in zip(range(7, 0, -1), UPCONV_PLANES, skips, extra, strict=False):
            setattr(self, f"iconv{n}", nn.Sequential(*_conv(co + s + e, co, 3, 1, batch_norm)))
        for n, c in zip(range(4, 0, -1), UPCONV_PLANES[3:], strict=False):
            setattr(self, f"predict_disp{n}", nn.Sequential(nn.Conv2d(c, 1, 3, padding=1), nn.Sigmoid()))
        xavier_init(self)

    def forward(self, img: torch.Tensor) -> list[torch.Tensor]:
        """img: (B, 3, H, W), H and W divisible by 8 -> [disp0 (B,1,H,W), ..., disp3 (B,1,H/8,W/8)]."""
        if img.dim() != 4 or img.shape[1] != 3:
            raise ValueError(f"DispNet: expected (B, 3, H, W), got {tuple(img.shape)}")
        if img.shape[2] % 8 or img.shape[3] % 8:
            raise ValueError(f"DispNet: height and width must be divisible by 8, got {tuple(img.shape[2:])}")
        c1 = self.conv1(img)  # H/2
        c2 = self.conv2(c1)  # H/4
        c3 = self.conv3(c2)  # H/8
        c3 = c3.contiguous()  # the deep layers run contiguous (models.layout); a no-op unless c3 is not
        c4 = self.conv4(c3)
        c5 = self.conv5(c4)
        c6 = self.conv6(c5)
        c7 = self.conv7(c6)

        i7 = self.iconv7(torch.cat([_crop_like(self.upconv7(c7), c6), c6], 1))
        i6 = self.iconv6(torch.cat([_crop_like(self.upconv6(i7), c5), c5], 1))
        i5 = self.iconv5(torch.cat([_crop_like(self.upconv5(i6), c4), c4], 1))
        i4 = self.iconv4(torch.cat([_crop_like(self.upconv4(i5), c3), c3], 1))  # H/8
        # The heads' raw (unnormalised) disparity feeds the next scale, as in SfMLearner.
        raw4 = DISP_ALPHA * self.predict_disp4(i4) + DISP_BETA
        up4 = _crop_like(F.interpolate(raw4, scale_factor=2, mode="bilinear", align_corners=False), c2)
        i3 = self.iconv3(torch.cat([_crop_like(self.upconv3(i4), c2), c2, up4], 1))  # H/4
        raw3 = DISP_ALPHA * self.predict_disp3(i3) + DISP_BETA
        up3 = _crop_like(F.interpolate(raw3, scale_factor=2, mode="bilinear", align_corners=False), c1)
        i2 = self.iconv2(torch.cat([_crop_like(self.upconv2(i3), c1), c1, up3], 1))  # H/2
        raw2 = DISP_ALPHA * self.predict_disp2(i2) + DISP_BETA
        up2 = _crop_like(F.interpolate(raw2, scale_factor=2, mode="bilinear", align_corners=False), img)
        i1 = self.iconv1(torch.cat([_crop_like(self.upconv1(i2), img), up2], 1))  # H
        raw1 = DISP_ALPHA * self.predict_disp1(i1) + DISP_BETA
        disps = [raw1, raw2, raw3, raw4]
        if self.normalize_output:
            disps = [self.output_mean * d / d.mean(dim=(1, 2, 3), keepdim=True) for d in disps]
        return disps
