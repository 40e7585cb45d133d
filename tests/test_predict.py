"""`sfmwb predict`: SfMLearner's depth .npy, frames.txt, PNGs, snippet pose files; load_model."""

import cv2
import numpy as np
import pytest
import torch
from support.cli_faults import cli, error_line

from models.arch import build_networks
from workbench.cli import main
from workbench.data.folders import list_scenes, read_image
from workbench.geometry import euler_to_rotation
from workbench.inference import (
    center_crop_to_aspect,
    load_model,
    rotation_to_quaternion,
    snippet_poses_from_first,
)
from workbench.training.checkpoint import make_checkpoint, save_checkpoint
from workbench.training.config import TrainConfig

H, W = 32, 96


@pytest.fixture(scope="module")
def data(make_synth, module_tmp):
    return make_synth(module_tmp.mktemp("predict_data"), scenes=2, frames=5, height=H, width=W, val_scenes=1)


@pytest.fixture(scope="module")
def ckpt(module_tmp):
    """A checkpoint of freshly initialised networks (BN in eval mode: running stats 0/1)."""
    arch = {
        "depth_net": "DispNet",
        "depth_batch_norm": True,
        "normalize_output": True,
        "pose_net": "PoseNet",
        "pose_batch_norm": True,
        "num_views": 3,
    }
    torch.manual_seed(0)
    depth, pose = build_networks(arch)
    cfg = TrainConfig(variant="ours", height=H, width=W)
    path = module_tmp.mktemp("ckpt") / "c.pt"
    save_checkpoint(
        path,
        make_checkpoint(
            step=5,
            variant="ours",
            config=cfg.to_dict(),
            arch=arch,
            depth_net=depth.state_dict(),
            pose_net=pose.state_dict(),
        ),
    )
    return path


def quat_to_rotation(q):
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        R = euler_to_rotation(torch.from_numpy(rng.uniform(-3, 3, 3))).numpy()
        q = rotation_to_quaternion(R)
        assert abs(np.linalg.norm(q) - 1) < 1e-12 and q[3] >= 0
        np.testing.assert_allclose(quat_to_rotation(q), R, atol=1e-10)


