"""`sfmwb essential --size`: E from the full-size originals a prepared scene records, on real
KITTI frames (../shared/data/kitti_odom_06, frames 12-14), and the refusals around it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.support.cli_faults import cli, fails
from workbench.data.caches import ESSENTIAL_CACHE_VERSION, essential_cache_path, load_essential_cache
from workbench.data.folders import load_scene, read_poses_file, write_split
from workbench.data.originals import ORIGINALS_FILE, originals_payload
from workbench.data.resize import scaled_K
from workbench.evaluation.pose import translation_angle
from workbench.geometry_np import relative_pose

K_FULL = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])
FRAMES = (12, 13, 14)
SMALL = (128, 416)


@pytest.fixture
def kitti_scene(shared_data, tmp_path):
    """A prepared-like dataset of one scene: frames 12-14 of KITTI 06 at 128x416, cam.txt scaled,
    originals.json naming the shared full-size frames. -> (root, scene folder, T_world_cam (3,4,4))."""
    src = shared_data / "kitti_odom_06"
    root = tmp_path / "data"
    scene = root / "06"
    scene.mkdir(parents=True)
    originals = [src / "image_2" / f"{f:06d}.png" for f in FRAMES]
    for k, p in enumerate(originals):
        img = cv2.imread(str(p))
        small = cv2.resize(img, (SMALL[1], SMALL[0]), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(scene / f"{k:06d}.png"), small)
    full_size = cv2.imread(str(originals[0])).shape[:2]
    np.savetxt(scene / "cam.txt", scaled_K(K_FULL, full_size, SMALL))
    (scene / ORIGINALS_FILE).write_text(originals_payload(K_FULL, full_size, originals))
    write_split(root, "train", ["06"])
    write_split(root, "val", ["06"])
    poses = read_poses_file(src / "poses" / "06.txt")
    return root, scene, np.stack([poses[f] for f in FRAMES])


def _direction_errors(scene, T_world_cam) -> np.ndarray:
    """Translation-direction error (rad) of each usable cached pair against the true poses."""
    cache = load_essential_cache(load_scene(scene), 3, 1)
    errs = []
    for t, s, st, tv in zip(cache.targets, cache.sources, cache.status, cache.t, strict=True):
        assert st == 0, (t, s, st)
        T_src_tgt = relative_pose(T_world_cam[t], T_world_cam[s])
        errs.append(float(translation_angle(tv[None], T_src_tgt[None, :3, 3])[0]))
    return np.array(errs)


def test_original_size_is_the_default_and_more_accurate(capsys, kitti_scene):
    root, scene, T = kitti_scene
    code, out, err = cli(capsys, "essential", root, "--size", "prepared", "--workers", "1", "--no-progress")
    assert code == 0, err
    meta = load_essential_cache(load_scene(scene), 3, 1).meta
    assert meta["e_frames"]["kind"] == "prepared" and meta["e_frames"]["size"] == list(SMALL)
    small = _direction_errors(scene, T)

    code, out, err = cli(capsys, "essential", root, "--workers", "1", "--no-progress")
    assert code == 0, err
    assert "1 scene(s) computed" in out  # another size: not skipped as valid
    meta = load_essential_cache(load_scene(scene), 3, 1).meta
    assert meta["version"] == ESSENTIAL_CACHE_VERSION
    assert meta["e_frames"]["kind"] == "original" and meta["e_frames"]["size"] == [370, 1226]
    assert np.allclose(meta["e_frames"]["K"], K_FULL)
    full = _direction_errors(scene, T)
    # the full-size E is the better one: well under a degree on each pair, and better on average
    assert full.max() < np.radians(1.0), np.degrees(full)
    assert full.mean() < small.mean(), (np.degrees(full), np.degrees(small))

    code, out, err = cli(capsys, "essential", root, "--workers", "1", "--no-progress")
    assert code == 0 and "0 scene(s) computed, 1 skipped" in out, out


def test_named_size_resizes_the_originals(capsys, kitti_scene):
    root, scene, _ = kitti_scene
    code, _, err = cli(capsys, "essential", root, "--size", "185x613", "--workers", "1", "--no-progress")
    assert code == 0, err
    frames = load_essential_cache(load_scene(scene), 3, 1).meta["e_frames"]
    assert frames["kind"] == "resized" and frames["size"] == [185, 613]
    assert np.allclose(frames["K"], scaled_K(K_FULL, (370, 1226), (185, 613)), atol=1e-5)


@pytest.mark.parametrize("value", ["big", "0x10", "10x", "-5x20", "99999x10"])
def test_a_bad_size_is_refused_by_the_option(capsys, kitti_scene, value):
    root, scene, _ = kitti_scene
    code, _, err = cli(capsys, "essential", root, "--size", value)  # argparse's exit status
    assert code == 2
    assert "argument --size" in err and "Traceback" not in err
    assert not essential_cache_path(scene, 3, 1).exists()


def test_missing_originals_are_named_with_the_way_on(capsys, kitti_scene, tmp_path):
    root, scene, _ = kitti_scene
    moved = tmp_path / "moved"
    shutil.copytree(scene, moved)  # a scene whose originals.json names files that are gone
    payload = json.loads((scene / ORIGINALS_FILE).read_text())
    payload["frames"][1] = str(tmp_path / "nowhere" / "000013.png")
    (scene / ORIGINALS_FILE).write_text(json.dumps(payload))
    line = fails(
        capsys, "essential", root, "--workers", "1", needles=(ORIGINALS_FILE, "000013.png", "--size prepared")
    )
    assert "missing" in line
    assert not essential_cache_path(scene, 3, 1).exists()
    code, _, err = cli(capsys, "essential", root, "--size", "prepared", "--workers", "1", "--no-progress")
    assert code == 0, err


@pytest.mark.parametrize(
    "damage, needle",
    [
        (lambda d: d.update(frames=d["frames"][:2]), "names 2 original frames but the scene has 3"),
        (lambda d: d.update(K=[[1, 0], [0, 1]]), "K must be 3x3"),
        (lambda d: d.update(format="other"), "not an originals file"),
    ],
)
def test_a_damaged_originals_file_is_one_line(capsys, kitti_scene, damage, needle):
    root, scene, _ = kitti_scene
    payload = json.loads((scene / ORIGINALS_FILE).read_text())
    damage(payload)
    (scene / ORIGINALS_FILE).write_text(json.dumps(payload))
    fails(capsys, "essential", root, "--workers", "1", needles=(str(scene / ORIGINALS_FILE), needle))
    assert not essential_cache_path(scene, 3, 1).exists()


def test_a_cache_of_the_previous_version_is_refused_saying_how_to_rebuild(capsys, kitti_scene, tmp_path):
    root, scene, _ = kitti_scene
    code, _, err = cli(capsys, "essential", root, "--workers", "1", "--no-progress")
    assert code == 0, err
    path = essential_cache_path(scene, 3, 1)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    meta["version"] = ESSENTIAL_CACHE_VERSION - 1
    del meta["e_frames"]
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    argv = ["train", root, "--out", tmp_path / "run", "--variant", "ours", "--steps", "1"]
    line = fails(capsys, *argv, needles=(str(path), "older sfmwb", "--force"))
    assert f"sfmwb essential {root}" in line
    assert not (tmp_path / "run" / "last.pt").exists()


def test_prepare_records_the_originals_and_essential_reads_them(capsys, shared_data, tmp_path):
    """prepare kitti-odometry writes originals.json (the full-size frames it read, their K); the
    default `sfmwb essential` computes E from them."""
    out = tmp_path / "o6"
    code, _, err = cli(
        capsys,
        "prepare",
        "kitti-odometry",
        shared_data / "kitti_odom_06",
        "--min-parallax",
        "0",
        "--out",
        out,
    )
    assert code == 0, err
    payload = json.loads((out / "06" / ORIGINALS_FILE).read_text())
    assert payload["image_size"] == [370, 1226]
    assert np.allclose(payload["K"], K_FULL)
    want = [str((shared_data / "kitti_odom_06" / "image_2" / f"{f:06d}.png").resolve()) for f in FRAMES]
    assert [str(Path(p).resolve()) for p in payload["frames"]] == want
    code, out_text, err = cli(capsys, "essential", out, "--workers", "1", "--no-progress")
    assert code == 0, err
    frames = load_essential_cache(load_scene(out / "06"), 3, 1).meta["e_frames"]
    assert frames["kind"] == "original" and frames["size"] == [370, 1226]


def test_prepare_video_of_a_folder_records_its_frames_as_originals(capsys, shared_data, tmp_path):
    src = shared_data / "kitti_odom_06" / "image_2"
    out = tmp_path / "v"
    code, _, err = cli(
        capsys,
        "prepare",
        "video",
        src,
        "--out",
        out,
        "--fx",
        "707.0912",
        "--min-parallax",
        "0",
        "--height",
        "128",
        "--width",
        "416",
    )
    assert code == 0, err
    (scene,) = [p for p in out.iterdir() if p.is_dir()]
    payload = json.loads((scene / ORIGINALS_FILE).read_text())
    assert len(payload["frames"]) == len(load_scene(scene)) == 4
    assert payload["image_size"] == [370, 1226] and payload["K"][0][0] == pytest.approx(707.0912)
