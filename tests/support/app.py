"""Hooks into a running WorkbenchApp for tests and benchmarks."""

from __future__ import annotations


def wait_idle(app, timeout: float = 10.0) -> None:
    """Wait until the app's queued point-cloud metrics are done."""
    app.cloud_metrics.pool.submit(lambda: None).result(timeout=timeout)


def wait_rendered(app, timeout: float = 20.0) -> None:
    """Wait until the app's render loop shows the newest state."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not app._render_wanted.is_set() and app.rendered_version == app.state.version:
            return
        time.sleep(0.01)
    raise TimeoutError(f"no render of state {app.state.version} within {timeout} s")