def test_snippet_poses_relative_to_first_frame():
    from workbench.geometry import pose_vec_to_mat

    T = pose_vec_to_mat(
        torch.tensor([[0.1, 0, 1.0, 0, 0.05, 0], [-0.1, 0, -1.0, 0, -0.04, 0]], dtype=torch.float64)
    ).numpy()
    P = snippet_poses_from_first(T)  # frames: src0, tgt, src1
    np.testing.assert_allclose(P[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(P[1], T[0], atol=1e-12)  # target in src0's frame = T_src0_tgt
    np.testing.assert_allclose(P[2], T[0] @ np.linalg.inv(T[1]), atol=1e-12)


def test_center_crop_to_aspect():
    img = np.zeros((100, 600, 3), np.uint8)
    img[:, 300] = 255
    c = center_crop_to_aspect(img, 128, 416)
    assert c.shape == (100, 325, 3)
    x0 = (600 - 325) // 2
    assert c[:, 300 - x0].min() == 255 and c.sum() == 255 * 3 * 100  # centred: the marked column survives
    assert center_crop_to_aspect(np.zeros((400, 416)), 128, 416).shape == (128, 416)


def test_predict_sequence_folders(data, ckpt, tmp_path):
    out = tmp_path / "out"
    assert main(["predict", str(ckpt), str(data), "--out", str(out), "--png", "--poses"]) == 0
    scenes = list_scenes(data)
    depth = np.load(out / "depth.npy")
    rows = (out / "frames.txt").read_text().splitlines()
    assert depth.shape == (10, H, W) and depth.dtype == np.float32 and (depth > 0).all()
    assert rows == [f"{sc.name} {sc.frame_stem(i)}" for sc in scenes for i in range(len(sc))]
    model = load_model(ckpt, device="cpu")
    np.testing.assert_allclose(depth[6], model.predict_depth([scenes[1].read_image(1)])[0], rtol=1e-5)
    assert (out / "png" / scenes[0].name / "000000.png").is_file()
    png = cv2.imread(str(out / "png" / scenes[0].name / "000003.png"))
    assert png.shape == (H, W, 3)
    # poses: snippets with targets 1..3 -> files named after their first frames 0..2
    files = sorted((out / "poses" / scenes[0].name).iterdir())
    assert [f.name for f in files] == ["000000.txt", "000001.txt", "000002.txt"]
    lines = np.loadtxt(files[1])
    assert lines.shape == (3, 8)
    np.testing.assert_allclose(lines[0, 1:], [0, 0, 0, 0, 0, 0, 1], atol=1e-9)
    T = model.predict_poses([scenes[0].read_image(i) for i in (1, 2, 3)])
    np.testing.assert_allclose(lines[1, 1:4], T[0][:3, 3], atol=1e-8)  # target in the first frame
    np.testing.assert_allclose(quat_to_rotation(lines[1, 4:]), T[0][:3, :3], atol=1e-7)
    assert list(lines[:, 0]) == [1.0, 2.0, 3.0]  # no times.txt: frame numbers


def test_predict_split_list_keeps_its_order(data, ckpt, tmp_path):
    scenes = list_scenes(data)
    rel = [f"{scenes[1].name}/000004.png", f"{scenes[0].name}/000002.png"]
    lst = tmp_path / "list.txt"
    lst.write_text("\n".join(rel) + "\n")
    out = tmp_path / "out"
    assert main(["predict", str(ckpt), str(lst), "--root", str(data), "--out", str(out)]) == 0
    assert (out / "frames.txt").read_text().splitlines() == [
        f"{scenes[1].name} 000004",
        f"{scenes[0].name} 000002",
    ]
    depth = np.load(out / "depth.npy")
    model = load_model(ckpt, device="cpu")
    np.testing.assert_allclose(depth[1], model.predict_depth([read_image(data / rel[1])])[0], rtol=1e-5)


def test_predict_plain_folder_is_centre_cropped(ckpt, tmp_path, capsys):
    folder = tmp_path / "imgs"
    folder.mkdir()
    rng = np.random.default_rng(0)
    wide = rng.integers(0, 255, (60, 400, 3), dtype=np.uint8)
    cv2.imwrite(str(folder / "a.png"), wide)
    cv2.imwrite(str(folder / "b.jpg"), rng.integers(0, 255, (90, 120, 3), dtype=np.uint8))
    out = tmp_path / "out"
    assert main(["predict", str(ckpt), str(folder), "--out", str(out)]) == 0
    depth = np.load(out / "depth.npy")
    assert depth.shape == (2, H, W)
    model = load_model(ckpt, device="cpu")
    rgb = cv2.cvtColor(wide, cv2.COLOR_BGR2RGB)
    crop = center_crop_to_aspect(rgb, H, W)
    assert crop.shape[1] == 180
    np.testing.assert_allclose(depth[0], model.predict_depth([crop])[0], rtol=1e-5)
    assert main(["predict", str(ckpt), str(folder), "--out", str(out), "--poses"]) == 2
    assert "--poses needs a sequence-folder dataset" in capsys.readouterr().err


def test_predict_bad_inputs(ckpt, tmp_path, capsys):
    code, _, err = cli(capsys, "predict", ckpt, tmp_path / "nope", "--out", tmp_path / "o")
    assert code == 2  # refused as the option is read
    assert f"argument DATA: no such file or folder: '{tmp_path / 'nope'}'" in error_line(err)
    assert not (tmp_path / "o").exists()
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["predict", str(bad), str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "bad.pt: not a readable checkpoint" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# --out is written whole and owned
# --------------------------------------------------------------------------------------------


def _files(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_predict_out_is_marked_and_replaced_only_when_complete(data, ckpt, tmp_path, capsys, monkeypatch):
    import json

    import workbench.commands.predict as predict_cmd

    out = tmp_path / "pred"
    assert main(["predict", str(ckpt), str(data), "--out", str(out), "--poses"]) == 0
    marker = json.loads((out / ".sfmwb-predictions.json").read_text())
    assert marker["images"] == 10 and marker["snippet_pose_files"] > 0
    assert marker["checkpoint"] == str(ckpt.resolve())
    before = _files(out)
    capsys.readouterr()

    # a run that fails in the pose phase (after its depth) leaves the old predictions whole:
    # never new depth beside the old model's poses
    def failing(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(predict_cmd, "write_snippet_poses", failing)
    assert main(["predict", str(ckpt), str(data), "--out", str(out), "--poses", "--png"]) == 2
    line = error_line(capsys.readouterr().err)
    assert line.startswith(f"error: {out}: ") and "no space left" in line.lower(), line
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pred"]  # no half-written folder beside it
    monkeypatch.undo()

    # a complete second run replaces it (its own output)
    assert main(["predict", str(ckpt), str(data), "--out", str(out), "--png"]) == 0
    assert (out / "png").is_dir() and not (out / "poses").exists()


def test_predict_refuses_an_out_folder_holding_the_users_files(data, ckpt, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    (out / "depth.npy").write_bytes(b"my own array")
    assert main(["predict", str(ckpt), str(data), "--out", str(out)]) == 2
    line = error_line(capsys.readouterr().err)
    assert line.startswith(f"error: {out}: holds files sfmwb predict did not write")
    assert "depth.npy, notes.txt" in line
    assert _files(out) == {"notes.txt": b"my notes", "depth.npy": b"my own array"}
    # an empty folder is fine
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["predict", str(ckpt), str(data), "--out", str(empty)]) == 0
    assert (empty / "depth.npy").is_file()
