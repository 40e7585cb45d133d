"""The objective points the right way on the synthetic driving world: on a static scene, the
ground-truth depth (depth/) and pose (poses.txt), with the five-point E of the frames, give every
variant a lower total than perturbed depths."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from losses import OBJECTIVE_PRESETS, objective_of_tensors, variant_config
from workbench.data.folders import load_scene
from workbench.fivepoint_kernels import estimate_essential

pytest.importorskip("workbench.data.synth")

H, W = 64, 208
SKY_DISP = 1e-4  # sky (depth 0 on disk) is at infinity: the warp moves it by the rotation only


@pytest.fixture(scope="module")
def batch(make_synth, module_tmp):
    """One 3-frame snippet (target 1, sources 0 and 2) of a static scene as a batch of one."""
    root = make_synth(
        module_tmp.mktemp("static_obj"),
        scenes=1,
        frames=3,
        height=H,
        width=W,
        moving=0,
        seed=4,
        val_scenes=0,
    )
    scene = load_scene(next(p for p in root.iterdir() if (p / "cam.txt").is_file()))

    def img(i):
        return torch.from_numpy(scene.read_image(i)).permute(2, 0, 1).float() / 127.5 - 1.0

    tgt, srcs = 1, (0, 2)
    depth = torch.from_numpy(scene.read_depth(tgt))[None, None]
    T = torch.stack(
        [torch.from_numpy(np.linalg.inv(scene.poses[s]) @ scene.poses[tgt]) for s in srcs]
    ).float()
    E, valid = [], []
    for s in srcs:
        est = estimate_essential(scene.read_image(tgt), scene.read_image(s), scene.K)
        E.append(torch.from_numpy(est.E).float())
        valid.append(est.ok)
    return dict(
        tgt_img=img(tgt)[None],
        src_imgs=torch.stack([img(s) for s in srcs])[None],
        depth=depth,
        T_src_tgt=T[None],
        K=torch.from_numpy(scene.K).float()[None],
        E_ts=torch.stack(E)[None],
        E_valid=torch.tensor([valid]),
    )


def objective(name, b, depth):
    cfg = variant_config(name)
    sky = b["depth"] <= 0
    disp = torch.where(sky, torch.full_like(depth, SKY_DISP), 1.0 / depth.clamp(min=1e-3))
    gt_disp = torch.where(sky, torch.full_like(depth, SKY_DISP), 1.0 / b["depth"].clamp(min=1e-3))
    T = b["T_src_tgt"].clone()
    if cfg.normalize_disp:  # the network's unit-mean disparity; the GT pose in that scale
        disp = disp / disp.mean()
        T[..., :3, 3] *= gt_disp.mean()
    disps = [disp] + [F.interpolate(disp, scale_factor=0.5**lvl, mode="area") for lvl in range(1, 4)]
    masks = [torch.full((1, 2, H >> lvl, W >> lvl), 0.9) for lvl in range(4)]
    # ours-flow: no flow evidence here (its auto-mask still acts); the flow factor has its own tests
    extra = (
        {"flow_residual": torch.zeros_like(b["src_imgs"][:, :, :1])} if "flow" in cfg.moving_evidence else {}
    )
    return objective_of_tensors(
        cfg, b["tgt_img"], b["src_imgs"], disps, T, b["K"], b["E_ts"], b["E_valid"], masks, **extra
    )


def test_five_point_e_usable(batch):
    assert batch["E_valid"].all()


@pytest.mark.parametrize("name", list(OBJECTIVE_PRESETS))
def test_ground_truth_depth_and_pose_beat_perturbed_depth(batch, name):
    depth = batch["depth"]
    g = torch.Generator().manual_seed(0)
    base = objective(name, batch, depth)
    closer = torch.ones_like(depth)
    closer[..., 16:48, 60:150] = 0.6
    perturbed = {
        "noise": depth * torch.exp(0.3 * torch.randn(depth.shape, generator=g)),
        "region closer": depth * closer,
        "constant": torch.full_like(depth, float(depth[depth > 0].median())),
    }
    if not variant_config(name).normalize_disp:
        perturbed["scaled"] = depth * 1.5
    for what, d in perturbed.items():
        d = torch.where(depth > 0, d, depth)  # keep the sky where it is
        worse = objective(name, batch, d)
        if not (what == "scaled" and variant_config(name).smooth_target == "depth"):
            assert base.total.item() < worse.total.item(), (name, what, base.total.item(), worse.total.item())
        # Smoothness on depth (SfmLearner-Pytorch) is not scale-free: in metres it dwarfs the
        # photometric term and prefers nearer depths, so only the photometric term must prefer
        # the true scale (with the true pose).
        assert base.terms["photometric/0"].item() < worse.terms["photometric/0"].item(), (name, what)
    # With the true geometry the five-point weights stay close to 1 on valid pixels.
    if variant_config(name).weighting == "epipolar":
        assert base.terms["epipolar_weight_mean"].item() < 1.01
