"""Motions that cross the epipolar lines (``--motion-mix``, ``--ego-turn``) and the epipolar
ground truth written beside ``motion/`` (workbench.data.epipolar_truth), with the default world
kept as it was (within tolerances that hold on every CPU: tests/support/world_reference.py)."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support.cli_faults import error_line

from workbench.data.epipolar_truth import (
    CLASS_ACROSS,
    CLASS_ALONG,
    CLASS_NONE,
    CLASS_WITH_CAMERA,
    compute_epipolar_truth,
)
from workbench.errors import WorkbenchError
from workbench.geometry_np import pixel_grid

# The arrays of every file of SynthConfig(scenes=2, frames=5, height=32, width=96, seed=0) as the
# code of commit 5190035 (before the motion mix existed) wrote them: scripts/default_world_reference.py.
# The files added since (epipolar/) are left out: everything that existed is unchanged.
DEFAULT_WORLD_REFERENCE = Path(__file__).parent / "data" / "default_world_5190035.npz"
MIX = (("along", 2), ("crossing", 2))


def _tree_hash(root: Path, skip: str = "epipolar") -> str:
    """sha256 over (relative path, bytes) of every file: equal for two generations on one machine."""
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and skip not in p.relative_to(root).parts:
            h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def mix_root(module_tmp):
    """One 16-frame 64x208 scene with two cars along the road and two crossing at intersections."""
    from workbench.data.synth import SynthConfig, generate

    root = module_tmp.mktemp("mix")
    generate(
        root, SynthConfig(scenes=1, frames=16, height=64, width=208, seed=0, motion_mix=MIX, val_scenes=0)
    )
    return root


class TestDefaultWorld:
    def test_files_unchanged_since_5190035(self, tmp_path):
        from tests.support.world_reference import arrays_of_world, compare_worlds, load_reference
        from workbench.data.synth import SynthConfig, generate

        generate(tmp_path / "w", SynthConfig(scenes=2, frames=5, height=32, width=96, seed=0))
        assert compare_worlds(arrays_of_world(tmp_path / "w"), load_reference(DEFAULT_WORLD_REFERENCE)) == []

    def test_the_comparison_sees_a_changed_world(self, tmp_path):
        """The tolerances are tight enough to catch a real change: another seed, one image
        brightened by 2 grey levels, one depth map scaled by 1%, one flow shifted by 0.1 px."""
        from tests.support.world_reference import arrays_of_world, compare_worlds, load_reference
        from workbench.data.synth import SynthConfig, generate

        ref = load_reference(DEFAULT_WORLD_REFERENCE)
        generate(tmp_path / "w1", SynthConfig(scenes=2, frames=5, height=32, width=96, seed=1))
        assert compare_worlds(arrays_of_world(tmp_path / "w1"), ref)
        for name, change in (
            ("synth_000/000002.png", lambda a: np.clip(a.astype(int) + 2, 0, 255).astype(np.uint8)),
            ("synth_001/depth/000003.npy", lambda a: a * np.float16(1.01)),
            ("synth_000/flow/000001_next.npy", lambda a: a + np.float16(0.1)),
        ):
            changed = dict(ref, **{name: change(ref[name])})
            assert [line.split(":")[0] for line in compare_worlds(changed, ref)] == [name]

    def test_default_world_has_epipolar_truth(self, synth_root):
        from workbench.data.folders import list_scenes

        scene = list_scenes(synth_root, "train")[0]
        assert scene.has_epipolar
        truth = scene.read_epipolar(3, "next")
        assert truth.distance.shape == scene.read_depth(3).shape


class TestMotionMix:
    def test_kinds_in_round_robin_order(self):
        from workbench.data.synth.world import build_scene, mix_order

        mix = {"crossing": 2, "pedestrian": 1, "lane-change": 1, "along": 1}
        assert mix_order(mix) == ["along", "pedestrian", "crossing", "lane-change", "crossing"]
        layout = build_scene(np.random.default_rng([0, 0]), 20, 99, mix)
        assert [o.kind for o in layout.moving] == mix_order(mix)

    def test_same_seed_same_bytes_other_seed_other(self, tmp_path):
        from workbench.data.synth import SynthConfig, generate

        cfg = dict(scenes=1, frames=4, height=32, width=96, motion_mix=MIX, ego_turn_deg=10.0, val_scenes=0)
        for name, seed in (("a", 3), ("b", 3), ("c", 4)):
            generate(tmp_path / name, SynthConfig(seed=seed, **cfg))
        assert _tree_hash(tmp_path / "a", skip="") == _tree_hash(tmp_path / "b", skip="")
        assert _tree_hash(tmp_path / "a", skip="") != _tree_hash(tmp_path / "c", skip="")

    def test_ego_turn_yaws_and_returns_to_its_lane(self):
        from workbench.data.synth.world import EGO_LANE, build_scene

        straight = build_scene(np.random.default_rng([1, 0]), 80, 2)
        turning = build_scene(np.random.default_rng([1, 0]), 80, 2, None, ego_turn_deg=10.0)
        fwd_a, fwd_b = straight.T_world_cam[:, :3, 2], turning.T_world_cam[:, :3, 2]
        angle = np.degrees(np.arccos(np.clip((fwd_a * fwd_b).sum(1), -1, 1)))
        assert 7.0 < angle.max() <= 10.5
        lateral = np.linalg.norm(straight.T_world_cam[:, :3, 3] - turning.T_world_cam[:, :3, 3], axis=1)
        assert lateral.max() < 1.3 + 1e-6 and abs(EGO_LANE) + lateral.max() < 3.5
        np.testing.assert_allclose(turning.T_world_cam[:, 2, 3], straight.T_world_cam[:, 2, 3])

    @pytest.mark.parametrize(
        "text, message",
        [
            ("crossing=2,flying=1", "'flying=1' is not KIND=COUNT"),
            ("crossing", "is not KIND=COUNT"),
            ("crossing=two", "count of crossing must be an integer"),
            ("crossing=1,crossing=2", "crossing given twice"),
            (",", "empty"),
        ],
    )
    def test_bad_mix_is_refused(self, text, message):
        from workbench.data.synth.config import parse_motion_mix

        with pytest.raises(WorkbenchError, match=message):
            parse_motion_mix(text)

    def test_cli_refuses_conflicting_counts_and_writes_nothing(self, tmp_path):
        out = tmp_path / "out"
        for extra, message in (
            (
                ["--moving", "2", "--motion-mix", "crossing=3"],
                "--moving 2 differs from the --motion-mix total (3)",
            ),
            (
                ["--ego-turn", "45"],
                "sfmwb synth: error: argument --ego-turn: must be a number in [0, 30], got '45'",
            ),
        ):
            r = subprocess.run(
                [sys.executable, "-m", "workbench.cli", "synth", str(out), "--frames", "4", *extra],
                capture_output=True,
                text=True,
            )
            assert r.returncode == 2, r.stderr
            line = error_line(r.stderr)  # one line: the command's own, or argparse's after its usage
            assert line.startswith(("error: sfmwb synth: ", "sfmwb synth: error: ")) and message in line
            assert not out.exists()


def _rigid_flow(depth, K, T_src_tgt):
    """Flow of points at `depth` (H, W) under T_src_tgt: (H, W, 2)."""
    p = pixel_grid(*depth.shape)
    X = (p @ np.linalg.inv(K).T) * depth[..., None]
    Y = X @ T_src_tgt[:3, :3].T + T_src_tgt[:3, 3]
    q = Y @ K.T
    return q[..., :2] / q[..., 2:3] - p[..., :2]


class TestEpipolarTruth:
    K = np.array([[120.0, 0, 103.5], [0, 120.0, 31.5], [0, 0, 1]])

    def _scene(self, object_motion, along_scale=None):
        """A fronto-parallel wall 20 m ahead, an object (id 1) on it 10 m ahead moving by
        `object_motion` (3,) metres in the target camera frame (or, with `along_scale`, by that
        multiple of the target-frame direction ``R^T t`` of the camera's translation); the camera
        moves 1 m forward and turns 2 degrees."""
        H, W = 64, 208
        depth = np.full((H, W), 20.0)
        motion = np.zeros((H, W), np.int32)
        motion[20:40, 60:100] = 1
        depth[motion == 1] = 10.0
        a = np.radians(2.0)
        T = np.eye(4)
        T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
        T[:3, 3] = [0.0, 0.0, -1.0]  # X_s = R X_t + t: the scene comes 1 m closer
        flow = _rigid_flow(depth, self.K, T)
        if along_scale is not None:
            object_motion = along_scale * T[:3, :3].T @ T[:3, 3]
        T_obj = T.copy()
        T_obj[:3, 3] += T[:3, :3] @ np.asarray(object_motion, float)
        flow[motion == 1] = _rigid_flow(depth, self.K, T_obj)[motion == 1]
        return flow.astype(np.float32), motion, T

    def test_static_pixels_are_on_their_lines(self):
        flow, motion, T = self._scene([0.0, 0.0, 0.0])
        truth = compute_epipolar_truth(flow, motion, T, self.K)
        assert np.abs(truth.distance).max() < 1e-3
        assert truth.class_of(1) == CLASS_ALONG

    def test_along_the_translation_is_along_the_lines(self):
        flow, motion, T = self._scene(None, along_scale=0.5)  # along the camera's own translation
        truth = compute_epipolar_truth(flow, motion, T, self.K)
        assert np.nanmax(truth.distance[motion == 1]) < 1e-3
        assert truth.class_of(1) == CLASS_ALONG

    def test_crossing_is_across_the_lines(self):
        flow, motion, T = self._scene([0.0, 0.5, 0.0])  # moves down, across the radial lines
        truth = compute_epipolar_truth(flow, motion, T, self.K)
        assert truth.median_distance[0] > 2.0 and truth.class_of(1) == CLASS_ACROSS
        assert np.abs(truth.distance[motion == 0]).max() < 1e-3
        assert truth.class_map(motion)[30, 80] == CLASS_ACROSS and truth.class_map(motion)[0, 0] == 0

    def test_with_the_camera_is_like_infinity(self):
        flow, motion, T = self._scene(None, along_scale=-1.0)  # cancels the camera's translation
        truth = compute_epipolar_truth(flow, motion, T, self.K)
        assert truth.median_infinity[0] < 1e-3 and truth.class_of(1) == CLASS_WITH_CAMERA

    def test_no_baseline_has_no_lines(self):
        flow, motion, T = self._scene([0.0, 0.5, 0.0])
        T_still = T.copy()
        T_still[:3, 3] = 0.0
        truth = compute_epipolar_truth(flow, motion, T_still, self.K)
        assert np.isnan(truth.distance).all() and truth.class_of(1) == CLASS_NONE

    def test_written_files_static_zero_crossing_cars_across(self, mix_root):
        from workbench.data.folders import list_scenes

        scene = list_scenes(mix_root)[0]
        kinds = ["along", "crossing", "along", "crossing"]  # mix_order of MIX: ids 1..4
        across = {"along": [], "crossing": []}
        for i in range(len(scene) - 1):
            motion = scene.read_motion(i)
            truth = scene.read_epipolar(i, "next")
            static = (motion == 0) & np.isfinite(truth.distance)
            if static.any():
                assert np.abs(truth.distance[static]).max() < 1e-3
            for k, c, n in zip(truth.ids, truth.classes, truth.pixels, strict=True):
                if n >= 20 and c != CLASS_NONE:
                    across[kinds[k - 1]].append(c == CLASS_ACROSS)
        assert np.mean(across["crossing"]) > 0.8 and np.mean(across["along"]) < 0.2, across

    def test_prev_file_exists_except_at_the_first_frame(self, mix_root):
        from workbench.data.folders import list_scenes

        scene = list_scenes(mix_root)[0]
        assert scene.epipolar_path(1, "prev").is_file() and not scene.epipolar_path(0, "prev").is_file()
        assert not scene.epipolar_path(len(scene) - 1, "next").is_file()


class TestEpipolarFiles:
    def test_missing_file_names_it(self, tmp_path):
        from workbench.data.epipolar_truth import read_epipolar_truth

        with pytest.raises(WorkbenchError, match=r"000003_next.npz: epipolar ground truth missing"):
            read_epipolar_truth(tmp_path / "epipolar" / "000003_next.npz")

    @pytest.mark.parametrize("damage", ["truncated", "not_npz", "wrong_arrays"])
    def test_damaged_file_names_it(self, tmp_path, mix_root, damage):
        from workbench.data.epipolar_truth import read_epipolar_truth

        good = mix_root / "synth_000" / "epipolar" / "000002_next.npz"
        bad = tmp_path / "000002_next.npz"
        if damage == "truncated":
            bad.write_bytes(good.read_bytes()[:300])
        elif damage == "not_npz":
            bad.write_text("hello")
        else:
            np.savez(bad, distance=np.zeros((2, 2)))
        with pytest.raises(WorkbenchError, match=str(bad)) as e:
            read_epipolar_truth(bad)
        assert "\n" not in str(e.value)
