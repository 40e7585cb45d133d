"""The per-scene five-point cache and `sfmwb essential`: files written, reruns, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from support.cli_faults import cli, error_line

from workbench.cli import main
from workbench.data.folders import load_scene, read_image
from workbench.errors import WorkbenchError
from workbench.fivepoint import cache_path, compute_pairs, load_essential_cache
from workbench.fivepoint_kernels import STATUS_OK, STATUS_UNREADABLE

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
KITTI = DATA / "kitti_odom_06"
K_KITTI = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])

pytestmark = pytest.mark.skipif(not KITTI.is_dir(), reason=f"{KITTI} absent (real KITTI sample)")

H, W = 128, 416


def _scene(folder: Path, frames=(12, 13, 14, 17)) -> None:
    """A sequence-folder scene of KITTI frames resized to 128x416, K scaled to match."""
    folder.mkdir(parents=True)
    for k, i in enumerate(frames):
        img = read_image(KITTI / "image_2" / f"{i:06d}.png")
        sx, sy = W / img.shape[1], H / img.shape[0]
        small = cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(folder / f"{k:06d}.png"), cv2.cvtColor(small, cv2.COLOR_RGB2BGR))
    K = K_KITTI.copy()
    K[0, 0] *= sx
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 1] *= sy
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    np.savetxt(folder / "cam.txt", K)


@pytest.fixture(scope="module")
def dataset(module_tmp) -> Path:
    root = module_tmp.mktemp("kitti_small")
    _scene(root / "a")
    _scene(root / "b", frames=(14, 13, 12))
    (root / "train.txt").write_text("a\n")
    (root / "val.txt").write_text("b\n")
    return root


@pytest.fixture
def fresh(dataset, tmp_path) -> Path:
    root = tmp_path / "data"
    shutil.copytree(dataset, root)
    return root


def test_cli_writes_cache_json_and_skips_on_rerun(fresh, tmp_path, capsys):
    report = tmp_path / "report.json"
    assert main(["essential", str(fresh), "--workers", "2", "--json", str(report), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "2 scene(s) computed" in out
    f = fresh / "a" / "essential_L3_s1.npz"
    assert f.is_file()
    with np.load(f, allow_pickle=False) as z:
        assert set(z.files) == {"targets", "sources", "E", "R", "t", "inliers", "status", "meta"}
        assert z["status"].dtype == np.int8
        np.testing.assert_array_equal(z["targets"], [1, 1, 2, 2])
        np.testing.assert_array_equal(z["sources"], [0, 2, 1, 3])
        meta = json.loads(str(z["meta"]))
    assert meta["frames"] == ["000000.png", "000001.png", "000002.png", "000003.png"]
    assert meta["image_size"] == [H, W]

    scene = load_scene(fresh / "a")
    cache = load_essential_cache(scene, 3, 1)
    assert np.all(cache.status == STATUS_OK), cache.status
    assert np.all(cache.inliers > 50)
    np.testing.assert_allclose(np.linalg.svd(cache.E)[1][:, :2], 1.0, atol=1e-6)
    E, valid = cache.for_snippet(1, [0, 2])
    assert E.shape == (2, 3, 3) and E.dtype == np.float32 and valid.dtype == bool and valid.all()

    rep = json.loads(report.read_text())
    assert len(rep["pairs"]) == 4 + 2
    rec = rep["pairs"][0]
    assert set(rec) >= {"scene", "target", "source", "status", "inliers", "E", "R", "t"}
    assert np.asarray(rec["E"]).shape == (3, 3) and np.asarray(rec["t"]).shape == (3,)

    mtime = f.stat().st_mtime_ns
    assert main(["essential", str(fresh), "--workers", "1", "--no-progress"]) == 0
    assert "0 scene(s) computed, 2 skipped" in capsys.readouterr().out
    assert f.stat().st_mtime_ns == mtime
    assert main(["essential", str(fresh), "--workers", "1", "--force", "--no-progress"]) == 0
    assert "2 scene(s) computed" in capsys.readouterr().out
    assert f.stat().st_mtime_ns != mtime


def test_missing_cache_tells_the_user_what_to_run(fresh):
    with pytest.raises(WorkbenchError, match=r"essential_L3_s1\.npz.*sfmwb essential"):
        load_essential_cache(load_scene(fresh / "a"), 3, 1)


def test_cache_of_another_dataset_version_is_refused(fresh, capsys):
    assert main(["essential", str(fresh / "a"), "--workers", "1", "--no-progress"]) == 0
    scene = load_scene(fresh / "a")
    load_essential_cache(scene, 3, 1)
    # Another version: new intrinsics.
    K = np.loadtxt(fresh / "a" / "cam.txt")
    K[0, 0] *= 1.01
    np.savetxt(fresh / "a" / "cam.txt", K)
    with pytest.raises(WorkbenchError, match=r"a/essential_L3_s1\.npz.*another version.*K"):
        load_essential_cache(load_scene(fresh / "a"), 3, 1)
    # Another version: a frame added.
    shutil.copy(fresh / "a" / "000003.png", fresh / "a" / "000004.png")
    with pytest.raises(WorkbenchError, match="frames"):
        load_essential_cache(load_scene(fresh / "a"), 3, 1)
    # The command sees the cache is stale and recomputes it.
    capsys.readouterr()
    assert main(["essential", str(fresh / "a"), "--workers", "1", "--no-progress"]) == 0
    assert "1 scene(s) computed" in capsys.readouterr().out
    assert len(load_essential_cache(load_scene(fresh / "a"), 3, 1)) == 6


def test_damaged_cache_is_refused(fresh):
    cache_path(fresh / "a", 3, 1).write_bytes(b"not a zip file")
    with pytest.raises(WorkbenchError, match="unreadable five-point cache"):
        load_essential_cache(load_scene(fresh / "a"), 3, 1)


def test_unreadable_image_gives_status_3_and_a_warning(fresh, capsys):
    (fresh / "a" / "000003.png").write_bytes(b"garbage")
    assert main(["essential", str(fresh / "a"), "--workers", "1", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "000003.png" in err and "unreadable" in err
    cache = load_essential_cache(load_scene(fresh / "a"), 3, 1)
    k = cache.pair_index(2, 3)
    assert cache.status[k] == STATUS_UNREADABLE
    E, valid = cache.for_snippet(2, [1, 3])
    assert valid.tolist() == [True, False]
    assert np.all(E[1] == 0)


def test_missing_cam_txt_names_the_file(fresh, capsys):
    (fresh / "b" / "cam.txt").unlink()
    assert main(["essential", str(fresh), "--no-progress"]) == 2
    assert "b/cam.txt: missing" in capsys.readouterr().err


def test_missing_dataset_and_bad_options(tmp_path, capsys):
    code, _, err = cli(capsys, "essential", tmp_path / "nope")  # refused as the option is read
    assert code == 2
    assert f"argument DATA: no such folder: '{tmp_path / 'nope'}'" in error_line(err)
    assert main(["essential", str(tmp_path), "--length", "4"]) == 2
    assert "odd" in capsys.readouterr().err


def test_snippet_at_the_edge_names_the_cache(fresh):
    assert main(["essential", str(fresh / "a"), "--workers", "1", "--no-progress"]) == 0
    cache = load_essential_cache(load_scene(fresh / "a"), 3, 1)
    with pytest.raises(WorkbenchError, match=r"essential_L3_s1\.npz.*edge"):
        cache.for_snippet(0, [-1, 1])
    with pytest.raises(WorkbenchError, match="targets 1..2"):
        cache.for_snippet(3, [2, 4])


def test_scene_shorter_than_a_snippet(tmp_path, capsys):
    _scene(tmp_path / "short", frames=(12, 13))
    assert main(["essential", str(tmp_path / "short"), "--no-progress"]) == 0
    assert "no complete snippet" in capsys.readouterr().err
    assert len(load_essential_cache(load_scene(tmp_path / "short"), 3, 1)) == 0


def test_missing_image_gives_status_3_naming_the_file(fresh):
    scene = load_scene(fresh / "a")
    (fresh / "a" / "000002.png").unlink()  # vanished after the scene was listed
    estimates, warnings = compute_pairs(scene, [(1, 0), (1, 2), (2, 1), (2, 3)])
    U = STATUS_UNREADABLE
    assert [e.status for e in estimates] == [STATUS_OK, U, U, U]
    assert len(warnings) == 1 and "000002.png: missing" in warnings[0]


def test_the_installed_command_with_progress_bar(fresh, tmp_path):
    """`sfmwb essential` as a user runs it: a progress bar on stderr, the summary on stdout."""
    import subprocess
    import sys

    sfmwb = Path(sys.executable).with_name("sfmwb")
    cmd = [str(sfmwb), "essential", str(fresh), "--workers", "2", "--json", str(tmp_path / "r.json")]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "five-point" in res.stderr and "pair" in res.stderr  # tqdm's bar
    assert "2 scene(s) computed" in res.stdout and "ok 6" in res.stdout
    assert len(json.loads((tmp_path / "r.json").read_text())["pairs"]) == 6
