"""DIS dense flow (workbench.dense_flow): accuracy on rendered pairs, the flow-epipolar residual
against moving objects, the per-scene cache and `sfmwb flow` (files, reruns, bad input)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from support.cli_faults import cli, error_line

from workbench.cli import main
from workbench.data.folders import list_scenes, load_scene
from workbench.dense_flow import flow_cache_path, load_flow_cache
from workbench.errors import WorkbenchError
from workbench.flow_kernels import FlowConfig, dis_flow, flow_epipolar_residual
from workbench.geometry_np import essential_from_pose, relative_pose


@pytest.fixture(scope="module")
def crossing_root(make_synth):
    """One 10-frame 128x416 scene with three cars crossing at intersections (seed 1)."""
    return make_synth(
        scenes=1, frames=10, height=128, width=416, seed=1, motion_mix=(("crossing", 3),), val_scenes=0
    )


@pytest.fixture
def small(synth_root, tmp_path):
    """A copy of the shared 64x208 dataset (two train scenes, one val) to write caches into."""
    root = tmp_path / "data"
    shutil.copytree(synth_root, root)
    return root


class TestDisFlow:
    def test_close_to_the_true_flow_on_static_pixels(self, synth_root):
        scene = list_scenes(synth_root, "train")[0]
        errors, sizes = [], []
        for i in range(0, len(scene) - 1, 2):
            flow = dis_flow(scene.read_image(i), scene.read_image(i + 1))
            true = scene.read_flow(i, "next")
            static = (scene.read_motion(i) == 0) & (scene.read_depth(i) > 0) & np.isfinite(true).all(-1)
            errors.append(np.linalg.norm(flow - true, axis=-1)[static])
            sizes.append(np.linalg.norm(true, axis=-1)[static])
        err = np.concatenate(errors)
        # measured: median 0.33 px, 76% under 1 px, against a median true flow of several px
        assert np.median(err) < 0.4 and np.mean(err < 1.0) > 0.7, (np.median(err), np.mean(err < 1.0))
        assert np.median(err) < np.median(np.concatenate(sizes)) / 5

    def test_shape_dtype_and_identity(self, synth_root):
        img = list_scenes(synth_root, "train")[0].read_image(0)
        flow = dis_flow(img, img, FlowConfig(preset="ultrafast"))
        assert flow.shape == img.shape[:2] + (2,) and flow.dtype == np.float32
        assert np.abs(flow).max() < 0.05

    def test_bad_images_are_refused(self):
        with pytest.raises(WorkbenchError, match="target image: expected an"):
            dis_flow(np.zeros((8, 8), np.float32), np.zeros((8, 8, 3), np.uint8))
        with pytest.raises(WorkbenchError, match="differ in size"):
            dis_flow(np.zeros((8, 8, 3), np.uint8), np.zeros((8, 16, 3), np.uint8))


class TestFlowEpipolarResidual:
    def test_true_flow_under_true_E_is_zero_on_static_pixels(self, synth_root):
        scene = list_scenes(synth_root, "train")[0]
        i = 4
        E = essential_from_pose(relative_pose(scene.poses[i], scene.poses[i + 1]))
        r = flow_epipolar_residual(scene.read_flow(i, "next"), E, scene.K)
        static = (scene.read_motion(i) == 0) & np.isfinite(r)
        assert r.shape == scene.read_depth(i).shape and r.dtype == np.float32
        assert np.abs(r[static]).max() < 1e-3

    def test_is_sampson_in_pixels(self):
        """A point 1 px off its epipolar line under a sideways camera (horizontal lines) is
        1/sqrt(2) px away in Sampson's measure (both images' lines have unit normal)."""
        K = np.array([[100.0, 0, 15.5], [0, 100.0, 7.5], [0, 0, 1]])
        T = np.eye(4)
        T[0, 3] = -1.0  # camera moves right: pure horizontal flow, horizontal epipolar lines
        flow = np.zeros((16, 32, 2), np.float32)
        flow[..., 0] = -5.0
        flow[..., 1] = 1.0  # 1 px across the lines
        r = flow_epipolar_residual(flow, essential_from_pose(T), K)
        np.testing.assert_allclose(r, 1 / np.sqrt(2), rtol=1e-5)

    def test_separates_crossing_movers_from_static_pixels(self, crossing_root):
        """DIS flow + five-point E + Sampson: AUC > 0.8 for across-the-line movers against
        static pixels (0.87 measured on this scene; sky left out, as it has no depth)."""
        from workbench.data.epipolar_truth import CLASS_ACROSS
        from workbench.diagnostics.moving import roc_auc
        from workbench.fivepoint_kernels import estimate_essential

        scene = list_scenes(crossing_root)[0]
        scores, labels = [], []
        for i in range(len(scene) - 1):
            tgt, src = scene.read_image(i), scene.read_image(i + 1)
            est = estimate_essential(tgt, src, scene.K)
            if not est.ok:
                continue
            motion = scene.read_motion(i)
            cls = scene.read_epipolar(i, "next").class_map(motion)
            keep = ((motion == 0) | (cls == CLASS_ACROSS)) & (scene.read_depth(i) > 0)
            r = flow_epipolar_residual(dis_flow(tgt, src), est.E, scene.K)
            scores.append(r[keep])
            labels.append(cls[keep] == CLASS_ACROSS)
        labels = np.concatenate(labels)
        assert labels.sum() > 5000
        assert roc_auc(np.concatenate(scores), labels) > 0.8


class TestFlowCache:
    def test_command_writes_reads_back_and_skips(self, small, capsys):
        assert main(["flow", str(small), "--no-progress"]) == 0
        assert "3 scene(s) computed, 0 skipped" in capsys.readouterr().out
        scene = list_scenes(small, "train")[0]
        cache = load_flow_cache(scene, 3, 1, FlowConfig())
        assert cache.flow.shape == (2 * (len(scene) - 2), 64, 208, 2)
        np.testing.assert_array_equal(
            cache.for_pair(3, 4), dis_flow(scene.read_image(3), scene.read_image(4))
        )
        assert main(["flow", str(small), "--no-progress"]) == 0
        assert "0 scene(s) computed, 3 skipped" in capsys.readouterr().out
        with pytest.raises(WorkbenchError, match="no pair \\(target 0, source 1\\)"):
            cache.for_pair(0, 1)

    def test_missing_cache_says_what_to_run(self, small):
        scene = list_scenes(small, "train")[0]
        with pytest.raises(WorkbenchError, match=r"flow_dis_L3_s1\.npz: flow cache missing; run `sfmwb flow"):
            load_flow_cache(scene, 3, 1)

    def test_stale_cache_is_refused_naming_the_frame(self, small, capsys):
        assert main(["flow", str(small), "--no-progress"]) == 0
        scene = list_scenes(small, "train")[0]
        other = list_scenes(small, "train")[1]
        shutil.copy(other.image_paths[5], scene.image_paths[5])  # same name, other content
        with pytest.raises(WorkbenchError, match=r"flow_dis_L3_s1\.npz: stale.*000005\.png.*--force"):
            load_flow_cache(load_scene(scene.path), 3, 1)
        assert main(["flow", str(small), "--no-progress"]) == 0  # recomputes that scene only
        assert "1 scene(s) computed, 2 skipped" in capsys.readouterr().out
        load_flow_cache(load_scene(scene.path), 3, 1)

    def test_other_settings_are_refused(self, small):
        assert main(["flow", str(small), "--no-progress", "--preset", "ultrafast"]) == 0
        scene = list_scenes(small, "train")[0]
        load_flow_cache(scene, 3, 1)  # any settings
        with pytest.raises(WorkbenchError, match="other settings \\(config differ"):
            load_flow_cache(scene, 3, 1, FlowConfig())

    @pytest.mark.parametrize("damage", ["truncated", "text"])
    def test_damaged_cache_is_refused(self, small, damage):
        assert main(["flow", str(small), "--no-progress", "--preset", "ultrafast"]) == 0
        scene = list_scenes(small, "train")[0]
        path = flow_cache_path(scene, 3, 1)
        if damage == "truncated":
            path.write_bytes(path.read_bytes()[:1000])
        else:
            path.write_text("not a cache")
        with pytest.raises(WorkbenchError, match=rf"{path}: unreadable flow cache") as e:
            load_flow_cache(scene, 3, 1)
        assert "\n" not in str(e.value)

    def test_unreadable_frame_exits_2_naming_it_and_writes_nothing(self, small, capsys):
        scene = list_scenes(small, "train")[0]
        scene.image_paths[3].write_bytes(b"not a png")
        assert main(["flow", str(small), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(scene.image_paths[3]) in err[0], err
        assert not flow_cache_path(scene, 3, 1).exists()
        assert not [p for p in scene.path.iterdir() if "partial" in p.name or p.name.startswith(".")]

    def test_bad_options_exit_2(self, small, capsys):
        code, _, err = cli(capsys, "flow", small, "--length", "4")
        assert code == 2 and "snippet length must be odd" in error_line(err)
        code, _, err = cli(capsys, "flow", small, "--refine-iterations", "-3")
        assert code == 2
        assert "argument --refine-iterations: must be an integer >= 0, got '-3'" in error_line(err)
        assert not list(small.rglob("flow_dis_*.npz"))
