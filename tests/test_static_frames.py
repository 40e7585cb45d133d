"""The motion measure and the thinning of workbench.data.static_frames on synthetic flows and
tiny images (the real sequences: tests/test_prepare_real.py)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.data.static_frames import MotionConfig, rotation_compensated_parallax, thin_by_parallax
from workbench.errors import WorkbenchError

K = np.array([[200.0, 0, 104], [0, 200.0, 32], [0, 0, 1]])
H, W = 64, 208


def _rot(axis_angle) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(axis_angle, np.float64).reshape(3, 1))[0]


def _flow(R: np.ndarray, t: np.ndarray, depth: float) -> np.ndarray:
    """(H, W, 2) flow of a camera moving by (R, t) (X_b = R X_a + t) in front of a wall."""
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([xs, ys, np.ones_like(xs)], -1) @ np.linalg.inv(K).T  # (H, W, 3), z = 1
    Xb = (rays * depth) @ R.T + t
    pb = Xb @ K.T
    return np.stack([pb[..., 0] / pb[..., 2] - xs, pb[..., 1] / pb[..., 2] - ys], -1)


class TestParallax:
    def test_pure_rotation_is_no_parallax(self):
        R = _rot([0.01, -0.03, 0.005])  # ~1.8 degrees: ~6 px of flow
        flow = _flow(R, np.zeros(3), 5.0)
        assert np.median(np.linalg.norm(flow, axis=-1)) > 5
        parallax, R_fit = rotation_compensated_parallax(flow, K)
        assert parallax < 0.02
        np.testing.assert_allclose(R_fit, R, atol=1e-4)

    def test_translation_is_parallax_and_scales_with_it(self):
        R = _rot([0.0, 0.02, 0.0])
        p1, _ = rotation_compensated_parallax(_flow(R, np.array([0.0, 0.0, -0.1]), 5.0), K)
        p2, _ = rotation_compensated_parallax(_flow(R, np.array([0.0, 0.0, -0.2]), 5.0), K)
        assert p1 > 0.5 and p2 == pytest.approx(2 * p1, rel=0.1)

    def test_no_finite_flow(self):
        parallax, R = rotation_compensated_parallax(np.full((H, W, 2), np.nan), K)
        assert np.isnan(parallax) and np.array_equal(R, np.eye(3))


def _textured(seed: int = 0) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, (H, W)).astype(np.uint8), (5, 5), 1.5)
    return np.repeat(img[..., None], 3, axis=2)


class TestThinning:
    def test_standing_camera_keeps_its_first_frame(self):
        img = _textured()
        th = thin_by_parallax(list(range(6)), lambda k: img, K, MotionConfig(min_parallax=1.0))
        assert th.kept == (0,) and th.dropped == 5
        # every frame was measured against the last KEPT frame, not its neighbour
        assert [m.ref for m in th.measured] == [0] * 5
        assert "5 of 6 frames dropped as static or slow" in th.note("s")

    def test_off_reads_nothing(self):
        def boom(k):
            raise AssertionError("read with --min-parallax 0")

        th = thin_by_parallax(list(range(4)), boom, K, MotionConfig(min_parallax=0))
        assert th.kept == (0, 1, 2, 3) and "off" in th.note("s")

    def test_flat_frames_are_kept(self):
        flat = np.full((H, W, 3), 90, np.uint8)
        th = thin_by_parallax(list(range(3)), lambda k: flat, K, MotionConfig(min_parallax=1.0))
        assert th.kept == (0, 1, 2)  # no texture, no evidence: nothing dropped

    def test_other_size_names_the_frame(self):
        imgs = [_textured(), _textured()[:32]]
        with pytest.raises(WorkbenchError, match="frame-1: image size"):
            thin_by_parallax(["frame-0", "frame-1"], lambda f: imgs[int(f[-1])], K, MotionConfig())

    def test_config_checks(self):
        with pytest.raises(WorkbenchError, match="--min-parallax"):
            MotionConfig(min_parallax=-1)
