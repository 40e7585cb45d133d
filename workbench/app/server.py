"""The running app: the viser server, its panels and callbacks, and the render loop.

Callbacks only record what changed in :class:`~workbench.app.state.AppState` and ask for a
render; one render loop (its own thread, as viser's colmap example's main loop) renders the
newest state whenever one was asked for (requests that arrive during a render merge into the
next one), and each render
(:class:`~workbench.app.frame_renderer.FrameRenderer`) updates the scene inside ``server.atomic()``.
Threads: viser calls the callbacks from its thread pool (and synchronously when Python assigns a
handle's value); a play loop advances the frame; a worker computes point-cloud metrics
(:mod:`workbench.app.cloud_metrics`). What is loaded before the server starts:
:mod:`workbench.app.inputs`; per-scene caches: :mod:`workbench.app.scene_cache`.

What these threads share: the view state (immutable snapshots; a render takes one and reads
nothing else of the view), written only by callbacks that read their handles under one GUI lock
(so the state ends as the handles show, whatever order several clients' callbacks run in); the
scene nodes, touched under the render lock; and the in-memory caches (frames, rays, the
diagnostics caches, point-cloud metrics), each a bounded ``workbench.memo.BoundedCache``.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from workbench.app.cloud_metrics import CloudMetrics
from workbench.app.failure import rank_frames
from workbench.app.frame_renderer import FrameRenderer, RenderView, metrics_text
from workbench.app.frames import FrameCache
from workbench.app.inputs import AppConfig, AppInputs, AppModel, load_inputs
from workbench.app.panels import (
    build_epipolar_panel,
    build_failure_panel,
    build_image_panel,
    build_scrub_panel,
    build_view_panel,
)
from workbench.app.scene import GT_NAME, SceneView, pick_pixel
from workbench.app.scene_cache import SceneCaches, weight_range
from workbench.app.state import AppState, ViewState

__all__ = ["AppConfig", "AppModel", "AppInputs", "load_inputs", "WorkbenchApp", "serve"]


class WorkbenchApp:
    """The running app. `start()` binds the server; `stop()` shuts everything down."""

    def __init__(
        self,
        inputs: AppInputs,
        host: str = "127.0.0.1",
        port: int = 8080,
        log: Callable[[str], None] = lambda m: print(m, file=sys.stderr),
    ):
        self.inputs = inputs
        self.dataset = inputs.dataset
        self.models = inputs.models
        self.offsets = inputs.offsets
        self.host, self.requested_port, self.log = host, port, log
        first = self.dataset.scenes[0]
        self.state = AppState(ViewState(scene=first.name), {s.name: len(s) for s in self.dataset.scenes})
        self._render_lock = threading.RLock()
        # held while a callback reads the handles it was called for and writes the state, so
        # that after concurrent changes (several browser tabs, the play loop) the state is what
        # the handles show (re-entrant: setting a handle runs its callback in the same thread)
        self._gui_lock = threading.RLock()
        self._pending_lock = threading.Lock()
        self._render_wanted = threading.Event()
        self._hold = 0
        self.rendered_version = -1  # the state version the scene shows
        self.scene_caches = SceneCaches(self.dataset, self.models, self.offsets)
        self.frames = FrameCache()
        self.cloud_metrics = CloudMetrics(self._is_shown, self._cloud_metrics_done, log)
        self._stop = threading.Event()
        self._play_thread: threading.Thread | None = None
        self._render_thread: threading.Thread | None = None
        self.pick: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)), np.zeros((0, 2), int))
        self.weight_range = weight_range(self.models)
        self.server = None
        self.render_view: RenderView | None = None  # what a render reads, once the panels exist
        self.last_render_s = float("nan")
        self.last_frame_info: dict = {}
        self.ranked: list = []

    # ---------------------------------------------------------------- lifecycle

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self) -> WorkbenchApp:
        import viser

        self.server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        if self.port != self.requested_port:
            self.log(f"port {self.requested_port} is in use; serving on port {self.port} instead")
        self.server.gui.configure_theme(
            control_width="large", dark_mode=True, show_share_button=False, brand_color=(255, 127, 14)
        )
        self._build_gui()
        self.render_view = self._render_view()
        self._render_thread = threading.Thread(target=self._render_loop, name="sfmwb-render", daemon=True)
        self._render_thread.start()
        self._on_scene_changed()
        self._play_thread = threading.Thread(target=self._play_loop, name="sfmwb-play", daemon=True)
        self._play_thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for thread in (self._play_thread, self._render_thread):
            if thread is not None:
                thread.join(timeout=5)
        self.cloud_metrics.stop()
        if self.server is not None:
            self.server.stop()

    # ---------------------------------------------------------------- GUI

    def _build_gui(self) -> None:
        s = self.server
        first = self.dataset.scenes[0]
        self.scene_view = SceneView(s, [m.name for m in self.models], len(self.offsets))
        s.gui.main_panel.dock_left()
        self.scrub = build_scrub_panel(s, self.dataset.names, len(first))
        self.view = build_view_panel(s, [m.name for m in self.models] + [GT_NAME])
        self.epi = build_epipolar_panel(s, self.dataset.image_size[first.name])
        self.failure = build_failure_panel(s, [m.name for m in self.models])
        self.image_panel_handle, self.images = build_image_panel(s, np.zeros((64, 208, 3), np.uint8))
        self.image_panel_handle.dock_right()
        self.image_panel_handle.set_width(680)
        self.recording_view = None
        if self.inputs.recordings:
            from workbench.app.recordings import RecordingView

            self.recording_view = RecordingView(s, self.inputs.recordings, self.image_panel_handle)
        if self.inputs.problems:
            self.images.gui_notices.content = "\n".join(f"- ⚠ {p}" for p in self.inputs.problems)
            self.images.gui_notices.visible = True

        sc = self.scrub
        sc.gui_scene.on_update(lambda _: self._on_scene_changed())
        sc.gui_frame.on_update(lambda _: self._changed(frame=lambda: int(sc.gui_frame.value)))
        sc.gui_prev.on_click(lambda _: self._step(-1))
        sc.gui_next.on_click(lambda _: self._step(+1))
        sc.gui_play.on_click(lambda _: self._toggle_play())
        sc.gui_fps.on_update(lambda _: self._changed(fps=lambda: float(sc.gui_fps.value)))
        for name, h in self.view.gui_visible.items():
            h.on_update(lambda _, n=name, h=h: self._changed_visible(n, lambda: bool(h.value)))
        v = self.view
        v.gui_color.on_update(lambda _: self._changed(color_mode=lambda: v.gui_color.value))
        v.gui_point_size.on_update(lambda _: self._changed(point_size=lambda: float(v.gui_point_size.value)))
        self.view.gui_trajectories.on_update(lambda _: self._apply_trajectories())
        self.view.gui_camera.on_click(lambda _: self._place_camera())
        pixel = lambda: (int(self.epi.gui_u.value), int(self.epi.gui_v.value))  # noqa: E731
        self.epi.gui_u.on_update(lambda _: self._changed(pixel=pixel))
        self.epi.gui_v.on_update(lambda _: self._changed(pixel=pixel))
        self.epi.gui_clear.on_click(lambda _: self._changed(pixel=lambda: None))
        f = self.failure
        for h in (f.gui_ranking, f.gui_model, f.gui_other):
            h.on_update(lambda _: self._update_failures())
        for k, b in enumerate(f.gui_cases):
            b.on_click(lambda _, k=k: self.choose_failure(k))
        s.scene.on_click()(self._on_scene_click)

    def _render_view(self) -> RenderView:
        """What :class:`~workbench.app.frame_renderer.FrameRenderer` reads of this app (after
        :meth:`_build_gui`: it holds the panels)."""
        return RenderView(
            dataset=self.dataset,
            models=tuple(self.models),
            offsets=tuple(self.offsets),
            scene_caches=self.scene_caches,
            frames=self.frames,
            cloud_metrics=self.cloud_metrics,
            weight_range=self.weight_range,
            scene_view=self.scene_view,
            images=self.images,
            epipolar=self.epi,
            atomic=self.server.atomic,
            set_pick=self.set_pick,
        )

    def set_pick(self, pick: tuple[np.ndarray, np.ndarray]) -> None:
        """The points a click in the 3D view picks a pixel from: ((M, 3) world points, (M, 2)
        int [u, v] pixels) of the frame shown (a render sets them)."""
        self.pick = pick

    def _changed(self, **readers: Callable[[], object]) -> None:
        """Set state fields from their handles' values, read now (under the GUI lock: a callback
        that ran late cannot put back a value the handle no longer shows)."""
        with self._gui_lock:
            self.state.update(**{k: read() for k, read in readers.items()})
        self.request_render()

    def _changed_visible(self, name: str, shown: Callable[[], bool]) -> None:
        with self._gui_lock:
            self.state.set_visible(name, shown())
        self.request_render()

    def _step(self, delta: int, wrap: bool = False) -> None:
        with self._gui_lock:
            view = self.state.step(delta, wrap=wrap)
            self.scrub.gui_frame.value = view.frame  # fires the slider's callback if it moved

    def _toggle_play(self) -> None:
        with self._gui_lock:
            playing = not self.state.view.playing
            self.state.update(playing=playing)
            self.scrub.gui_play.label = "Pause" if playing else "Play"
            self.scrub.gui_play.icon = "player-pause" if playing else "player-play"

    def _play_loop(self) -> None:
        while not self._stop.is_set():
            view = self.state.view
            if self._stop.wait(1.0 / max(view.fps, 0.1)):
                return
            if self.state.view.playing and self.server is not None:
                self._step(1, wrap=True)

    @contextlib.contextmanager
    def _batch(self):
        """Hold renders while several handles are set; render once at the end."""
        with self._pending_lock:
            self._hold += 1
        try:
            yield
        finally:
            with self._pending_lock:
                self._hold -= 1
            self.request_render()

    def _on_scene_changed(self) -> None:
        with self._gui_lock, self._batch():
            name = self.scrub.gui_scene.value
            self.state.update(scene=name, frame=0, pixel=None)
            n = self.state.n_frames(name)
            self.scrub.gui_frame.max = max(n - 1, 0)
            self.scrub.gui_frame.value = 0
            H, W = self.dataset.image_size[name]
            self.epi.gui_u.max, self.epi.gui_v.max = W - 1, H - 1
            self.scene_caches[name]
            self._apply_trajectories()
            self._place_camera(move_clients=False)
            self._update_failures()

    def _place_camera(self, move_clients: bool = True) -> None:
        """Look at the current target from behind and above its camera (the initial view, and
        the 'view from the camera' button)."""
        view = self.state.view
        scene = self.dataset.scene(view.scene)
        sc = self.scene_caches[view.scene]
        traj = scene.poses if scene.poses is not None else next(iter(sc.trajectories.values()), None)
        T = traj[view.frame] if traj is not None else np.eye(4)
        if not np.isfinite(T).all():
            T = np.eye(4)
        c, R = T[:3, 3], T[:3, :3]
        fwd, up = R @ np.array([0.0, 0.0, 1.0]), R @ np.array([0.0, -1.0, 0.0])
        d = sc.scale / 0.06  # the median depth of the scene
        eye, target = c - 0.5 * d * fwd + 0.3 * d * up, c + 0.6 * d * fwd
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = tuple(eye), tuple(target), tuple(up)
        if move_clients:
            for client in self.server.get_clients().values():
                with client.atomic():
                    client.camera.up_direction = tuple(up)
                    client.camera.position = tuple(eye)
                    client.camera.look_at = tuple(target)

    def _on_scene_click(self, event) -> None:
        pts, pix = self.pick
        uv = pick_pixel(event.ray_origin, event.ray_direction, pts, pix)
        if uv is None:
            return
        with self._gui_lock, self._batch():
            self.epi.gui_u.value, self.epi.gui_v.value = uv
            self.state.update(pixel=uv)

    # ---------------------------------------------------------------- failure cases

    def _is_shown(self, scene: str, frame: int) -> bool:
        view = self.state.view
        return (view.scene, view.frame) == (scene, frame)

    def _cloud_metrics_done(self, scene: str, frame: int) -> None:
        with self._render_lock:
            self.images.gui_metrics.content = metrics_text(self.render_view, self.state.view)

    def _model(self, name: str) -> AppModel | None:
        return next((m for m in self.models if m.name == name), None)

    def _update_failures(self) -> None:
        with self._gui_lock:
            self._rank_failures()

    def _rank_failures(self) -> None:
        f = self.failure
        scene = self.state.view.scene
        ranking = f.gui_ranking.value
        a, b = self._model(f.gui_model.value), self._model(f.gui_other.value)
        pa = a.scene(scene) if a else None
        pb = b.scene(scene) if b is not None and b is not a else None
        ranked, note = rank_frames(
            ranking,
            pa,
            pb,
            a.name if a else "",
            b.name if b else "",
            top=len(f.gui_cases),
            has_motion=self.dataset.has_motion,
        )
        self.ranked = ranked
        with self.server.atomic():
            f.gui_note.content = note
            for k, btn in enumerate(f.gui_cases):
                if k < len(ranked):
                    btn.label = f"#{k + 1}  {ranked[k].label}"
                    btn.visible = True
                else:
                    btn.visible = False

    def choose_failure(self, k: int) -> None:
        """Jump the frame slider to the k-th ranked failure case."""
        ranked = self.ranked  # one list: a callback may replace it meanwhile
        if k < len(ranked):
            self.scrub.gui_frame.value = ranked[k].frame

    def _apply_trajectories(self) -> None:
        name = self.state.view.scene
        sc = self.scene_caches[name]
        shown = bool(self.view.gui_trajectories.value)
        with self._render_lock, self.server.atomic():
            for key in [m.name for m in self.models] + [GT_NAME]:
                T = sc.trajectories.get(key)
                self.scene_view.set_trajectory(
                    key, T if T is not None else np.full((2, 4, 4), np.nan), shown, sc.scale
                )

    # ---------------------------------------------------------------- rendering

    def request_render(self) -> None:
        """Ask the render loop to show the newest state (returns at once)."""
        self._render_wanted.set()

    @property
    def shows_newest_state(self) -> bool:
        """No render asked for is still to come, and the scene shows the state's newest version."""
        return not self._render_wanted.is_set() and self.rendered_version == self.state.version

    def _render_loop(self) -> None:
        while not self._stop.is_set():
            if not self._render_wanted.wait(0.1):
                continue
            with self._pending_lock:
                held = self._hold > 0
                if not held:
                    self._render_wanted.clear()
            if held:  # several handles are being set: render once they all are
                self._stop.wait(0.005)
                continue
            try:
                self.render()
            except Exception as e:  # a failing render is reported; the next request tries again
                self.log(f"warning: render failed: {type(e).__name__}: {e}")

    def render(self, view: ViewState | None = None, force: bool = False) -> None:
        """Update every image and scene node for `view` (default: the newest state) under the
        render lock, in one atomic scene update."""
        with self._render_lock:
            version = self.state.version  # read before the view: the view is at least this new
            view = view if view is not None else self.state.view
            if not force and version == self.rendered_version:
                return
            t0 = time.perf_counter()
            frame = FrameRenderer(self.render_view, view).run()
            self.rendered_version = version
            self.last_frame_info = frame
            self.last_render_s = time.perf_counter() - t0


def serve(app: WorkbenchApp, ready: Callable[[str], None] | None = None) -> None:
    """Run until Ctrl-C or SIGTERM (both a KeyboardInterrupt under `sfmwb`, workbench.interrupts),
    then stop the server cleanly."""
    try:
        if ready:
            ready(app.url)
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
