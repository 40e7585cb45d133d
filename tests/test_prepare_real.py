"""`sfmwb prepare` on the real camera samples of ../shared/data (a few frames of each, copied to
tmp_path where a test damages them), and the sequence-folder readers of depth that real sensors
give for a subset of frames only."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main
from workbench.data import kitti
from workbench.data.folders import load_scene

SHARED = Path(__file__).parents[1].parent / "shared" / "data"
DATE, DRIVE = "2011_09_26", "2011_09_26_drive_0000_sync"


def _need(folder: str) -> Path:
    path = SHARED / folder
    if not path.is_dir():
        pytest.skip(f"real data sample {folder} not present at {path}")
    return path


def _kitti_raw_copy(dst: Path, frames: range) -> Path:
    """A KITTI raw tree in `dst` with `frames` of the shared drive (images, and scans where the
    sample has them: every third frame)."""
    src = _need("kitti_raw_0926")
    for f in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
        (dst / DATE).mkdir(parents=True, exist_ok=True)
        shutil.copy(src / DATE / f, dst / DATE / f)
    for sub, ext in (("image_02", "png"), ("velodyne_points", "bin")):
        (dst / DATE / DRIVE / sub / "data").mkdir(parents=True)
        for i in frames:
            p = src / DATE / DRIVE / sub / "data" / f"{i:010d}.{ext}"
            if p.is_file():
                shutil.copy(p, dst / DATE / DRIVE / sub / "data" / p.name)
    return dst


def _nothing_written(out: Path) -> bool:
    """No scene, no partial folder, no split file left in `out`."""
    return not out.exists() or not any(out.iterdir())


def _prepare_raw(raw: Path, out: Path, *extra: str) -> int:
    """prepare kitti-raw of camera 02, every frame kept (--min-parallax 0) unless `extra` says."""
    motion = [] if "--min-parallax" in extra else ["--min-parallax", "0"]
    return main(["prepare", "kitti-raw", str(raw), "--out", str(out), "--cams", "2", *motion, *extra])


class TestKittiRawVelodyne:
    def test_depth_for_the_frames_with_a_scan(self, tmp_path, capsys):
        raw = _kitti_raw_copy(tmp_path / "raw", range(7))
        out = tmp_path / "data"
        assert _prepare_raw(raw, out) == 0
        assert "velodyne depth (velodyne_x) for 3 of 7 frames" in capsys.readouterr().out
        scene = load_scene(out / f"{DRIVE}_02")
        assert len(scene) == 7
        assert scene.depth_frames == (0, 3, 6)
        assert scene.has_depth and scene.has_depth_at(3) and not scene.has_depth_at(1)
        d = scene.read_depth(3)
        assert d.shape == (128, 416) and d.dtype == np.float32
        # projected at the output size with the scaled P: each point sits on the full-size
        # projection of the same scan (pixel centres mapped by the resize), to the millimetre
        full = kitti.raw_depth_map(raw, DATE, DRIVE, 3, 2, pixel_offset=0)
        ys, xs = np.nonzero(d)
        assert len(ys) > 5000 and 3 < np.median(d[ys, xs]) < 80
        H, W = full.shape
        fy = np.rint((ys + 0.5) * H / 128 - 0.5).astype(int)
        fx = np.rint((xs + 0.5) * W / 416 - 0.5).astype(int)
        hits = 0
        for y, x, yy, xx in zip(ys, xs, fy, fx, strict=True):
            block = full[max(0, yy - 2) : yy + 3, max(0, xx - 2) : xx + 3]
            hits += bool(np.any(np.abs(block[block > 0] - d[y, x]) < 1e-3))
        assert hits / len(ys) > 0.99

    def test_camera_z(self, tmp_path):
        raw = _kitti_raw_copy(tmp_path / "raw", range(3))
        assert _prepare_raw(raw, tmp_path / "x") == 0
        assert _prepare_raw(raw, tmp_path / "z", "--gt-depth", "camera-z") == 0
        x = load_scene(tmp_path / "x" / f"{DRIVE}_02").read_depth(0)
        z = load_scene(tmp_path / "z" / f"{DRIVE}_02").read_depth(0)
        both = (x > 0) & (z > 0)
        # the camera sits ~0.27 m ahead of the velodyne: z is smaller than x by about that
        assert 0.2 < np.median(x[both] - z[both]) < 0.35

    def test_damaged_scan_names_the_file_and_writes_nothing(self, tmp_path, capsys):
        raw = _kitti_raw_copy(tmp_path / "raw", range(4))
        scan = raw / DATE / DRIVE / "velodyne_points" / "data" / "0000000003.bin"
        scan.write_bytes(scan.read_bytes()[:-6])  # not a whole number of points
        out = tmp_path / "data"
        assert _prepare_raw(raw, out) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and str(scan) in err[0]
        assert _nothing_written(out)

    def test_missing_velo_calibration_names_the_file(self, tmp_path, capsys):
        raw = _kitti_raw_copy(tmp_path / "raw", range(4))
        (raw / DATE / "calib_velo_to_cam.txt").unlink()
        assert _prepare_raw(raw, tmp_path / "data") == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "calib_velo_to_cam.txt" in err[0]
        assert _nothing_written(tmp_path / "data")


@pytest.fixture(scope="module")
def subset_data(tmp_path_factory):
    """A prepared 7-frame KITTI raw scene at 64x208 with depth at frames 0, 3, 6."""
    tmp = tmp_path_factory.mktemp("subset")
    raw = _kitti_raw_copy(tmp / "raw", range(7))
    out = tmp / "data"
    assert _prepare_raw(raw, out, "--height", "64", "--width", "208") == 0
    return out


class TestDepthSubset:
    """Consumers of depth/ on a scene where only some frames have it."""

    def test_eval_items_only_frames_with_depth(self, subset_data):
        from workbench.evaluation.items import folder_items

        items = folder_items(subset_data, "all")
        assert [it.key[1] for it in items] == ["000000", "000003", "000006"]
        assert all(it.load_gt().shape == (64, 208) for it in items)

    def test_heldout_counts_scored_frames(self, subset_data):
        import torch

        from workbench.training.heldout import heldout_depth_score, scenes_with_depth

        scenes = scenes_with_depth([load_scene(subset_data / f"{DRIVE}_02")])
        assert len(scenes) == 1

        class Flat(torch.nn.Module):
            def forward(self, x):
                return [torch.ones(x.shape[0], 1, x.shape[2], x.shape[3])]

        r = heldout_depth_score(Flat(), scenes, 64, 208, torch.device("cpu"))
        assert r["images"] == 3 and r["abs_rel"] > 0

    def test_snippet_batches_zero_depth_where_missing(self, subset_data):
        from workbench.data.dataset import SnippetDataset

        ds = SnippetDataset(subset_data, None, 64, 208, ground_truth=True)
        assert ds.has_depth
        by_target = {int(ds[k]["tgt_index"]): ds[k]["gt_depth"] for k in range(len(ds))}
        assert set(by_target) == {1, 2, 3, 4, 5}
        assert by_target[3].shape == (1, 64, 208) and (by_target[3] > 0).sum() > 1000
        assert all(float(by_target[t].abs().sum()) == 0.0 for t in (1, 2, 4, 5))
