"""The app's shared view state: what the user has chosen, guarded by one lock.

viser runs callbacks in a thread pool, concurrently with the play loop and with each other.
Every read and write of the view goes through :class:`AppState`, which hands out immutable
snapshots (:class:`ViewState`), so a render never sees half an update.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Literal

__all__ = ["ViewState", "AppState"]

ColorMode = Literal["image", "error", "cloud"]  # cloud: one colour per cloud (model, GT)


@dataclasses.dataclass(frozen=True)
class ViewState:
    """One consistent view: the scene and frame shown and every display option."""

    scene: str
    frame: int = 0
    playing: bool = False
    fps: float = 5.0
    color_mode: ColorMode = "image"
    visible: tuple[tuple[str, bool], ...] = ()  # (cloud name, shown): models and "ground truth"
    pixel: tuple[int, int] | None = None  # (u, v) target pixel for the epipolar inspection
    point_size: float = 0.08
    recording: str | None = None
    recording_step: int = 0

    def is_visible(self, name: str) -> bool:
        return dict(self.visible).get(name, True)


class AppState:
    """The mutable holder of the current :class:`ViewState`; thread-safe.

    `n_frames` maps scene name -> number of frames, so updates can clamp the frame index.
    """

    def __init__(self, initial: ViewState, n_frames: dict[str, int]):
        self._lock = threading.RLock()
        self._view = initial
        self._n_frames = dict(n_frames)
        self.version = 0  # bumped on every change; renders compare it to skip stale work

    @property
    def view(self) -> ViewState:
        with self._lock:
            return self._view

    def n_frames(self, scene: str | None = None) -> int:
        with self._lock:
            return self._n_frames[scene or self._view.scene]

    def update(self, **changes) -> ViewState:
        """Apply `changes` (ViewState fields) atomically; the frame is clamped to the scene."""
        with self._lock:
            view = dataclasses.replace(self._view, **changes)
            if "scene" in changes and changes["scene"] != self._view.scene and "frame" not in changes:
                view = dataclasses.replace(view, frame=0, pixel=None)
            n = self._n_frames[view.scene]
            view = dataclasses.replace(view, frame=max(0, min(int(view.frame), n - 1)))
            if view != self._view:
                self._view = view
                self.version += 1
            return self._view

    def set_visible(self, name: str, shown: bool) -> ViewState:
        with self._lock:
            vis = dict(self._view.visible)
            vis[name] = bool(shown)
            return self.update(visible=tuple(sorted(vis.items())))

    def step(self, delta: int, wrap: bool = False) -> ViewState:
        """Move the frame by `delta` (wrapping around the scene's end when `wrap`)."""
        with self._lock:
            n = self._n_frames[self._view.scene]
            f = self._view.frame + delta
            f = f % n if wrap else max(0, min(f, n - 1))
            return self.update(frame=f)
