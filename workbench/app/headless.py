"""A running :class:`~workbench.app.server.WorkbenchApp` driven without a browser (the tests
and the app benchmark): waits on its render loop and on its point-cloud metrics worker, and a
progress (``prediction_types.Progress``) that shows nothing."""

from __future__ import annotations

import time

__all__ = ["wait_idle", "wait_rendered", "no_progress"]


def wait_idle(app, timeout: float = 10.0) -> None:
    """Wait until the app's queued point-cloud metrics are done."""
    app.cloud_metrics.pool.submit(lambda: None).result(timeout=timeout)


def wait_rendered(app, timeout: float = 20.0) -> None:
    """Wait until the app's render loop shows the newest state; TimeoutError after `timeout` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if app.shows_newest_state:
            return
        time.sleep(0.01)
    raise TimeoutError(f"no render of state {app.state.version} within {timeout} s")


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def no_progress(desc: str, total: int) -> _NoBar:
    """A progress bar that shows nothing (for timings, and where a test counts the calls)."""
    return _NoBar()
