"""Depth on moving objects (workbench.evaluation.holes): abs rel moving / static and hole rate."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.depth_metrics import DepthEvalConfig
from workbench.evaluation.holes import moving_depth_errors, pool_moving_depth


@pytest.fixture(scope="module")
def frame(synth_root):
    from workbench.data.folders import list_scenes

    scene = list_scenes(synth_root, "train")[0]
    for i in range(len(scene)):
        motion = scene.read_motion(i)
        if (motion > 0).sum() > 50:
            return scene.read_depth(i), motion > 0
    pytest.fail("no frame with a moving object")


class TestHoles:
    def test_truth_has_no_holes_and_no_error(self, frame):
        gt, moving = frame
        r = moving_depth_errors(gt, gt.copy(), moving)
        assert r.hole_rate == 0.0 and r.abs_rel_moving == pytest.approx(0.0, abs=1e-6)
        assert r.abs_rel_static == pytest.approx(0.0, abs=1e-6) and r.scale == pytest.approx(1.0)
        assert r.n_moving == int((moving & (gt > 0)).sum()) and r.n_static > r.n_moving

    def test_infinite_on_the_movers_is_all_holes(self, frame):
        gt, moving = frame
        pred = np.where(moving, np.inf, 2.0 * gt).astype(np.float32)
        r = moving_depth_errors(gt, pred, moving)  # median scaling over all valid pixels
        assert r.hole_rate == 1.0 and r.n_holes == r.n_moving
        assert np.isfinite(r.abs_rel_moving) and r.abs_rel_moving > 0.5  # clamped to the 80 m cap
        assert 0.4 < r.scale <= 0.5  # the movers' infinite depths pull the median up a little
        exact = moving_depth_errors(gt, pred / 2, moving, DepthEvalConfig(crop="none", median_scaling=False))
        assert exact.hole_rate == 1.0 and exact.abs_rel_static == pytest.approx(0.0, abs=1e-6)

    def test_threshold_is_one_and_a_half(self):
        gt = np.full((4, 4), 10.0, np.float32)
        moving = np.zeros((4, 4), bool)
        moving[0, :2] = True
        pred = gt.copy()
        pred[0, 0], pred[0, 1] = 14.9, 15.1
        r = moving_depth_errors(gt, pred, moving, DepthEvalConfig(crop="none", median_scaling=False))
        assert r.n_holes == 1 and r.hole_rate == 0.5
        assert r.abs_rel_moving == pytest.approx((0.49 + 0.51) / 2)

    def test_pool_is_pixel_weighted(self, frame):
        gt, moving = frame
        a = moving_depth_errors(gt, gt.copy(), moving)
        b = moving_depth_errors(gt, np.where(moving, np.inf, gt).astype(np.float32), moving)
        p = pool_moving_depth([a, b])
        assert p.hole_rate == 0.5 and p.n_moving == 2 * a.n_moving
        assert p.abs_rel_moving == pytest.approx(b.abs_rel_moving / 2)

    def test_empty_sets_are_nan(self):
        gt = np.full((4, 4), 10.0, np.float32)
        r = moving_depth_errors(gt, gt, np.zeros((4, 4), bool))
        assert np.isnan(r.hole_rate) and np.isnan(r.abs_rel_moving) and r.n_moving == 0
        with pytest.raises(ValueError, match="moving mask"):
            moving_depth_errors(gt, gt, np.zeros((2, 2), bool))
