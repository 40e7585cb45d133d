"""The synthetic world's KITTI layouts read back with workbench.data.kitti, the LiDAR against the
rendered depth, and `sfmwb synth`'s handling of bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest
from support.cli_faults import cli, error_line

from workbench.cli import main
from workbench.data import kitti
from workbench.data.folders import list_scenes, load_scene, read_image, read_poses_file, read_split
from workbench.data.sizes import check_image_size
from workbench.errors import WorkbenchError

SMALL = dict(scenes=2, frames=6, height=64, width=208, moving=2, seed=5, val_scenes=1)


@pytest.fixture(scope="module")
def three_layouts(make_synth, module_tmp):
    base = module_tmp.mktemp("layouts")
    return {
        layout: make_synth(base / layout, layout=layout, **SMALL)
        for layout in ("folders", "kitti-raw", "kitti-odometry")
    }


class TestFolders:
    def test_reads_back_what_was_rendered(self, three_layouts):
        """Every array written equals the renderer's output for that frame (re-rendered from the
        same seed), read back with workbench.data.folders."""
        from workbench.data.synth import SynthConfig, render_scene

        root = three_layouts["folders"]
        assert read_split(root, "train") == ["synth_000"] and read_split(root, "val") == ["synth_001"]
        for k, scene in enumerate(list_scenes(root)):
            frames = list(render_scene(SynthConfig(**SMALL), k).frames())
            assert len(scene) == len(frames) == 6
            np.testing.assert_allclose(scene.K, render_scene(SynthConfig(**SMALL), k).K, rtol=1e-9)
            np.testing.assert_allclose(scene.poses, np.stack([f.pose for f in frames]), atol=1e-9)
            for i, f in enumerate(frames):
                np.testing.assert_array_equal(scene.read_image(i), f.rgb)
                np.testing.assert_array_equal(scene.read_depth(i), f.depth)
                np.testing.assert_array_equal(scene.read_motion(i), f.motion)
                if f.flow_next is not None:
                    np.testing.assert_array_equal(scene.read_flow(i, "next"), f.flow_next)
                if f.flow_prev is not None:
                    np.testing.assert_array_equal(scene.read_flow(i, "prev"), f.flow_prev)


class TestKittiRaw:
    def test_reads_back_same_frames_poses_and_K(self, three_layouts):
        folders = list_scenes(three_layouts["folders"])
        root = three_layouts["kitti-raw"]
        drives = kitti.list_raw_drives(root)
        assert [d.name for d in drives] == ["2000_01_01_drive_0001_sync", "2000_01_01_drive_0002_sync"]
        cal = kitti.read_cam_to_cam(root / "2000_01_01" / "calib_cam_to_cam.txt", cam=2)
        assert cal.image_size == (64, 208)
        assert cal.P_rect[0, 3] == 0.0, "the rendered camera is cam 2 = cam 0"
        np.testing.assert_allclose(cal.R_rect_00, np.eye(3))
        for drive, scene in zip(drives, folders, strict=True):
            np.testing.assert_allclose(cal.K, scene.K, rtol=1e-12)
            ids = kitti.raw_frame_ids(drive.path)
            assert ids == list(range(6))
            for i in ids:
                img = read_image(kitti.resolve_raw_image(drive.path, 2, i))
                np.testing.assert_array_equal(img, scene.read_image(i))
                depth = np.load(drive.path / "depth_02" / "data" / f"{i:010d}.npy")
                np.testing.assert_array_equal(depth, scene.read_depth(i))
            poses = read_poses_file(drive.path / "poses.txt", expected=6)
            np.testing.assert_allclose(poses, scene.poses, atol=1e-9)
            stamps = (drive.path / "image_02" / "timestamps.txt").read_text().splitlines()
            assert stamps[0] == "2000-01-01 12:00:00.000000000" and stamps[1].endswith(":00.100000000")
        assert read_split(root, "val") == ["2000_01_01_drive_0002_sync"]
        entries = kitti.read_eigen_files(root / "test_files.txt")
        assert len(entries) == 6 and {e.drive for e in entries} == {"2000_01_01_drive_0002_sync"}
        assert all(
            (root / e.date / e.drive / "image_02" / "data" / f"{e.frame:010d}.png").is_file() for e in entries
        )

    def test_lidar_lands_on_rendered_depth(self, three_layouts):
        root = three_layouts["kitti-raw"]
        cal = kitti.read_cam_to_cam(root / "2000_01_01" / "calib_cam_to_cam.txt", cam=2)
        T = kitti.read_velo_to_cam(root / "2000_01_01" / "calib_velo_to_cam.txt")
        H, W = cal.image_size
        errors = []
        for drive in kitti.list_raw_drives(root):
            for i in (0, 3, 5):
                pts = kitti.read_velodyne(drive.path / "velodyne_points" / "data" / f"{i:010d}.bin")
                assert pts.shape[1] == 4 and len(pts) > 20000
                assert 0 <= pts[:, 3].min() and pts[:, 3].max() <= 1
                depth = np.load(drive.path / "depth_02" / "data" / f"{i:010d}.npy").astype(np.float64)
                homog = np.concatenate([pts[:, :3].astype(np.float64), np.ones((len(pts), 1))], 1)
                cam = (homog @ T.T)[:, :3] @ cal.R_rect_00.T
                proj = np.concatenate([cam, np.ones((len(cam), 1))], 1) @ cal.P_rect.T
                z = proj[:, 2]
                front = z > 1.0
                u, v, z = proj[front, 0] / z[front], proj[front, 1] / z[front], z[front]
                inside = (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
                u, v, z = u[inside], v[inside], z[inside]
                assert len(z) > 500
                # bilinear interpolation of inverse depth: exact on a plane seen through the 4 pixels
                u0 = np.minimum(np.floor(u).astype(int), W - 2)
                v0 = np.minimum(np.floor(v).astype(int), H - 2)
                du, dv = u - u0, v - v0
                quad = np.stack([depth[v0, u0], depth[v0, u0 + 1], depth[v0 + 1, u0], depth[v0 + 1, u0 + 1]])
                ok = (quad > 0).all(0) & (quad.max(0) < 1.05 * quad.min(0))  # one smooth surface
                inv = 1 / np.where(quad > 0, quad, 1)
                inv_i = (inv[0] * (1 - du) + inv[1] * du) * (1 - dv) + (inv[2] * (1 - du) + inv[3] * du) * dv
                errors.append(np.abs(1 / inv_i[ok] - z[ok]))
        errors = np.concatenate(errors)
        assert len(errors) > 3000
        # four pixels on one smooth surface are not always one plane (box edges, facets, two
        # facades at a grazing angle), hence the quantile; the exact check is the next test
        assert np.median(errors) < 0.002
        assert np.mean(errors < 0.01) > 0.85

    def test_lidar_matches_camera_rays_exactly(self, three_layouts):
        """Cast camera rays through the sub-pixel positions where the LiDAR points project (the
        renderer that wrote the files, rebuilt from the same seed): the LiDAR depth equals the
        camera's hit within 1 cm, except where the camera sees something nearer (the sensors sit
        0.27 m apart, so the LiDAR sees a little behind edges); never farther."""
        from workbench.data.synth import SynthConfig, render_scene

        root = three_layouts["kitti-raw"]
        cal = kitti.read_cam_to_cam(root / "2000_01_01" / "calib_cam_to_cam.txt", cam=2)
        T = kitti.read_velo_to_cam(root / "2000_01_01" / "calib_velo_to_cam.txt")
        drive = kitti.list_raw_drives(root)[0]
        scene = render_scene(SynthConfig(layout="kitti-raw", **SMALL), 0)
        poses = read_poses_file(drive.path / "poses.txt")
        T0 = scene.layout.T_world_cam[0]
        for i in (0, 4):
            np.testing.assert_allclose(T0 @ poses[i], scene.layout.T_world_cam[i], atol=1e-9)
            depth = np.load(drive.path / "depth_02" / "data" / f"{i:010d}.npy")
            np.testing.assert_array_equal(scene.renderer.render(i).depth, depth)
            pts = kitti.read_velodyne(drive.path / "velodyne_points" / "data" / f"{i:010d}.bin")
            cam = pts[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
            cam = cam[cam[:, 2] > 1.0]
            proj = cam @ cal.P_rect[:, :3].T + cal.P_rect[:, 3]
            u, v = proj[:, 0] / proj[:, 2], proj[:, 1] / proj[:, 2]
            inside = (u >= 0) & (u <= 207) & (v >= 0) & (v <= 63)
            z = cam[inside, 2]
            rays = np.linalg.inv(cal.K) @ np.stack([u[inside], v[inside], np.ones_like(z)])  # z = 1
            Tw = scene.layout.T_world_cam[i]
            hits = scene.renderer.cast(np.broadcast_to(Tw[:3, 3], (len(z), 3)), rays.T @ Tw[:3, :3].T, i)
            diff = z - hits.t
            assert len(z) > 1000
            assert np.mean(np.abs(diff) < 0.01) > 0.95
            assert diff.min() > -0.01

    def test_lidar_is_mounted_like_kitti(self, three_layouts):
        root = three_layouts["kitti-raw"]
        T = kitti.read_velo_to_cam(root / "2000_01_01" / "calib_velo_to_cam.txt")
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        # velodyne x forward, y left, z up -> camera z forward, x right, y down
        np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 0, 1], atol=0.02)
        np.testing.assert_allclose(T[:3, :3] @ [0, 1, 0], [-1, 0, 0], atol=0.02)
        origin_in_cam = T[:3, 3]
        assert -0.3 < origin_in_cam[2] < -0.2 and -0.1 < origin_in_cam[1] < -0.05
        drive = kitti.list_raw_drives(root)[0]
        pts = kitti.read_velodyne(drive.path / "velodyne_points" / "data" / f"{0:010d}.bin")
        road = pts[(np.abs(pts[:, 1]) < 1.0) & (pts[:, 0] > 4) & (pts[:, 0] < 8)]
        assert len(road) > 10
        assert abs(np.median(road[:, 2]) + 1.73) < 0.05, "the road is 1.73 m below the sensor"


class TestKittiOdometry:
    def test_reads_back_same_frames_poses_and_K(self, three_layouts):
        folders = list_scenes(three_layouts["folders"])
        root = three_layouts["kitti-odometry"]
        for k, scene in enumerate(folders):
            seq = kitti.find_odometry_sequence(root, f"{k:02d}")
            assert seq.frames == tuple(range(6))
            np.testing.assert_allclose(seq.K, scene.K, rtol=1e-12)
            np.testing.assert_allclose(seq.poses, scene.poses, atol=1e-9)
            np.testing.assert_allclose(seq.poses[0], np.eye(4), atol=1e-12)
            np.testing.assert_allclose(seq.times, np.arange(6) * 0.1)
            for i, path in enumerate(seq.image_paths):
                np.testing.assert_array_equal(read_image(path), scene.read_image(i))
            calib = kitti.read_odometry_calib(root / "sequences" / f"{k:02d}" / "calib.txt")
            assert calib.Tr is not None and calib.P[2][0, 3] == 0.0
            velo = kitti.read_velodyne(root / "sequences" / f"{k:02d}" / "velodyne" / "000002.bin")
            assert len(velo) > 20000


class TestBadInput:
    @pytest.mark.parametrize(
        "args, words",
        [
            (["--scenes", "0"], "argument --scenes: must be an integer in 1..9999, got '0'"),
            (["--frames", "-3"], "argument --frames: must be an integer in 3..100000, got '-3'"),
            (["--frames", "2"], "argument --frames: must be an integer in 3..100000, got '2'"),
            (
                ["--height", "0"],
                "argument --height: must be an integer in 32..4096, a multiple of 8, got '0'",
            ),
            (["--height", "-64"], "argument --height: must be an integer in 32..4096, a multiple of 8"),
            (
                ["--width", "100"],
                "argument --width: must be an integer in 32..4096, a multiple of 8, got '100'",
            ),
            (
                ["--height", "24"],
                "argument --height: must be an integer in 32..4096, a multiple of 8, got '24'",
            ),
            (["--moving", "-1"], "argument --moving: must be an integer in 0..50, got '-1'"),
            (["--scenes", "2", "--val-scenes", "2"], "error: sfmwb synth: val_scenes"),
            (["--seed", "-1"], "argument --seed: must be an integer >= 0, got '-1'"),
        ],
    )
    def test_clear_one_line_error_and_nothing_written(self, tmp_path, capsys, args, words):
        out = tmp_path / "out"
        rc, _, err = cli(capsys, "synth", out, "--frames", "3", "--height", "32", "--width", "96", *args)
        assert rc == 2
        assert words in error_line(err)  # argparse's line naming the option, or the config's
        assert not out.exists()
        assert list(tmp_path.iterdir()) == []

    def test_refuses_non_empty_folder(self, tmp_path, capsys):
        out = tmp_path / "out"
        out.mkdir()
        (out / "keep.txt").write_text("mine")
        rc = main(["synth", str(out), "--scenes", "1", "--frames", "3", "--height", "32", "--width", "96"])
        err = capsys.readouterr().err
        assert rc == 2 and str(out) in err and "--overwrite" in err and err.count("\n") == 1
        assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]

    def test_writes_into_empty_folder_and_overwrites_when_told(self, tmp_path, capsys):
        out = tmp_path / "out"
        out.mkdir()
        small = ["--scenes", "1", "--frames", "3", "--height", "32", "--width", "96", "--moving", "1"]
        assert main(["synth", str(out)] + small) == 0
        first = (out / "synth_000" / "000001.png").read_bytes()
        assert main(["synth", str(out), "--seed", "1"] + small) == 2
        assert main(["synth", str(out), "--seed", "1", "--overwrite"] + small) == 0
        assert (out / "synth_000" / "000001.png").read_bytes() != first
        assert len(load_scene(out / "synth_000")) == 3
        assert not [p for p in out.iterdir() if p.name.startswith(".")]
        assert "wrote 1 scenes" in capsys.readouterr().out

    @pytest.mark.parametrize("layout", ["folders", "kitti-raw", "kitti-odometry"])
    def test_overwrite_with_fewer_scenes_removes_the_extra_ones(self, tmp_path, layout):
        from workbench.data.synth import SynthConfig, generate

        out = tmp_path / "out"
        small = dict(frames=3, height=32, width=96, moving=1, layout=layout, lidar_azimuths=64)
        generate(out, SynthConfig(scenes=3, **small))
        (out / "notes.txt").write_text("mine")
        paths = generate(out, SynthConfig(scenes=1, val_scenes=0, **small), overwrite=True)
        assert len(paths) == 1 and paths[0].is_dir()
        scenes = [
            p
            for p in out.rglob("*")
            if p.is_dir() and re.search(r"synth_\d{3}$|_sync$|sequences/\d{2}$", str(p))
        ]
        assert scenes == paths
        assert (out / "notes.txt").read_text() == "mine"
        if layout == "kitti-odometry":
            assert sorted(p.name for p in (out / "poses").iterdir()) == ["00.txt"]

    @pytest.mark.parametrize("layout", ["kitti-raw", "kitti-odometry"])
    def test_no_lidar(self, tmp_path, layout):
        out = tmp_path / layout
        small = ["--scenes", "1", "--frames", "3", "--height", "32", "--width", "96", "--layout", layout]
        assert main(["synth", str(out), "--no-lidar"] + small) == 0
        assert not list(out.rglob("*.bin"))
        assert len(list(out.rglob("*.png"))) == 6  # images and motion masks

    def test_failure_mid_scene_leaves_no_scene(self, tmp_path, monkeypatch):
        from workbench.data.synth import SynthConfig, generate
        from workbench.data.synth.render import Renderer

        real = Renderer.render

        def failing(self, i):
            if i == 2:
                raise RuntimeError("killed")
            return real(self, i)

        monkeypatch.setattr(Renderer, "render", failing)
        out = tmp_path / "out"
        with pytest.raises(RuntimeError):
            generate(out, SynthConfig(scenes=1, frames=4, height=32, width=96, moving=1))
        assert not out.exists()  # absent before, absent after: a dataset is complete or not there
        out.mkdir()
        with pytest.raises(RuntimeError):
            generate(out, SynthConfig(scenes=1, frames=4, height=32, width=96, moving=1))
        assert list(out.iterdir()) == []  # an empty folder given stays empty

    def test_check_image_size(self):
        check_image_size(128, 416, "x")
        check_image_size(32, 32, "x")
        for h, w in [(31, 64), (32, 60), (0, 64), (-8, 64), (64, 24)]:
            with pytest.raises(WorkbenchError, match="x: "):
                check_image_size(h, w, "x")
        with pytest.raises(WorkbenchError, match="integer"):
            check_image_size(64.0, 64, "x")
