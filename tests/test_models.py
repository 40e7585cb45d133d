"""Networks: shapes, output ranges, and key-for-key compatibility with SfmLearner-Pytorch."""

import pytest
import torch

from models import DispNet, PoseExpNet, PoseNet, build_networks
from models.posenet import num_views_from_state_dict


def sfmlearner_dispnets_shapes() -> dict[str, tuple[int, ...]]:
    """DispNetS's state_dict keys and shapes, written out from the layer table of method.md 7."""
    shapes = {}
    conv = [32, 64, 128, 256, 512, 512, 512]
    kern = [7, 5, 3, 3, 3, 3, 3]
    cin = 3
    for i, (c, k) in enumerate(zip(conv, kern, strict=False), 1):
        shapes[f"conv{i}.0.weight"] = (c, cin, k, k)
        shapes[f"conv{i}.0.bias"] = (c,)
        shapes[f"conv{i}.2.weight"] = (c, c, k, k)
        shapes[f"conv{i}.2.bias"] = (c,)
        cin = c
    up = {7: 512, 6: 512, 5: 256, 4: 128, 3: 64, 2: 32, 1: 16}
    up_in = {7: 512, 6: 512, 5: 512, 4: 256, 3: 128, 2: 64, 1: 32}
    icin = {7: 1024, 6: 1024, 5: 512, 4: 256, 3: 129, 2: 65, 1: 17}
    for n in range(7, 0, -1):
        shapes[f"upconv{n}.0.weight"] = (up_in[n], up[n], 3, 3)  # ConvTranspose2d: (in, out, k, k)
        shapes[f"upconv{n}.0.bias"] = (up[n],)
        shapes[f"iconv{n}.0.weight"] = (up[n], icin[n], 3, 3)
        shapes[f"iconv{n}.0.bias"] = (up[n],)
    for n, c in zip([4, 3, 2, 1], [128, 64, 32, 16], strict=False):
        shapes[f"predict_disp{n}.0.weight"] = (1, c, 3, 3)
        shapes[f"predict_disp{n}.0.bias"] = (1,)
    return shapes


def sfmlearner_posexpnet_shapes(num_views: int, mask: bool) -> dict[str, tuple[int, ...]]:
    shapes = {}
    conv = [16, 32, 64, 128, 256, 256, 256]
    kern = [7, 5, 3, 3, 3, 3, 3]
    cin = 3 * num_views
    for i, (c, k) in enumerate(zip(conv, kern, strict=False), 1):
        shapes[f"conv{i}.0.weight"] = (c, cin, k, k)
        shapes[f"conv{i}.0.bias"] = (c,)
        cin = c
    shapes["pose_pred.weight"] = (6 * (num_views - 1), 256, 1, 1)
    shapes["pose_pred.bias"] = (6 * (num_views - 1),)
    if mask:
        up = {5: 256, 4: 128, 3: 64, 2: 32, 1: 16}
        up_in = {5: 256, 4: 256, 3: 128, 2: 64, 1: 32}
        for n in range(5, 0, -1):
            shapes[f"upconv{n}.0.weight"] = (up_in[n], up[n], 4, 4)
            shapes[f"upconv{n}.0.bias"] = (up[n],)
        for n, c in zip([4, 3, 2, 1], [128, 64, 32, 16], strict=False):
            shapes[f"predict_mask{n}.weight"] = (num_views - 1, c, 3, 3)
            shapes[f"predict_mask{n}.bias"] = (num_views - 1,)
    return shapes


def _shapes(model):
    return {k: tuple(v.shape) for k, v in model.state_dict().items()}


class TestDispNet:
    def test_keys_match_sfmlearner_without_batch_norm(self):
        assert _shapes(DispNet(batch_norm=False)) == sfmlearner_dispnets_shapes()

    def test_batch_norm_adds_norm_layers(self):
        keys = DispNet(batch_norm=True).state_dict().keys()
        assert any("running_mean" in k for k in keys)

    @pytest.mark.parametrize("hw", [(32, 96), (64, 208), (128, 416), (40, 56)])
    @pytest.mark.parametrize("bn", [True, False])
    def test_four_scales_any_size_divisible_by_8(self, hw, bn):
        H, W = hw
        net = DispNet(batch_norm=bn).eval()
        with torch.no_grad():
            disps = net(torch.rand(2, 3, H, W) * 2 - 1)
        assert isinstance(disps, list) and len(disps) == 4
        for lvl, d in enumerate(disps):
            assert d.shape == (2, 1, H // 2**lvl, W // 2**lvl)
            assert (d >= 0.01).all() and (d <= 10.01).all()  # 10 * sigmoid + 0.01

    def test_normalize_output_gives_unit_mean(self):
        torch.manual_seed(0)
        net = DispNet(batch_norm=True, normalize_output=True)
        disps = net(torch.rand(3, 3, 32, 96) * 2 - 1)
        for d in disps:
            torch.testing.assert_close(d.mean(dim=(1, 2, 3)), torch.ones(3), atol=1e-5, rtol=0)

    def test_rejects_size_not_divisible_by_8(self):
        with pytest.raises(ValueError, match="divisible by 8"):
            DispNet()(torch.zeros(1, 3, 30, 96))

    def test_gradients_reach_every_parameter(self):
        net = DispNet(batch_norm=True)
        loss = sum(d.mean() for d in net(torch.rand(2, 3, 32, 96)))
        loss.backward()
        assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())


