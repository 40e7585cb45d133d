"""TrainingRecorder driven with synthetic tensors shaped exactly as DEVELOPERS.md's contracts say,
read back through workbench.recording.reader."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from workbench import geometry as G
from workbench.errors import WorkbenchError
from workbench.recording import paths
from workbench.recording.colormaps import DEPTH_PNG_MAX
from workbench.recording.reader import open_recording
from workbench.recording.training import TrainingRecorder, epipolar_line_segments, grid_pixels
from workbench.training.observers import ModelOutputs, RunInfo, StepInfo

B, S, H, W = 2, 2, 32, 96
STEPS, EVERY = 5, 2
STEP_LIST = list(range(1, STEPS + 1))
IMAGE_STEPS = [1, 2, 4]  # the first step, then every EVERY


@dataclass
class FakeObjective:  # losses.objective.ObjectiveOutput
    total: torch.Tensor
    terms: dict
    maps: dict


def smooth_images(g, n, H=H, W=W):
    """Images like photographs (smooth, what JPEG is for): (n, 3, H, W) in [-1, 1]."""
    coarse = torch.rand(n, 3, H // 8, W // 8, generator=g) * 2 - 1
    return torch.nn.functional.interpolate(coarse, size=(H, W), mode="bilinear", align_corners=False)


def make_step(step: int, explainability: bool = True, seed: int = 0, H: int = H, W: int = W):
    """A batch, model outputs and objective output with consistent geometry."""
    g = torch.Generator().manual_seed(seed + step)
    K = torch.tensor([[50.0, 0, W / 2 - 0.5], [0, 50.0, H / 2 - 0.5], [0, 0, 1]]).expand(B, 3, 3).clone()
    tgt = smooth_images(g, B, H, W)
    srcs = smooth_images(g, B * S, H, W).reshape(B, S, 3, H, W)
    depth = 6.5 + 1.5 * smooth_images(g, B, H, W)[:, :1]  # 5..8 m
    pose_vec = torch.zeros(B, S, 6)
    pose_vec[:, 0, 2] = -0.3  # source 0 behind (earlier), source 1 ahead
    pose_vec[:, 1, 2] = 0.3
    pose_vec[:, :, 0] = 0.05
    pose_vec[:, :, 4] = 0.01
    T = G.pose_vec_to_mat(pose_vec)  # (B, S, 4, 4)
    gt_T = T.clone()
    gt_T[..., :3, 3] *= 4.0  # GT in metres: 4x the predicted scale
    disps = [1.0 / torch.nn.functional.interpolate(depth, scale_factor=0.5**s, mode="area") for s in range(4)]
    warped, pixels, valid = [], [], []
    for i in range(S):
        r = G.inverse_warp(srcs[:, i], depth, T[:, i], K)
        warped.append(r.warped)
        pixels.append(r.pixels)
        valid.append(r.valid)
    warped, pixels, valid = torch.stack(warped, 1), torch.stack(pixels, 1), torch.stack(valid, 1)
    err = (warped - tgt[:, None]).abs().mean(2, keepdim=True)
    E = G.essential_from_pose(T)  # (B, S, 3, 3)
    E_valid = torch.ones(B, S, dtype=torch.bool)
    E_valid[:, 1] = step % 4 != 0  # no usable E for source 1 on some steps
    maps = {
        "warped": warped,
        "photometric_error": err,
        "epipolar_residual": torch.rand(B, S, 1, H, W, generator=g) * 0.01,
        "epipolar_weight": 1 + torch.rand(B, S, 1, H, W, generator=g),
        "valid": valid,
        "src_pixels": pixels,
    }
    if explainability:
        maps["explainability"] = torch.rand(B, S, 1, H, W, generator=g)
    terms = {f"photometric/{s}": torch.tensor(0.1 * (s + 1) + step) for s in range(4)}
    terms.update({f"smoothness/{s}": torch.tensor(0.01 * (s + 1)) for s in range(4)})
    if explainability:
        terms.update({f"explainability/{s}": torch.tensor(0.02) for s in range(4)})
    terms.update(
        epipolar_weight_mean=torch.tensor(1.2),
        epipolar_weight_max=torch.tensor(3.0),
        epipolar_clip_fraction=torch.tensor(0.001),
    )
    batch = {
        "tgt_img": tgt,
        "src_imgs": srcs,
        "K": K,
        "E_ts": E,
        "E_valid": E_valid,
        "gt_depth": depth * 4.0,
        "gt_motion": (torch.rand(B, 1, H, W, generator=g) > 0.9).to(torch.int64) * 3,
        "gt_T_src_tgt": gt_T,
        "scene_index": torch.zeros(B, dtype=torch.int64),
        "tgt_index": torch.arange(B),
        # the flow cache's Sampson px (variants with needs_flow): drawn last, so the rest is unchanged
        "flow_residual": torch.rand(B, S, 1, H, W, generator=g) * 3.0,
    }
    out = ModelOutputs(disps, pose_vec, T, [maps.get("explainability", torch.zeros(B, S, 1, H, W))[:, :, 0]])
    obj = FakeObjective(torch.tensor(1.0 + step, requires_grad=True) * 1.0, terms, maps)
    info = StepInfo(step, 2e-4, 0.5 + step, 0.1, 40.0, skipped=False, loss=1.0 + step)
    return info, batch, out, obj


@pytest.fixture(scope="module")
def recorded(module_tmp):
    path = module_tmp.mktemp("rec") / "sub" / "run.rrd"
    rec = TrainingRecorder.open(path, run_name="test-run", log_images_every=EVERY)
    rec.on_start(
        RunInfo(
            config={"variant": "ours", "batch_size": B},
            out="runs/x",
            start_step=1,
            total_steps=STEPS,
            variant="ours",
        )
    )
    logged = {}
    for step in range(1, STEPS + 1):  # the trainer counts steps from 1
        info, batch, out, obj = make_step(step)
        rec.on_step(info, batch, out, obj)
        logged[step] = (info, batch, out, obj)
    rec.on_validation(4, 0.75)
    rec.on_end()
    return path, open_recording(path), logged


def test_steps_timelines_and_blueprint(recorded):
    path, r, _ = recorded
    assert r.has_blueprint
    assert not r.truncated
    assert {"step", "wall"} <= set(r.timelines())
    assert r.steps().tolist() == STEP_LIST
    assert r.steps(entity=paths.TARGET_RGB).tolist() == IMAGE_STEPS
    assert "variant" in r.static(paths.RUN_INFO)


def test_scalars_every_step(recorded):
    _, r, logged = recorded
    steps, total = r.scalars(paths.LOSS_TOTAL)
    assert steps.tolist() == STEP_LIST
    np.testing.assert_allclose(total, [1.0 + s for s in STEP_LIST])
    for key in ["photometric/0", "photometric/3", "smoothness/2", "explainability/1"]:
        st, v = r.scalars(paths.term_path(key))
        np.testing.assert_allclose(v, [float(logged[s][3].terms[key]) for s in STEP_LIST], rtol=1e-6)
    for p, expect in [
        (paths.term_path("epipolar_weight_mean"), 1.2),
        (paths.term_path("epipolar_weight_max"), 3.0),
        (paths.term_path("epipolar_clip_fraction"), 0.001),
        (paths.LR, 2e-4),
        (paths.STEP_TIME, 0.1),
        (paths.SAMPLES_PER_S, 40.0),
    ]:
        st, v = r.scalars(p)
        assert st.tolist() == STEP_LIST, p
        np.testing.assert_allclose(v, expect, rtol=1e-6)
    _, g = r.scalars(paths.GRAD_NORM)
    np.testing.assert_allclose(g, [0.5 + s for s in STEP_LIST])
    assert r.scalars(paths.VAL_LOSS)[1].tolist() == [0.75]
    assert "train/epipolar/weight_mean" in r.entities()


def _u8(x):
    return np.clip((x.permute(1, 2, 0).numpy() + 1) * 127.5 + 0.5, 0, 255).astype(np.uint8)


def test_images_round_trip(recorded):
    _, r, logged = recorded
    for step in IMAGE_STEPS:
        _, batch, out, obj = logged[step]
        rgb = r.at(paths.TARGET_RGB, step)
        assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
        # within JPEG tolerance (quality 85, mean absolute error in grey levels)
        assert np.abs(rgb.astype(float) - _u8(batch["tgt_img"][0])).mean() < 4
        for i in range(S):
            src = r.at(paths.src_rgb(i), step)
            assert np.abs(src.astype(float) - _u8(batch["src_imgs"][0, i])).mean() < 4
            warped = r.at(paths.src_map(i, "warped"), step)
            # hard edges where the warp leaves the image ring under JPEG: a looser bound
            assert np.abs(warped.astype(float) - _u8(obj.maps["warped"][0, i])).mean() < 8
            for name in ("photometric_error", "epipolar_residual", "epipolar_weight", "explainability"):
                assert r.at(paths.src_map(i, name), step).shape == (H, W, 3)
            valid = r.at(paths.src_map(i, "valid"), step)
            assert valid.shape == (H, W)
            np.testing.assert_array_equal(valid > 127, obj.maps["valid"][0, i, 0].numpy())
        depth = r.at(paths.TARGET_DEPTH, step)
        want = 1.0 / out.disps[0][0, 0].numpy()
        np.testing.assert_allclose(depth, want, atol=want.max() / DEPTH_PNG_MAX)  # 12-bit PNG
        gtd = r.at(paths.TARGET_GT_DEPTH, step)
        gt = batch["gt_depth"][0, 0].numpy()
        np.testing.assert_allclose(gtd, gt, atol=gt.max() / DEPTH_PNG_MAX)
        mot = r.at(paths.TARGET_GT_MOTION, step)
        np.testing.assert_array_equal(mot, batch["gt_motion"][0, 0].numpy())
        assert r.at(paths.INV_DEPTH, step).shape == (H, W, 3)


def test_flow_residual_and_auto_mask_maps(recorded):
    """The moving-object evidence beside the weight maps: the batch's flow residual per source
    (exact float32, NaN where invalid or without an E) and the auto-mask of the step's warp."""
    from losses.automask import auto_mask_margin

    _, r, logged = recorded
    assert r.steps(entity=paths.src_map(0, "flow_residual")).tolist() == IMAGE_STEPS
    for step in IMAGE_STEPS:
        _, batch, _, obj = logged[step]
        for i in range(S):
            got = r.at(paths.src_map(i, "flow_residual"), step)
            assert got.shape == (H, W) and got.dtype == np.float32
            ok = obj.maps["valid"][0, i, 0].numpy() & bool(batch["E_valid"][0, i])
            want = batch["flow_residual"][0, i, 0].numpy()
            np.testing.assert_array_equal(np.isfinite(got), ok)
            np.testing.assert_allclose(got[ok], want[ok], rtol=1e-6)
            if ok.any():
                assert np.nanstd(got) > 0.1
        mask = r.at(paths.AUTO_MASK, step)
        margin = auto_mask_margin(batch["tgt_img"], batch["src_imgs"], obj.maps["warped"], obj.maps["valid"])
        m = margin[0, 0].numpy()
        np.testing.assert_array_equal(mask > 127, np.isfinite(m) & (m >= 0))
        assert 0 < (mask > 127).mean() < 1  # neither all masked nor none


