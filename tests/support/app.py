"""Hooks into a running WorkbenchApp for tests: the package's own (workbench.app.headless), which
the app benchmark uses too."""

from workbench.app.headless import no_progress, wait_idle, wait_rendered

__all__ = ["wait_idle", "wait_rendered", "no_progress"]
