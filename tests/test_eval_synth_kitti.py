"""End to end on the synthetic world's KITTI raw tree: prepare kitti-raw (train and test splits),
`sfmwb predict` (depth.npy + frames.txt), eval depth with ground truth
from the simulated LiDAR."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_eval_cli import _checkpoint

from workbench.cli import main
from workbench.data.folders import load_scene, read_split
from workbench.data.kitti import read_eigen_files


@pytest.fixture(scope="module")
def synth_raw(make_synth, module_tmp):
    return make_synth(
        module_tmp.mktemp("synth_kitti_raw"), layout="kitti-raw", scenes=3, frames=6, val_scenes=1
    )


def test_prepare_predict_eval(synth_raw, tmp_path):
    raw = synth_raw
    val = read_split(raw, "val")
    (tmp_path / "test_scenes.txt").write_text("".join(v.removesuffix("_sync") + "\n" for v in val))
    (tmp_path / "static.txt").write_text("")
    data = tmp_path / "data"
    assert (
        main(
            [
                "prepare",
                "kitti-raw",
                str(raw),
                "--out",
                str(data),
                "--test-scenes",
                str(tmp_path / "test_scenes.txt"),
                "--static-frames",
                str(tmp_path / "static.txt"),
                "--height",
                "32",
                "--width",
                "96",
            ]
        )
        == 0
    )
    scenes = sorted(read_split(data, "train") + read_split(data, "val"))
    assert scenes == sorted(f"{d}_02" for d in read_split(raw, "train"))  # the test drive is excluded
    assert all(len(load_scene(data / s)) == 6 for s in scenes)

    test = tmp_path / "test"
    split = raw / "test_files.txt"
    assert (
        main(
            [
                "prepare",
                "kitti-raw",
                str(raw),
                "--out",
                str(test),
                "--split",
                "test",
                "--test-files",
                str(split),
                "--height",
                "32",
                "--width",
                "96",
            ]
        )
        == 0
    )
    entries = read_eigen_files(split)
    # `sfmwb predict` on the prepared test scenes: frames.txt names them '<drive>_02 <frame>'
    ckpt = _checkpoint(tmp_path / "m.pt")
    pred_dir = tmp_path / "pred"
    assert main(["predict", str(ckpt), str(test), "--out", str(pred_dir), "--device", "cpu"]) == 0
    assert len((pred_dir / "frames.txt").read_text().splitlines()) == len(entries)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert (
        main(
            [
                "eval",
                "depth",
                "--kitti-raw",
                str(raw),
                "--split",
                str(split),
                "--predictions",
                str(pred_dir / "depth.npy"),
                "--json",
                str(a),
                "--no-progress",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "eval",
                "depth",
                "--kitti-raw",
                str(raw),
                "--split",
                str(split),
                "--checkpoint",
                str(ckpt),
                "--json",
                str(b),
                "--no-progress",
            ]
        )
        == 0
    )
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["n_images"] == rb["n_images"] == len(entries)
    for k in ("abs_rel", "rmse", "a1"):
        assert ra[k] == pytest.approx(rb[k], rel=1e-4)  # same frames, same resize: same numbers


def test_lidar_ground_truth_matches_rendered_depth(synth_raw, tmp_path):
    """The rendered dense depth scored against the LiDAR ground truth: near perfect with plain
    rounding (the synthetic camera has integer pixel centres), worse with the devkit's -1."""
    raw = synth_raw
    split = raw / "test_files.txt"
    entries = read_eigen_files(split)
    dense = []
    for e in entries:
        d = np.load(raw / e.date / e.drive / "depth_02" / "data" / f"{e.frame:010d}.npy")
        dense.append(np.where(d > 0, d, 1000.0))  # sky: beyond the cap
    np.save(tmp_path / "dense.npy", np.stack(dense).astype(np.float32))
    out = {}
    for offset, kind in (("0", "camera-z"), ("1", "camera-z"), ("0", "velodyne-x")):
        f = tmp_path / f"r{offset}{kind}.json"
        assert (
            main(
                [
                    "eval",
                    "depth",
                    "--kitti-raw",
                    str(raw),
                    "--split",
                    str(split),
                    "--predictions",
                    str(tmp_path / "dense.npy"),
                    "--gt-pixel-offset",
                    offset,
                    "--gt-depth",
                    kind,
                    "--no-median-scaling",
                    "--json",
                    str(f),
                    "--no-progress",
                ]
            )
            == 0
        )
        rep = out[offset, kind] = json.loads(f.read_text())
        assert rep["protocol"]["gt_pixel_offset"] == int(offset) and rep["protocol"]["gt_depth"] == kind
    # the rendered z-depth against camera-z ground truth: near perfect with plain rounding
    assert out["0", "camera-z"]["abs_rel"] < 0.05 and out["0", "camera-z"]["a1"] > 0.95
    assert out["0", "camera-z"]["abs_rel"] < out["1", "camera-z"]["abs_rel"]
    # the published convention (velodyne forward distance) is not the camera's z: further off
    assert out["0", "camera-z"]["abs_rel"] < out["0", "velodyne-x"]["abs_rel"]


def test_sfmwb_predict_on_the_split_list_then_eval(synth_raw, tmp_path):
    """`sfmwb predict CKPT test_files.txt` (rows in the list's order, frames.txt naming the
    image folders) scored by `sfmwb eval depth --kitti-raw`, with and without frames.txt."""
    raw = synth_raw
    split = raw / "test_files.txt"
    ckpt = _checkpoint(tmp_path / "m.pt")
    pred = tmp_path / "pred"
    assert main(["predict", str(ckpt), str(split), "--out", str(pred), "--device", "cpu"]) == 0
    assert (pred / "frames.txt").read_text().split()[0].endswith("/image_02/data")
    a, b, c = (tmp_path / f"{k}.json" for k in "abc")
    assert (
        main(
            [
                "eval",
                "depth",
                "--kitti-raw",
                str(raw),
                "--split",
                str(split),
                "--predictions",
                str(pred / "depth.npy"),
                "--json",
                str(a),
                "--no-progress",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "eval",
                "depth",
                "--kitti-raw",
                str(raw),
                "--split",
                str(split),
                "--checkpoint",
                str(ckpt),
                "--json",
                str(b),
                "--no-progress",
            ]
        )
        == 0
    )
    (pred / "frames.txt").unlink()  # SfMLearner's case: rows in the split's order
    assert (
        main(
            [
                "eval",
                "depth",
                "--kitti-raw",
                str(raw),
                "--split",
                str(split),
                "--predictions",
                str(pred / "depth.npy"),
                "--json",
                str(c),
                "--no-progress",
            ]
        )
        == 0
    )
    ra, rb, rc = (json.loads(f.read_text()) for f in (a, b, c))
    assert ra["n_images"] == rb["n_images"] == rc["n_images"] == len(read_eigen_files(split))
    for k in ("abs_rel", "sq_rel", "rmse", "a1"):
        assert ra[k] == pytest.approx(rb[k], rel=1e-4) and ra[k] == pytest.approx(rc[k], rel=1e-6)