def test_weight_and_residual_histograms(recorded):
    _, r, logged = recorded
    for step in IMAGE_STEPS:
        _, batch, _, obj = logged[step]
        valid = obj.maps["valid"][0].numpy() & batch["E_valid"][0].numpy().reshape(-1, 1, 1, 1)
        res = r.at(paths.HIST_RESIDUAL, step)
        assert res["values"].sum() == valid.sum()  # every valid pixel of the pairs with an E
        want = np.log10(obj.maps["epipolar_residual"][0].numpy()[valid])
        assert res["abscissa"].min() >= want.min() - 1e-6 and res["abscissa"].max() <= want.max() + 1e-6
        mean = (res["values"] * res["abscissa"]).sum() / res["values"].sum()
        assert mean == pytest.approx(want.mean(), abs=np.diff(res["abscissa"])[0])
        w = r.at(paths.HIST_WEIGHT, step)
        assert w["values"].sum() == valid.sum() and len(w["widths"]) == len(w["values"]) == 40


def test_cameras_points_and_trajectories(recorded):
    _, r, logged = recorded
    _, batch, out, _ = logged[2]
    K = r.at(paths.TARGET_IMAGE, 2)
    np.testing.assert_allclose(K, batch["K"][0].numpy(), rtol=1e-6)
    assert r.series(paths.TARGET_IMAGE).extra["resolution"][0] == (W, H)
    pts = r.series(paths.TARGET_POINTS)
    p = pts.at(2)
    assert p.ndim == 2 and p.shape[1] == 3 and 100 < len(p) <= H * W
    assert pts.extra["colors"][0].shape == (len(pts.values[0]), 4)
    # predicted scene scaled onto the GT (4x): points at 4 x (5..8) m
    assert 19 < p[:, 2].min() and p[:, 2].max() < 33
    for i in range(S):
        T_pred = r.at(paths.src_camera(i), 2)
        T_gt = r.at(paths.gt_src_camera(i), 2)
        want = torch.linalg.inv(batch["gt_T_src_tgt"][0, i].double()).numpy()
        np.testing.assert_allclose(T_gt, want, atol=1e-5)
        np.testing.assert_allclose(T_pred, want, atol=1e-4)  # same pose up to the fitted scale
        np.testing.assert_allclose(r.at(paths.src_image(i), 2), K)
    traj = r.at(paths.TRAJ_PRED, 2)
    assert len(traj) == 1 and traj[0].shape == (S + 1, 3)
    np.testing.assert_allclose(traj[0][S // 2], 0.0, atol=1e-6)  # the target is the origin
    assert r.at(paths.TRAJ_GT, 2)[0].shape == (S + 1, 3)


def test_epipolar_lines_hold_the_warped_pixels(recorded):
    _, r, logged = recorded
    n = 20
    _, batch, _, obj = logged[2]
    grid = r.at(paths.TARGET_GRID, 2)
    assert grid.shape == (n, 2)
    for i in range(S):
        lines = r.at(paths.src_epilines(i), 2)
        warped = r.at(paths.src_warped_pixels(i), 2)
        assert len(lines) == n and warped.shape == (n, 2)
        u, v = grid[:, 0].astype(int), grid[:, 1].astype(int)
        np.testing.assert_allclose(warped, obj.maps["src_pixels"][0, i, :, v, u].T.numpy(), atol=1e-4)
        for seg, pt in zip(lines, warped, strict=True):
            if len(seg) == 0:
                continue
            a, b = seg
            d = b - a
            # distance of the warped pixel from the line through the segment: the warp used the
            # same pose as E, so it lies on its epipolar line
            dist = abs(d[0] * (pt[1] - a[1]) - d[1] * (pt[0] - a[0])) / np.linalg.norm(d)
            assert dist < 0.05
    # step 4: source 1 had no usable E: no lines there
    assert r.series(paths.src_epilines(1)).steps.tolist() == [1, 2]
    assert r.series(paths.src_epilines(0)).steps.tolist() == IMAGE_STEPS


def test_grid_and_line_clipping():
    g = grid_pixels(32, 96, 4, 5)
    assert g.shape == (20, 2) and (g[:, 0] > 0).all() and (g[:, 0] < 95).all() and (g[:, 1] < 31).all()
    K = np.array([[50.0, 0, 47.5], [0, 50, 15.5], [0, 0, 1]])
    T = G.pose_vec_to_mat(torch.tensor([0.3, 0.0, 0.0, 0, 0, 0]))  # pure sideways motion
    E = G.essential_from_pose(T).numpy()
    segs = epipolar_line_segments(E, K, g, 32, 96)
    for seg, (_u, v) in zip(segs, g, strict=True):
        assert seg.shape == (2, 2)
        np.testing.assert_allclose(seg[:, 1], v, atol=1e-4)  # horizontal epipolar lines
        assert {round(seg[0, 0]), round(seg[1, 0])} == {0, 95}


def test_unwritable_path_fails_before_training(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running as a user that can write anywhere (root)")
        with pytest.raises(WorkbenchError, match="locked"):
            TrainingRecorder.open(locked / "run.rrd")
    finally:
        locked.chmod(0o700)


def test_unwritable_place_fails_even_as_root():
    target = Path("/proc/sfmwb-no-such-dir/run.rrd")  # nobody can create folders in /proc
    with pytest.raises(WorkbenchError, match="sfmwb-no-such-dir"):
        TrainingRecorder.open(target)


def test_bad_paths(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(WorkbenchError, match="file"):
        TrainingRecorder.open(f / "run.rrd")  # parent is a file
    with pytest.raises(WorkbenchError, match=r"\.rrd"):
        TrainingRecorder.open(tmp_path / "run.txt")
    (tmp_path / "d.rrd").mkdir()
    with pytest.raises(WorkbenchError, match="folder"):
        TrainingRecorder.open(tmp_path / "d.rrd")


def test_truncated_recording_gives_the_steps_it_holds(recorded, tmp_path):
    path = recorded[0]
    data = Path(path).read_bytes()
    for frac in (0.5, 0.8, 0.97):
        cut = tmp_path / f"cut{frac}.rrd"
        cut.write_bytes(data[: int(len(data) * frac)])
        r = open_recording(cut)
        assert r.truncated
        steps = r.steps().tolist()
        assert steps == sorted(steps) and set(steps) <= set(STEP_LIST)
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"not a recording at all" * 10)
    with pytest.raises(WorkbenchError, match="junk.rrd"):
        open_recording(junk)
    with pytest.raises(WorkbenchError, match="missing.rrd"):
        open_recording(tmp_path / "missing.rrd")
    (tmp_path / "empty.rrd").write_bytes(b"")
    with pytest.raises(WorkbenchError, match="empty"):
        open_recording(tmp_path / "empty.rrd")


def test_recorder_without_explainability_or_gt(tmp_path):
    path = tmp_path / "plain.rrd"
    rec = TrainingRecorder.open(path, log_images_every=1)
    info, batch, out, obj = make_step(1, explainability=False)
    for k in ("gt_depth", "gt_motion", "gt_T_src_tgt"):
        del batch[k]
    rec.on_step(info, batch, out, obj)
    rec.on_end()
    r = open_recording(path)
    ents = set(r.entities())
    assert paths.TARGET_RGB in ents and paths.TARGET_POINTS in ents
    assert paths.TARGET_GT_DEPTH not in ents and paths.gt_src_camera(0) not in ents
    assert paths.src_map(0, "explainability") not in ents


def test_library_import_does_not_pull_rerun():
    code = (
        "import sys; import workbench.recording.paths, workbench.recording.colormaps, workbench.cli; "
        "assert 'rerun' not in sys.modules, 'rerun imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_refuses_to_log_from_a_dataloader_worker(tmp_path, monkeypatch):
    import torch.utils.data

    rec = TrainingRecorder.open(tmp_path / "w.rrd", log_images_every=1)
    monkeypatch.setattr(torch.utils.data, "get_worker_info", lambda: object())  # as inside a worker
    with pytest.raises(RuntimeError, match="DataLoader worker"):
        rec.on_step(*make_step(1))
    monkeypatch.undo()
    rec.on_end()


def test_live_viewer_target(tmp_path):
    """`--record grpc://HOST:PORT` streams to a running viewer's gRPC server."""
    from workbench.recording.stream import grpc_url, is_live_target
    from workbench.recording.viewer import free_port, rerun_command, start_server_process, stop_process_group

    assert is_live_target("grpc://127.0.0.1:9876") and not is_live_target(tmp_path / "x.rrd")
    assert grpc_url("grpc://127.0.0.1:9876") == "rerun+http://127.0.0.1:9876/proxy"
    port = free_port()
    # its own process group, ended as a group: `python -m rerun` is a wrapper whose child (the
    # `rerun` binary) outlived terminate() of the wrapper
    server = start_server_process(
        [*rerun_command(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        import socket
        import time

        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        rec = TrainingRecorder.open(f"grpc://127.0.0.1:{port}", log_images_every=1)
        rec.on_start(None)
        rec.on_step(*make_step(1))
        rec.on_end()
        assert server.poll() is None  # the server took the data and is still serving
    finally:
        stop_process_group(server)
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0  # nothing listens there any more


def test_reader_errors_name_what_is_missing(recorded):
    _, r, _ = recorded
    with pytest.raises(KeyError, match="frame"):
        r.steps("frame")
    with pytest.raises(KeyError, match="no/such"):
        r.series("no/such")
    with pytest.raises(KeyError, match="step 3"):
        r.at(paths.TARGET_RGB, 3)  # no image at step 3


def test_skipped_step_logs_scalars_but_no_images(tmp_path):
    import dataclasses

    path = tmp_path / "skip.rrd"
    rec = TrainingRecorder.open(path, log_images_every=1)
    info, batch, out, obj = make_step(1)
    obj.total = torch.tensor(float("nan"))
    obj.maps["warped"] = obj.maps["warped"] * float("nan")
    rec.on_step(dataclasses.replace(info, skipped=True, loss=float("nan")), batch, out, obj)
    rec.on_step(*make_step(2))
    rec.on_end()
    r = open_recording(path)
    assert r.steps(entity=paths.LOSS_TOTAL).tolist() == [1, 2]
    assert r.steps(entity=paths.TARGET_RGB).tolist() == [2]
