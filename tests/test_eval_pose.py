"""Snippet ATE (both formulas) and ATDE (workbench.evaluation.pose)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from workbench import geometry
from workbench import geometry_np as gn
from workbench.errors import WorkbenchError
from workbench.evaluation import pose as P
from workbench.evaluation.predictions import format_snippet, read_snippet_file


def _trajectory(n=7, seed=0) -> np.ndarray:
    """(n, 4, 4) camera-to-world poses of a car-like path."""
    rng = np.random.default_rng(seed)
    vec = np.zeros((n, 6))
    vec[:, 2] = np.cumsum(rng.uniform(0.8, 1.2, n))
    vec[:, 0] = np.cumsum(rng.normal(0, 0.1, n))
    vec[:, 4] = np.cumsum(rng.normal(0, 0.03, n))
    return geometry.pose_vec_to_mat(torch.from_numpy(vec)).numpy()


class TestAte:
    def test_scaled_rebased_gt_is_zero(self):
        T = _trajectory()
        for start in range(0, 3):
            snip = T[start : start + 5]
            pred = P.snippet_positions(snip) * 0.37  # re-based to its first frame, scaled
            ate, rmse, scale = P.snippet_ate(P.snippet_positions(snip), pred)
            assert ate == pytest.approx(0, abs=1e-12) and rmse == pytest.approx(0, abs=1e-12)
            assert scale == pytest.approx(1 / 0.37)

    def test_known_perturbation(self):
        gt = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
        pred = np.array([[0, 0, 0], [1, 0, 0], [2, 1, 0]], float)
        ate, rmse, scale = P.snippet_ate(gt, pred)
        # s = (1 + 4) / (1 + 5) = 5/6; errors (-1/6, 0, 0), (-1/3, 5/6, 0); sum of squares 5/6
        assert scale == pytest.approx(5 / 6)
        assert ate == pytest.approx(math.sqrt(5 / 6) / 3)  # SfMLearner: sqrt(sum) / n
        assert rmse == pytest.approx(math.sqrt(5 / 6 / 3))  # true RMSE

    def test_first_frames_aligned(self):
        gt = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
        ate, rmse, _ = P.snippet_ate(gt, gt * 2 + np.array([5.0, -1.0, 3.0]))
        assert ate == pytest.approx(0, abs=1e-12) and rmse == pytest.approx(0, abs=1e-12)


class TestAtde:
    def test_angle(self):
        assert P.translation_angle(np.array([1.0, 0, 0]), np.array([1.0, 1.0, 0])) == pytest.approx(
            math.pi / 4
        )
        assert P.translation_angle(np.array([2.0, 0, 0]), np.array([-1.0, 0, 0])) == pytest.approx(math.pi)
        assert np.isnan(P.translation_angle(np.zeros(3), np.ones(3)))

    def test_snippet_conversions_match_geometry(self):
        T = torch.from_numpy(_trajectory(3))
        T_src_tgt = torch.stack(
            [geometry.relative_pose(T[1], T[0]), geometry.relative_pose(T[1], T[2])]
        ).numpy()
        first = gn.snippet_from_src_tgt(T_src_tgt, target_index=1)
        np.testing.assert_allclose(first[:, :3, 3], P.snippet_positions(T.numpy()), atol=1e-12)
        np.testing.assert_allclose(gn.src_tgt_from_snippet(first, 1), T_src_tgt, atol=1e-12)

    def test_evaluate_snippet(self):
        T = _trajectory(3, seed=3)
        first_gt = np.linalg.inv(T[0])[None] @ T
        res = P.evaluate_snippet("s", [4, 5, 6], T, first_gt * np.array([1, 1, 1, 1.0]), 1)
        assert res.ate == pytest.approx(0, abs=1e-12)
        assert max(res.atde) == pytest.approx(0, abs=1e-6)
        # a five-point translation rotated by 0.01 rad about y against the true direction
        gt_t = gn.src_tgt_from_snippet(first_gt, 1)[:, :3, 3]
        c, s = math.cos(0.01), math.sin(0.01)
        Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        fp = (Ry @ gt_t.T).T / np.linalg.norm(gt_t, axis=1, keepdims=True)
        res = P.evaluate_snippet("s", [4, 5, 6], T, None, 1, five_point_t=fp)
        assert np.isnan(res.ate)
        np.testing.assert_allclose(res.atde_five_point, [0.01, 0.01], atol=1e-9)
        summary = P.summarize([res])
        assert summary["atde_five_point_mean"] == pytest.approx(0.01) and summary["atde_mean"] is None
        assert summary["n_pairs_common"] == 0 and summary["atde_common_mean"] is None
        # the snippet is counted, but not as one the ATE means average
        assert (summary["n_snippets"], summary["n_snippets_ate"]) == (1, 0) and summary["ate_mean"] is None

    def test_atde_compared_on_the_same_pairs(self):
        T = _trajectory(3, seed=3)
        first_gt = np.linalg.inv(T[0])[None] @ T
        gt_t = gn.src_tgt_from_snippet(first_gt, 1)[:, :3, 3]
        c, s = math.cos(0.02), math.sin(0.02)
        Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        fp = (Ry @ gt_t.T).T / np.linalg.norm(gt_t, axis=1, keepdims=True)
        fp[1] = np.nan  # the five-point algorithm failed on the second pair
        # the network is exact on both pairs; only the pair both have is compared
        res = P.evaluate_snippet("s", [4, 5, 6], T, first_gt, 1, five_point_t=fp)
        summary = P.summarize([res])
        assert (summary["n_pairs"], summary["n_pairs_five_point"], summary["n_pairs_common"]) == (2, 1, 1)
        assert summary["atde_common_mean"] == pytest.approx(0, abs=1e-6)
        assert summary["atde_five_point_common_mean"] == pytest.approx(0.02, abs=1e-9)


class TestSnippetFiles:
    def test_round_trip(self, tmp_path):
        T = _trajectory(5, seed=2)
        first = np.linalg.inv(T[0])[None] @ T
        f = tmp_path / "000010.txt"
        f.write_text(format_snippet([0.1, 0.2, 0.3, 0.4, 0.5], first))
        times, back = read_snippet_file(f, expected_lines=5)
        np.testing.assert_allclose(times, [0.1, 0.2, 0.3, 0.4, 0.5])
        np.testing.assert_allclose(back, first, atol=1e-8)

    def test_wrong_line_count_names_file(self, tmp_path):
        f = tmp_path / "000003.txt"
        f.write_text("0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n")
        with pytest.raises(WorkbenchError, match=r"000003.txt: 2 poses, expected 3"):
            read_snippet_file(f, expected_lines=3)

    def test_bad_line(self, tmp_path):
        f = tmp_path / "000003.txt"
        f.write_text("0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 1\n")
        with pytest.raises(WorkbenchError, match=r"000003.txt:2"):
            read_snippet_file(f)


def test_chain_snippets_rebuilds_trajectory():
    T = _trajectory(6, seed=4)
    snippets = [np.linalg.inv(T[k])[None] @ T[k : k + 3] for k in range(4)]
    scaled = [s.copy() for s in snippets]
    for s in scaled:
        s[:, :3, 3] *= 0.25
    xyz = P.chain_snippets(scaled, [4.0] * 4, T[0])
    np.testing.assert_allclose(xyz, T[:5, :3, 3], atol=1e-9)


class TestPairMotion:
    def test_rotation_angle_small_and_off_orthonormal(self):
        for deg in (0.01, 0.4, 3.0, 90.0, 179.0):
            R = gn.euler_to_rotation(np.array([0.0, np.radians(deg), 0.0]))
            assert P.rotation_angle(R) == pytest.approx(np.radians(deg), rel=1e-9, abs=1e-12)
            # a recorded pose 3e-4 off orthonormal (7-Scenes) still gives the angle
            assert P.rotation_angle(R * (1 + 3e-4)) == pytest.approx(np.radians(deg), rel=1e-6, abs=1e-12)

    def test_pair_motion_and_zero_prediction(self):
        T = _trajectory(5, seed=2)
        base, rot = P.pair_motion(T[1:4], 1)
        for k, s in enumerate((1, 3)):
            assert base[k] == pytest.approx(np.linalg.norm(T[s][:3, 3] - T[2][:3, 3]))
            assert rot[k] == pytest.approx(P.rotation_angle(T[s][:3, :3].T @ T[2][:3, :3]))
        # no motion predicted: scale 0 and ATE sqrt(sum ||gt||^2) / n, not a fitted 1e12
        gt = P.snippet_positions(T[1:4])
        ate, _, scale = P.snippet_ate(gt, P.reference_snippet("zero_motion", 3)[:, :3, 3])
        assert scale == 0 and ate == pytest.approx(np.sqrt((gt**2).sum()) / 3)
