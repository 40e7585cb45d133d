"""`sfmwb import-checkpoint`: SfmLearner-Pytorch files (built with their key names and shapes)."""

import numpy as np
import pytest
import torch
from test_models import sfmlearner_dispnets_shapes, sfmlearner_posexpnet_shapes

from models import DispNet, PoseExpNet, PoseNet
from workbench.cli import main
from workbench.inference import load_model


def fake_state_dict(shapes, seed):
    gen = torch.Generator().manual_seed(seed)
    return {k: torch.randn(s, generator=gen) * 0.05 for k, s in shapes.items()}


@pytest.fixture
def their_files(tmp_path):
    """Their two files for a 5-frame PoseExpNet with mask: {'epoch', 'state_dict'}."""
    disp = fake_state_dict(sfmlearner_dispnets_shapes(), 0)
    pose = fake_state_dict(sfmlearner_posexpnet_shapes(5, True), 1)
    d, p = tmp_path / "dispnet_model_best.pth.tar", tmp_path / "exp_pose_model_best.pth.tar"
    torch.save({"epoch": 7, "state_dict": disp}, d)
    torch.save({"epoch": 7, "state_dict": pose}, p)
    return d, p, disp, pose


def test_import_five_frame_posexpnet(tmp_path, their_files, capsys):
    d, p, disp, pose = their_files
    out = tmp_path / "imported.pt"
    assert main(["import-checkpoint", "--dispnet", str(d), "--posenet", str(p), "--out", str(out)]) == 0
    ckpt = torch.load(out, weights_only=True)
    assert ckpt["format"] == "sfmwb-checkpoint" and ckpt["variant"] == "sfmlearner"
    assert ckpt["arch"]["num_views"] == 5 and ckpt["arch"]["pose_net"] == "PoseExpNet"
    for k, v in disp.items():
        torch.testing.assert_close(ckpt["depth_net"][k], v, rtol=0, atol=0)
    model = load_model(out, device="cpu")
    assert isinstance(model.depth_net, DispNet) and isinstance(model.pose_net, PoseExpNet)
    torch.testing.assert_close(model.pose_net.state_dict()["pose_pred.weight"], pose["pose_pred.weight"])
    # the loaded networks run: depth for a frame, 4 poses for a 5-frame snippet
    imgs = [np.random.default_rng(i).integers(0, 255, (40, 130, 3), dtype=np.uint8) for i in range(5)]
    model.config["height"], model.config["width"] = 32, 96
    assert model.predict_depth(imgs[:2]).shape == (2, 32, 96)
    T = model.predict_poses(imgs)
    assert T.shape == (4, 4, 4)
    np.testing.assert_allclose(T[:, 3], np.tile([0, 0, 0, 1.0], (4, 1)))


def test_import_pose_net_without_mask(tmp_path, their_files):
    d, _, _, _ = their_files
    p = tmp_path / "pose_nomask.pth.tar"
    torch.save({"epoch": 1, "state_dict": fake_state_dict(sfmlearner_posexpnet_shapes(3, False), 2)}, p)
    out = tmp_path / "c.pt"
    assert main(["import-checkpoint", "--dispnet", str(d), "--posenet", str(p), "--out", str(out)]) == 0
    model = load_model(out, device="cpu")
    assert model.variant == "sfmlearner-noexp" and type(model.pose_net) is PoseNet and model.num_views == 3


def test_shape_mismatch_names_key_and_both_shapes(tmp_path, their_files, capsys):
    _, p, disp, _ = their_files
    bad = dict(disp)
    bad["iconv3.0.weight"] = torch.zeros(64, 128, 3, 3)
    d = tmp_path / "bad.pth.tar"
    torch.save({"epoch": 0, "state_dict": bad}, d)
    out = tmp_path / "x.pt"
    assert main(["import-checkpoint", "--dispnet", str(d), "--posenet", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "iconv3.0.weight" in err and "(64, 128, 3, 3)" in err and "(64, 129, 3, 3)" in err
    assert not out.exists()


def test_missing_key_is_named(tmp_path, their_files, capsys):
    _, p, disp, _ = their_files
    bad = {k: v for k, v in disp.items() if k != "predict_disp2.0.bias"}
    d = tmp_path / "bad.pth.tar"
    torch.save({"epoch": 0, "state_dict": bad}, d)
    assert (
        main(["import-checkpoint", "--dispnet", str(d), "--posenet", str(p), "--out", str(tmp_path / "x.pt")])
        == 2
    )
    assert "predict_disp2.0.bias" in capsys.readouterr().err


def test_dataparallel_prefix_and_bare_state_dict(tmp_path, their_files):
    _, p, disp, _ = their_files
    d = tmp_path / "dp.pth"
    torch.save({f"module.{k}": v for k, v in disp.items()}, d)
    out = tmp_path / "c.pt"
    assert main(["import-checkpoint", "--dispnet", str(d), "--posenet", str(p), "--out", str(out)]) == 0
    assert load_model(out, device="cpu").arch["depth_batch_norm"] is False


def test_refuses_to_overwrite(tmp_path, their_files, capsys):
    d, p, _, _ = their_files
    out = tmp_path / "c.pt"
    out.write_bytes(b"keep")
    assert main(["import-checkpoint", "--dispnet", str(d), "--posenet", str(p), "--out", str(out)]) == 2
    assert out.read_bytes() == b"keep"
