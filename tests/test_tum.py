"""TUM RGB-D readers: list files, ground truth, quaternions, association (workbench.data.tum)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from workbench import geometry_np as gn
from workbench.data import tum
from workbench.errors import WorkbenchError

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
TUM_DIR = SHARED / "tum_fr3_office"


class TestQuaternion:
    def test_identity(self):
        np.testing.assert_allclose(gn.quaternion_to_rotation(np.array([0, 0, 0, 1.0])), np.eye(3))

    def test_rotation_about_z(self):
        a = 0.3
        q = np.array([0, 0, np.sin(a / 2), np.cos(a / 2)])
        R = gn.quaternion_to_rotation(q)
        expect = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        np.testing.assert_allclose(R, expect, atol=1e-12)

    def test_round_trip(self):
        rng = np.random.default_rng(0)
        q = rng.normal(size=(20, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        q[q[:, 3] < 0] *= -1
        R = gn.quaternion_to_rotation(q)
        np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.tile(np.eye(3), (20, 1, 1)), atol=1e-12)
        np.testing.assert_allclose(gn.rotation_to_quaternion(R), q, atol=1e-10)


class TestAssociate:
    def test_nearest_within_tolerance(self):
        a = np.array([0.0, 1.0, 2.0, 3.0])
        b = np.array([0.011, 0.995, 2.5, 3.019, 3.001])
        assert tum.associate(a, b, 0.02) == [(0, 0), (1, 1), (3, 4)]

    def test_one_to_one(self):
        # Both a-times are nearest to b=0.0; the closer one wins, the other takes nothing else.
        a = np.array([0.0, 0.005])
        b = np.array([0.001])
        assert tum.associate(a, b, 0.02) == [(0, 0)]

    def test_map(self):
        m = tum.associate_map(np.array([0.0, 1.0]), np.array([1.01]))
        assert m.tolist() == [-1, 0]


def _write_tum(root: Path, gt_lines: list[str]) -> None:
    import cv2

    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rgb_lines, depth_lines = ["# rgb"], ["# depth"]
    for k in range(4):
        t = 10.0 + k / 30
        cv2.imwrite(str(root / "rgb" / f"{t:.6f}.png"), np.full((8, 10, 3), 40 * k, np.uint8))
        cv2.imwrite(str(root / "depth" / f"{t + 0.001:.6f}.png"), np.full((8, 10), 5000 * (k + 1), np.uint16))
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
        depth_lines.append(f"{t + 0.001:.6f} depth/{t + 0.001:.6f}.png")
    (root / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (root / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (root / "groundtruth.txt").write_text("\n".join(["# gt"] + gt_lines) + "\n")


class TestSequence:
    def test_synthetic_folder(self, tmp_path):
        _write_tum(tmp_path, ["10.0335 1 2 3 0 0 0 1", "10.0665 4 5 6 0 0 0 1"])
        seq = tum.load_tum(tmp_path)
        assert len(seq) == 4
        assert seq.has_pose.tolist() == [False, True, True, False]
        np.testing.assert_allclose(seq.poses[1][:3, 3], [1, 2, 3])
        np.testing.assert_allclose(seq.poses[2][:3, 3], [4, 5, 6])
        assert all(p is not None for p in seq.depth_paths)
        np.testing.assert_allclose(tum.read_depth_png(seq.depth_paths[2]), 3.0)

    def test_bad_groundtruth_names_file(self, tmp_path):
        _write_tum(tmp_path, ["10.0335 1 2 3 0 0 1"])
        with pytest.raises(WorkbenchError, match="groundtruth.txt"):
            tum.load_tum(tmp_path)

    def test_missing_rgb_list(self, tmp_path):
        with pytest.raises(WorkbenchError, match="rgb.txt"):
            tum.load_tum(tmp_path)


@pytest.mark.skipif(not TUM_DIR.is_dir(), reason=f"{TUM_DIR} absent (shared real data)")
class TestRealTum:
    def test_fr3_office(self):
        seq = tum.load_tum(TUM_DIR)
        assert len(seq) == 16
        # groundtruth starts at 1341847980.79: frames 0 and 1 are further than 0.02 s away.
        assert not seq.has_pose[0] and not seq.has_pose[1]
        assert seq.has_pose[3:].all()
        assert all(p is not None and p.is_file() for p in seq.depth_paths)
        R = seq.poses[seq.has_pose][:, :3, :3]
        np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.tile(np.eye(3), (len(R), 1, 1)), atol=1e-3)
        d = tum.read_depth_png(seq.depth_paths[0])
        assert d.shape == (480, 640) and 0.3 < np.median(d[d > 0]) < 10
        K = tum.intrinsics_for(TUM_DIR)
        assert K is not None and K[0, 0] == pytest.approx(535.4)
