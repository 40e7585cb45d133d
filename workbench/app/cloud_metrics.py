"""Chamfer and ICP RMSE of each model's point cloud against the ground truth's, computed in one
worker thread while a frame is shown; the metrics table updates when they are done."""

from __future__ import annotations

import concurrent.futures
import threading
from collections.abc import Callable

import numpy as np

from workbench.app.failure import cloud_metrics
from workbench.app.scene import cloud_points
from workbench.memo import BoundedCache

__all__ = ["CloudMetrics", "SETTLE_S"]

SETTLE_S = 0.3  # metrics start once a frame has been shown this long
MAX_RESULTS = 4096  # (scene, frame, model) entries kept; a frame shown again is computed again


class CloudMetrics:
    """results: (scene, frame, model) -> {metric: value} ({} while queued).

    shown(scene, frame): whether that frame is still on screen; done(scene, frame): called from
    the worker when a frame's metrics are ready; log: warnings.
    """

    def __init__(
        self,
        shown: Callable[[str, int], bool],
        done: Callable[[str, int], None],
        log: Callable[[str], None],
    ):
        # written by the render thread (queued: {}) and the worker, read by both (workbench.memo)
        self.results = BoundedCache(MAX_RESULTS)
        self.pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sfmwb-metrics")
        self._shown, self._done, self._log = shown, done, log
        self._stop = threading.Event()

    def of(self, scene: str, frame: int, name: str) -> dict[str, float]:
        return self.results.get((scene, frame, name), {})

    def queue(
        self,
        scene: str,
        frame: int,
        name: str,
        pred: np.ndarray,
        gt: np.ndarray,
        K: np.ndarray,
        max_depth: float,
    ) -> None:
        """pred, gt: (H, W) depth in the camera frame (pred median-scaled); K: (3, 3)."""
        key = (scene, frame, name)
        _, queued = self.results.setdefault(key, {})
        if not queued:
            return

        def shown() -> bool:
            return not self._stop.is_set() and self._shown(scene, frame)

        def job():
            # only for a frame the user stays on: while playing or scrubbing, frames that flash
            # by are skipped (and computed if shown again), so the metrics do not slow the switch
            if not shown() or self._stop.wait(SETTLE_S) or not shown():
                self.results.pop(key, None)
                return
            try:
                p, _ = cloud_points(pred, K, np.eye(4), max_depth=max_depth)
                g, _ = cloud_points(gt, K, np.eye(4), max_depth=max_depth)
                self.results.put(key, cloud_metrics(p, g))
            except Exception as e:  # a failing metric must not break the app
                self._log(f"warning: point-cloud metrics of {name} at frame {frame} failed: {e}")
                return
            if shown():
                self._done(scene, frame)

        self.pool.submit(job)

    def stop(self) -> None:
        self._stop.set()
        self.pool.shutdown(wait=True, cancel_futures=True)