class TestPoseNets:
    @pytest.mark.parametrize("views", [3, 5])
    def test_posexpnet_keys_match_sfmlearner(self, views):
        assert _shapes(PoseExpNet(views, batch_norm=False)) == sfmlearner_posexpnet_shapes(views, True)

    @pytest.mark.parametrize("views", [3, 5])
    def test_posenet_keys_are_the_posexpnet_subset(self, views):
        assert _shapes(PoseNet(views, batch_norm=False)) == sfmlearner_posexpnet_shapes(views, False)

    @pytest.mark.parametrize("views", [2, 3, 5])
    @pytest.mark.parametrize("bn", [True, False])
    def test_shapes(self, views, bn):
        B, H, W = 2, 32, 96
        tgt, srcs = torch.rand(B, 3, H, W), torch.rand(B, views - 1, 3, H, W)
        pose = PoseNet(views, bn).eval()(tgt, srcs)
        assert pose.shape == (B, views - 1, 6)
        pose2, masks = PoseExpNet(views, bn).eval()(tgt, srcs)
        assert pose2.shape == (B, views - 1, 6)
        assert [m.shape for m in masks] == [(B, views - 1, H // 2**lvl, W // 2**lvl) for lvl in range(4)]
        assert all(((m > 0) & (m < 1)).all() for m in masks)
        assert num_views_from_state_dict(PoseNet(views, bn).state_dict()) == views

    def test_pose_is_scaled_by_0_01(self):
        torch.manual_seed(0)
        net = PoseNet(3, batch_norm=False)
        tgt, srcs = torch.rand(1, 3, 32, 96), torch.rand(1, 2, 3, 32, 96)
        raw = net.pose_pred
        with torch.no_grad():
            feats = net._encode(tgt, srcs)[-1]
            expect = 0.01 * raw(feats).mean(dim=(2, 3)).reshape(1, 2, 6)
            torch.testing.assert_close(net(tgt, srcs), expect)

    def test_target_goes_first_on_channels(self):
        """Swapping target and a source changes the output (the order is not symmetric)."""
        torch.manual_seed(1)
        net = PoseNet(3, batch_norm=False).eval()
        a, b, c = (torch.rand(1, 3, 32, 96) for _ in range(3))
        p1 = net(a, torch.stack([b, c], 1))
        p2 = net(b, torch.stack([a, c], 1))
        assert not torch.allclose(p1, p2)

    def test_wrong_number_of_sources(self):
        with pytest.raises(ValueError, match="srcs must be"):
            PoseNet(3)(torch.rand(1, 3, 32, 96), torch.rand(1, 4, 3, 32, 96))


def test_build_networks_from_arch():
    arch = {
        "depth_net": "DispNet",
        "depth_batch_norm": False,
        "normalize_output": True,
        "pose_net": "PoseExpNet",
        "pose_batch_norm": False,
        "num_views": 5,
    }
    depth, pose = build_networks(arch)
    assert isinstance(depth, DispNet) and depth.normalize_output and not depth.batch_norm
    assert isinstance(pose, PoseExpNet) and pose.num_views == 5
    with pytest.raises(ValueError, match="pose net"):
        build_networks({**arch, "pose_net": "Bogus"})


@pytest.mark.parametrize("pose_cls", [PoseNet, PoseExpNet])
def test_fine_layers_channels_last_changes_the_layout_only(pose_cls):
    """models.layout: the fine layers' weights and activations go channels-last, the deep layers
    stay contiguous (their inputs too), and the outputs are those of the contiguous nets."""
    from models.layout import fine_layers_channels_last

    torch.manual_seed(0)
    depth, pose = DispNet(batch_norm=False), pose_cls(num_views=3, batch_norm=False)
    depth_cl, pose_cl = DispNet(batch_norm=False), pose_cls(num_views=3, batch_norm=False)
    depth_cl.load_state_dict(depth.state_dict())
    pose_cl.load_state_dict(pose.state_dict())
    fine_layers_channels_last(depth_cl)
    fine_layers_channels_last(pose_cl)
    cl = torch.channels_last
    assert depth_cl.predict_disp1[0].weight.is_contiguous(memory_format=cl)
    assert not depth_cl.predict_disp1[0].weight.is_contiguous()
    assert depth_cl.conv5[0].weight.is_contiguous() and pose_cl.conv4[0].weight.is_contiguous()
    seen = {}

    def record(name):
        return lambda m, args, out: seen.__setitem__(name, (args[0], out))

    for name in ("conv3", "conv4", "iconv4", "iconv1"):
        getattr(depth_cl, name).register_forward_hook(record(name))
    pose_cl.conv4.register_forward_hook(record("pose.conv4"))
    tgt, srcs = torch.rand(2, 3, 64, 96), torch.rand(2, 2, 3, 64, 96)
    with torch.no_grad():
        ref_disps, ref_pose = depth(tgt), pose(tgt, srcs)
        disps, out_pose = depth_cl(tgt), pose_cl(tgt, srcs)
    assert seen["conv3"][1].is_contiguous(memory_format=cl) and not seen["conv3"][1].is_contiguous()
    assert seen["iconv1"][1].is_contiguous(memory_format=cl) and not seen["iconv1"][1].is_contiguous()
    for name in ("conv4", "iconv4", "pose.conv4"):
        assert seen[name][0].is_contiguous() and seen[name][1].is_contiguous(), name
    for a, b in zip(disps, ref_disps, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    ref_pose, out_pose = (ref_pose, out_pose) if pose_cls is PoseNet else (ref_pose[0], out_pose[0])
    torch.testing.assert_close(out_pose, ref_pose, rtol=1e-4, atol=1e-6)


def test_fine_layers_channels_last_refuses_a_net_without_fine_layers():
    from models.layout import fine_layers_channels_last

    with pytest.raises(TypeError, match="Conv2d names no FINE_LAYERS"):
        fine_layers_channels_last(torch.nn.Conv2d(3, 3, 3))
