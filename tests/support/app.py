"""Hooks into a running WorkbenchApp for tests and benchmarks."""

from __future__ import annotations


def wait_idle(app, timeout: float = 10.0) -> None:
    """Wait until the app's queued point-cloud metrics are done."""
    app.cloud_metrics.pool.submit(lambda: None).result(timeout=timeout)
