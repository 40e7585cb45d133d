"""Depth metrics of the Eigen protocol against hand-computed values (workbench.depth_metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench import depth_metrics as D
from workbench.errors import WorkbenchError


class TestComputeErrors:
    # gt = [1, 2, 4, 10], pred = [1.2, 3, 4, 5]; worked out by hand below.
    gt = np.array([1.0, 2.0, 4.0, 10.0])
    pred = np.array([1.2, 3.0, 4.0, 5.0])

    def test_each_metric(self):
        m = D.compute_errors(self.gt, self.pred)
        # |gt - pred| / gt = 0.2, 0.5, 0, 0.5
        assert m["abs_rel"] == pytest.approx((0.2 + 0.5 + 0.0 + 0.5) / 4)
        # (gt - pred)^2 / gt = 0.04, 0.5, 0, 2.5
        assert m["sq_rel"] == pytest.approx((0.04 + 0.5 + 0.0 + 2.5) / 4)
        # (gt - pred)^2 = 0.04, 1, 0, 25
        assert m["rmse"] == pytest.approx(math.sqrt((0.04 + 1 + 0 + 25) / 4))
        logs = [math.log(1 / 1.2), math.log(2 / 3), 0.0, math.log(2)]
        assert m["rmse_log"] == pytest.approx(math.sqrt(sum(x * x for x in logs) / 4))
        # max ratios 1.2, 1.5, 1, 2: < 1.25 -> 2 of 4, < 1.5625 -> 3, < 1.953125 -> 3
        assert m["a1"] == pytest.approx(0.5)
        assert m["a2"] == pytest.approx(0.75)
        assert m["a3"] == pytest.approx(0.75)

    def test_perfect(self):
        m = D.compute_errors(self.gt, self.gt)
        assert m == {
            "abs_rel": 0.0,
            "sq_rel": 0.0,
            "rmse": 0.0,
            "rmse_log": 0.0,
            "a1": 1.0,
            "a2": 1.0,
            "a3": 1.0,
        }

    def test_order_is_the_papers(self):
        assert D.METRIC_KEYS == ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")


class TestCrop:
    def test_kitti_size(self):
        m = D.eigen_crop_mask(375, 1242)
        rows = np.flatnonzero(m.any(1))
        cols = np.flatnonzero(m.any(0))
        # 0.40810811*375 = 153.04, 0.99189189*375 = 371.96, 0.03594771*1242 = 44.65, 0.96405229*1242 = 1197.35
        assert (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) == (153, 371, 44, 1197)
        assert m.sum() == (371 - 153) * (1197 - 44)

    def test_crop_excludes_pixels(self):
        gt = np.full((375, 1242), 10.0, np.float32)
        pred = gt.copy()
        pred[:153] = 1000.0  # wrong above the crop only: not scored
        pred[:, :44] = 1000.0
        r = D.evaluate_image(gt, pred, D.DepthEvalConfig(crop="eigen", median_scaling=False))
        assert r.metrics["abs_rel"] == 0.0 and r.n_valid == (371 - 153) * (1197 - 44)
        r = D.evaluate_image(gt, pred, D.DepthEvalConfig(crop="none", median_scaling=False))
        assert r.metrics["abs_rel"] > 1


class TestCaps:
    def test_cap_80_and_50(self):
        gt = np.array([[0.0, 0.0005, 10.0, 60.0, 79.0, 85.0]], np.float32)
        pred = np.full_like(gt, 20.0)
        cfg80 = D.DepthEvalConfig(max_depth=80, crop="none", median_scaling=False)
        cfg50 = D.DepthEvalConfig(max_depth=50, crop="none", median_scaling=False)
        assert D.valid_mask(gt, cfg80).tolist() == [[False, False, True, True, True, False]]
        assert D.valid_mask(gt, cfg50).tolist() == [[False, False, True, False, False, False]]
        r80 = D.evaluate_image(gt, pred, cfg80)
        assert r80.n_valid == 3
        assert r80.metrics["abs_rel"] == pytest.approx((10 / 10 + 40 / 60 + 59 / 79) / 3)
        r50 = D.evaluate_image(gt, pred, cfg50)
        assert r50.metrics["abs_rel"] == pytest.approx(1.0)

    def test_clamp_to_cap(self):
        gt = np.array([[10.0, 40.0]], np.float32)
        pred = np.array([[10.0, 200.0]], np.float32)
        r = D.evaluate_image(gt, pred, D.DepthEvalConfig(max_depth=50, crop="none", median_scaling=False))
        # 200 is clamped to 50: errors 0 and 10/40
        assert r.metrics["abs_rel"] == pytest.approx((0 + 10 / 40) / 2)
        gt = np.array([[10.0, 40.0]], np.float32)
        pred = np.array([[10.0, 1e-6]], np.float32)
        r = D.evaluate_image(gt, pred, D.DepthEvalConfig(crop="none", median_scaling=False))
        assert r.metrics["abs_rel"] == pytest.approx((0 + (40 - 1e-3) / 40) / 2)


class TestProtocol:
    def _gt(self, seed=0, shape=(60, 200)):
        rng = np.random.default_rng(seed)
        gt = rng.uniform(2, 70, size=shape).astype(np.float32)
        gt[rng.random(shape) < 0.6] = 0  # sparse, like projected LiDAR
        return gt

    def test_gt_against_itself_is_perfect(self):
        gt = self._gt()
        pred = np.where(gt > 0, gt, 1.0).astype(np.float32)
        r = D.evaluate_image(gt, pred, D.DepthEvalConfig(crop="eigen"))
        assert r.scale == pytest.approx(1.0)
        assert r.metrics["abs_rel"] == pytest.approx(0, abs=1e-7)
        assert r.metrics["rmse"] == pytest.approx(0, abs=1e-5)
        assert r.metrics["a1"] == 1.0

    def test_global_scale_is_perfect_after_median_scaling(self):
        gt = self._gt(1)
        pred = np.where(gt > 0, gt, 1.0).astype(np.float32) / 7.3
        r = D.evaluate_image(gt, pred, D.DepthEvalConfig())
        assert r.scale == pytest.approx(7.3, rel=1e-5)
        assert r.metrics["abs_rel"] == pytest.approx(0, abs=1e-6)
        assert r.metrics["a1"] == 1.0
        r = D.evaluate_image(gt, pred, D.DepthEvalConfig(median_scaling=False))
        assert r.metrics["abs_rel"] > 0.8

    def test_prediction_resized_bilinear(self):
        gt = np.full((40, 80), 5.0, np.float32)
        pred = np.full((8, 16), 2.5, np.float32)
        r = D.evaluate_image(gt, pred, D.DepthEvalConfig(crop="none", median_scaling=False))
        assert r.metrics["abs_rel"] == pytest.approx(0.5)
        up = D.resize_depth(np.array([[0.0, 4.0]], np.float32), (1, 4))
        np.testing.assert_allclose(up[0], [0, 1, 3, 4])  # half-pixel aligned bilinear

    def test_no_valid_pixels(self):
        assert D.evaluate_image(np.zeros((10, 10), np.float32), np.ones((10, 10), np.float32)) is None

    def test_mean_over_images(self):
        a = D.ImageDepthResult({k: 1.0 for k in D.METRIC_KEYS}, 1.0, 1)
        b = D.ImageDepthResult({k: 3.0 for k in D.METRIC_KEYS}, 1.0, 1)
        assert D.mean_metrics([a, b]) == {k: 2.0 for k in D.METRIC_KEYS}

    @pytest.mark.parametrize("bad", [np.nan, -1.0, 0.0, np.inf])
    def test_bad_prediction(self, bad):
        pred = np.ones((4, 4), np.float32)
        pred[1, 2] = bad
        with pytest.raises(WorkbenchError, match="pred.npy"):
            D.check_prediction(pred, "pred.npy")
