"""The workbench app: load the inputs, start the viser server, wire the callbacks, render frames.

Threads: viser calls the callbacks from its thread pool (and synchronously when Python assigns a
handle's value); a play loop advances the frame; a worker computes point-cloud metrics. Shared
state lives in :class:`~workbench.app.state.AppState`; renders are serialised by one lock and
coalesced (a request that arrives while a render runs makes that render run once more with the
newest state), and each render updates the scene inside ``server.atomic()``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from workbench.app import images as im
from workbench.app.failure import cloud_metrics, rank_by_auc, rank_by_difference, rank_by_error
from workbench.app.panels import (
    build_epipolar_panel,
    build_failure_panel,
    build_image_panel,
    build_scrub_panel,
    build_view_panel,
    metrics_markdown,
    weight_histogram_figure,
)
from workbench.app.scene import (
    GT_NAME,
    CloudSpec,
    SceneView,
    align_scale,
    chain_trajectory,
    cloud_points,
    error_colors,
    pick_pixel,
    scale_trajectory,
)
from workbench.app.sources import (
    Dataset,
    ScenePredictions,
    essential_for_scene,
    load_model_predictions,
    make_source,
    open_dataset,
)
from workbench.app.state import AppState, ViewState
from workbench.data.folders import SceneData
from workbench.data.snippets import source_offsets
from workbench.errors import WorkbenchError

__all__ = ["AppConfig", "LoadedModel", "AppInputs", "load_inputs", "WorkbenchApp", "serve"]

TILE_MAX_WIDTH = 320  # the panel shows about 220 px a tile: larger tiles only cost JPEG time
TILE_MIN_WIDTH = 300
ERROR_RANGE = im.Range(0.0, 0.5, "magma")
METRICS_SETTLE_S = 0.3  # point-cloud metrics start once a frame has been shown this long
EXP_RANGE = im.Range(0.0, 1.0, "viridis")


@dataclasses.dataclass(frozen=True)
class AppConfig:
    """What `sfmwb app` was given."""

    data: Path
    models: tuple[tuple[str, Path], ...] = ()
    recordings: tuple[Path, ...] = ()
    host: str = "127.0.0.1"
    port: int = 8080
    snippet_length: int = 3
    stride: int = 1


@dataclasses.dataclass
class LoadedModel:
    name: str
    kind: str
    path: Path
    predictions: dict[str, ScenePredictions]


@dataclasses.dataclass
class AppInputs:
    """Everything loaded before the server starts; `problems` lists the inputs left out."""

    dataset: Dataset
    models: list[LoadedModel]
    offsets: list[int]
    recordings: list = dataclasses.field(default_factory=list)
    problems: list[str] = dataclasses.field(default_factory=list)


def load_inputs(
    config: AppConfig, log: Callable[[str], None] = lambda m: print(m, file=sys.stderr), progress=None
) -> AppInputs:
    """Open the dataset (an error here stops the app) and each model and recording (an error
    there is reported and that input is left out)."""
    dataset = open_dataset(config.data)
    offsets = source_offsets(config.snippet_length, config.stride)
    inputs = AppInputs(dataset=dataset, models=[], offsets=offsets)
    names = [n for n, _ in config.models]
    if len(set(names)) != len(names):
        raise WorkbenchError(f"--model names must differ, got {names}")
    for name, path in config.models:
        try:
            source = make_source(name, path)
            for w in getattr(source, "warnings", ()):  # e.g. NaN rows in a predictions folder
                inputs.problems.append(f"model {name!r}: {w}")
                log(f"warning: {w}")
            kwargs = {} if progress is None else {"progress": progress}
            preds = load_model_predictions(source, dataset, offsets, log=log, **kwargs)
            inputs.models.append(LoadedModel(name, source.kind, Path(path), preds))
        except WorkbenchError as e:
            msg = f"model {name!r} left out: {e}"
            inputs.problems.append(msg)
            log(f"warning: {msg}")
    for path in config.recordings:
        try:
            from workbench.app.recordings import open_recording

            inputs.recordings.append(open_recording(Path(path), dataset))
        except WorkbenchError as e:
            msg = f"recording {path} left out: {e}"
            inputs.problems.append(msg)
            log(f"warning: {msg}")
    return inputs


@dataclasses.dataclass
class _SceneCache:
    """Per-scene things computed once: display ranges, E, trajectories, frustum size."""

    depth_range: im.Range
    E: np.ndarray | None
    trajectories: dict[str, np.ndarray]
    scale: float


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
        self._pending_lock = threading.Lock()
        self._pending = False
        self._rendering = False
        self._hold = 0
        self._rendered_version = -1
        self._scene_cache: dict[str, _SceneCache] = {}
        self._images: dict[tuple[str, int], np.ndarray] = {}
        self._image_lock = threading.Lock()
        self._cloud_metrics: dict[tuple[str, int, str], dict[str, float]] = {}
        self._metrics_pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sfmwb-metrics")
        self._stop = threading.Event()
        self._play_thread: threading.Thread | None = None
        self._pick: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)), np.zeros((0, 2), int))
        self.weight_range = self._weight_range()
        self.server = None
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
        self._on_scene_changed()
        self._play_thread = threading.Thread(target=self._play_loop, name="sfmwb-play", daemon=True)
        self._play_thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._play_thread is not None:
            self._play_thread.join(timeout=2)
        self._metrics_pool.shutdown(wait=True, cancel_futures=True)
        if self.server is not None:
            self.server.stop()

    def wait_idle(self, timeout: float = 10.0) -> None:
        """Wait until queued point-cloud metrics are done (tests)."""
        done = self._metrics_pool.submit(lambda: None)
        done.result(timeout=timeout)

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

            self.recording_view = RecordingView(self, self.inputs.recordings, self.image_panel_handle)
        if self.inputs.problems:
            self.images.gui_notices.content = "\n".join(f"- ⚠ {p}" for p in self.inputs.problems)
            self.images.gui_notices.visible = True

        sc = self.scrub
        sc.gui_scene.on_update(lambda _: self._on_scene_changed())
        sc.gui_frame.on_update(lambda e: self._changed(frame=int(e.target.value)))
        sc.gui_prev.on_click(lambda _: self._step(-1))
        sc.gui_next.on_click(lambda _: self._step(+1))
        sc.gui_play.on_click(lambda _: self._toggle_play())
        sc.gui_fps.on_update(lambda e: self._changed(fps=float(e.target.value)))
        for name, h in self.view.gui_visible.items():
            h.on_update(lambda e, n=name: self._changed_visible(n, e.target.value))
        self.view.gui_color.on_update(lambda e: self._changed(color_mode=e.target.value))
        self.view.gui_point_size.on_update(lambda e: self._changed(point_size=float(e.target.value)))
        self.view.gui_trajectories.on_update(lambda _: self._apply_trajectories())
        self.view.gui_camera.on_click(lambda _: self._place_camera())
        self.epi.gui_u.on_update(
            lambda _: self._changed(pixel=(int(self.epi.gui_u.value), int(self.epi.gui_v.value)))
        )
        self.epi.gui_v.on_update(
            lambda _: self._changed(pixel=(int(self.epi.gui_u.value), int(self.epi.gui_v.value)))
        )
        self.epi.gui_clear.on_click(lambda _: self._changed(pixel=None))
        f = self.failure
        for h in (f.gui_ranking, f.gui_model, f.gui_other):
            h.on_update(lambda _: self._update_failures())
        for k, b in enumerate(f.gui_cases):
            b.on_click(lambda _, k=k: self.choose_failure(k))
        s.scene.on_click()(self._on_scene_click)

    def _changed(self, **changes) -> None:
        self.state.update(**changes)
        self.request_render()

    def _changed_visible(self, name: str, shown: bool) -> None:
        self.state.set_visible(name, shown)
        self.request_render()

    def _step(self, delta: int) -> None:
        view = self.state.step(delta)
        self.scrub.gui_frame.value = view.frame  # fires the slider's callback if it moved

    def _toggle_play(self) -> None:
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
                nxt = self.state.step(1, wrap=True)
                self.scrub.gui_frame.value = nxt.frame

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
        name = self.scrub.gui_scene.value
        with self._batch():
            self.state.update(scene=name, frame=0, pixel=None)
            n = self.state.n_frames(name)
            self.scrub.gui_frame.max = max(n - 1, 0)
            self.scrub.gui_frame.value = 0
            H, W = self.dataset.image_size[name]
            self.epi.gui_u.max, self.epi.gui_v.max = W - 1, H - 1
            self._scene(name)
            self._apply_trajectories()
            self._place_camera(move_clients=False)
            self._update_failures()

    def _place_camera(self, move_clients: bool = True) -> None:
        """Look at the current target from behind and above its camera (the initial view, and
        the 'view from the camera' button)."""
        view = self.state.view
        scene = self.dataset.scene(view.scene)
        sc = self._scene(view.scene)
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
        pts, pix = self._pick
        uv = pick_pixel(event.ray_origin, event.ray_direction, pts, pix)
        if uv is None:
            return
        with self._batch():
            self.epi.gui_u.value, self.epi.gui_v.value = uv
            self.state.update(pixel=uv)

    # ---------------------------------------------------------------- failure cases

    def _model(self, name: str) -> LoadedModel | None:
        return next((m for m in self.models if m.name == name), None)

    def _update_failures(self) -> None:
        f = self.failure
        scene = self.state.view.scene
        ranking = f.gui_ranking.value
        a, b = self._model(f.gui_model.value), self._model(f.gui_other.value)
        pa = a.predictions.get(scene) if a else None
        pb = b.predictions.get(scene) if b else None
        note = ""
        ranked = []
        if pa is None:
            note = "_no predictions of this model for this sequence_"
        elif ranking == "largest error":
            ranked = rank_by_error(pa.metrics, top=len(f.gui_cases))
        elif ranking in ("loses most to", "wins most over"):
            if pb is None or a is b:
                note = "_choose two different models_"
            else:
                ranked = rank_by_difference(
                    pa.metrics, pb.metrics, top=len(f.gui_cases), wins=ranking == "wins most over"
                )
                note = f"abs rel of **{a.name}** minus **{b.name}**"
        else:
            ranked = rank_by_auc(pa.metrics, top=len(f.gui_cases))
            if not ranked:
                note = "_no moving-object AUC (needs ground-truth motion masks and epipolar weights)_"
        if not ranked and not note:
            note = "_no ground truth to rank by_"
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
        if k < len(self.ranked):
            self.scrub.gui_frame.value = self.ranked[k].frame

    # ---------------------------------------------------------------- per-scene cache

    def _scene(self, name: str) -> _SceneCache:
        if name in self._scene_cache:
            return self._scene_cache[name]
        scene = self.dataset.scene(name)
        n = len(scene)
        sample = np.unique(np.linspace(0, n - 1, min(n, 12)).astype(int))
        depths = []
        if scene.has_depth:
            depths = [scene.read_depth(i) for i in sample if scene.depth_path(i).is_file()]
        else:
            for m in self.models:
                p = m.predictions.get(name)
                if p is not None:
                    depths = [np.asarray(p.depth[i]) for i in sample if p.has_depth[i]]
                    break
        vals = (
            np.concatenate([d[np.isfinite(d) & (d > 1e-3)].ravel() for d in depths])
            if depths
            else np.array([])
        )
        if vals.size:
            lo, hi = np.percentile(vals, [2, 98])
            rng = im.Range(float(max(lo, 1e-2)), float(max(hi, lo * 1.5)), "turbo")
            scale = float(np.median(vals)) * 0.06
        else:
            rng, scale = im.Range(1.0, 80.0, "turbo"), 0.5
        E, _ = essential_for_scene(scene, self.offsets)
        trajs = {}
        gt = scene.poses
        for m in self.models:
            p = m.predictions.get(name)
            if p is None or not np.isfinite(p.T_src_tgt).any():
                continue
            T = chain_trajectory(p.T_src_tgt, self.offsets, anchor=None)
            s = align_scale(T, gt, self.offsets)
            T = scale_trajectory(T, s, self.offsets, None)
            if gt is not None:
                T = gt[0] @ T
            trajs[m.name] = T
        if gt is not None:
            trajs[GT_NAME] = gt
        cache = _SceneCache(rng, E, trajs, max(scale, 0.05))
        self._scene_cache[name] = cache
        return cache

    def _weight_range(self) -> im.Range:
        """One colour range for every model's epipolar weight w = exp(r), on log10(r): the weights
        sit just above 1 almost everywhere, so a linear map would show them all black."""
        vals = []
        for m in self.models:
            for p in m.predictions.values():
                if p.epi_log_weight is not None:
                    idx = np.unique(np.linspace(0, len(p.epi_log_weight) - 1, 8).astype(int))
                    r = _log10(np.asarray(p.epi_log_weight[idx], np.float32))
                    vals.append(r[np.isfinite(r)])
        v = np.concatenate(vals) if vals else np.array([])
        lo, hi = (float(x) for x in np.percentile(v, [5, 99.5])) if v.size else (-4.0, -1.0)
        return im.Range(lo, max(hi, lo + 0.5), "inferno")

    def _apply_trajectories(self) -> None:
        name = self.state.view.scene
        sc = self._scene(name)
        shown = bool(self.view.gui_trajectories.value)
        with self._render_lock, self.server.atomic():
            for key in [m.name for m in self.models] + [GT_NAME]:
                T = sc.trajectories.get(key)
                self.scene_view.set_trajectory(
                    key, T if T is not None else np.full((2, 4, 4), np.nan), shown, sc.scale
                )

    # ---------------------------------------------------------------- rendering

    def request_render(self) -> None:
        """Render the newest state; returns at once if another thread is rendering (that one
        picks up this request)."""
        with self._pending_lock:
            self._pending = True
            if self._rendering or self._hold:
                return
            self._rendering = True
        try:
            while True:
                with self._pending_lock:
                    if not self._pending or self._hold:
                        self._rendering = False
                        return
                    self._pending = False
                self.render(self.state.view)
        except BaseException:
            with self._pending_lock:
                self._rendering = False
            raise

    def render(self, view: ViewState, force: bool = False) -> None:
        """Update every image and scene node for `view` (under the render lock, in one atomic
        scene update)."""
        with self._render_lock:
            version = self.state.version
            if not force and version == self._rendered_version:
                return
            t0 = time.perf_counter()
            frame = _FrameRenderer(self, view).run()
            self._rendered_version = version
            self.last_frame_info = frame
            self.last_render_s = time.perf_counter() - t0

    def read_image(self, scene: SceneData, i: int) -> np.ndarray:
        """A frame (H, W, 3) uint8, from a small cache (playing reads each frame three times:
        as a later target's source, as the target, as an earlier target's source). Read-only."""
        key = (scene.name, i)
        with self._image_lock:
            img = self._images.get(key)
        if img is None:
            img = scene.read_image(i)
            img.setflags(write=False)
            with self._image_lock:
                self._images[key] = img
                while len(self._images) > 24:
                    self._images.pop(next(iter(self._images)))
        return img

    def thumbnail(self, scene: SceneData, i: int) -> np.ndarray:
        """The frame at most 208 pixels wide, for the frustums (a quarter of the JPEG work)."""
        import cv2

        img = self.read_image(scene, i)
        f = 208 / img.shape[1]
        if f >= 1:
            return img
        return cv2.resize(img, (208, max(1, int(round(img.shape[0] * f)))), interpolation=cv2.INTER_AREA)

    def _queue_cloud_metrics(
        self,
        scene: str,
        frame: int,
        name: str,
        pred_depth: np.ndarray,
        gt_depth: np.ndarray,
        K: np.ndarray,
        max_depth: float,
    ) -> None:
        """Chamfer and ICP RMSE of one model's cloud against the ground truth's (camera frame),
        computed in the worker while the frame is shown; the table updates when it is done."""
        key = (scene, frame, name)
        if key in self._cloud_metrics:
            return
        self._cloud_metrics[key] = {}

        def shown() -> bool:
            view = self.state.view
            return not self._stop.is_set() and (view.scene, view.frame) == (scene, frame)

        def job():
            # only for a frame the user stays on: while playing or scrubbing, frames that flash
            # by are skipped (and computed if shown again), so the metrics do not slow the switch
            if not shown() or self._stop.wait(METRICS_SETTLE_S) or not shown():
                self._cloud_metrics.pop(key, None)
                return
            try:
                pred, _ = cloud_points(pred_depth, K, np.eye(4), max_depth=max_depth)
                gt, _ = cloud_points(gt_depth, K, np.eye(4), max_depth=max_depth)
                self._cloud_metrics[key] = cloud_metrics(pred, gt)
            except Exception as e:  # a failing metric must not break the app
                self.log(f"warning: point-cloud metrics of {name} at frame {frame} failed: {e}")
                return
            view = self.state.view
            if view.scene == scene and view.frame == frame and not self._stop.is_set():
                with self._render_lock:
                    self.images.gui_metrics.content = self._metrics_text(view)

        self._metrics_pool.submit(job)

    def _metrics_text(self, view: ViewState) -> str:
        rows = []
        for m in self.models:
            p = m.predictions.get(view.scene)
            if p is None:
                continue
            row = {k: float(v[view.frame]) for k, v in p.metrics.items()}
            row.update(self._cloud_metrics.get((view.scene, view.frame, m.name), {}))
            rows.append((m.name, row))
        return metrics_markdown(view.frame, rows)


class _FrameRenderer:
    """One render of one view: builds the montage, clouds, frustums and the epipolar readout."""

    def __init__(self, app: WorkbenchApp, view: ViewState):
        self.app, self.view = app, view
        self.scene: SceneData = app.dataset.scene(view.scene)
        self.sc = app._scene(view.scene)
        self.i = view.frame

    def run(self) -> dict:
        app, scene, i, view, sc = self.app, self.scene, self.i, self.view, self.sc
        rgb = app.read_image(scene, i)
        H, W = rgb.shape[:2]
        gt = scene.read_depth(i) if scene.depth_path(i).is_file() else None
        motion = scene.read_motion(i) if scene.motion_path(i).is_file() else None
        T_gt = scene.poses[i] if scene.poses is not None else None
        f = (
            TILE_MAX_WIDTH / W
            if W > TILE_MAX_WIDTH
            else max(1, TILE_MIN_WIDTH // W + (TILE_MIN_WIDTH % W > 0))
        )
        th, tw = int(round(H * f)), int(round(W * f))  # small images are enlarged so labels fit
        tile = lambda img, text: im.label_tile(img, text, th, tw)  # noqa: E731
        dr = sc.depth_range

        # ---- images
        rows = [
            [
                tile(rgb, f"target  {scene.name} #{i}"),
                tile(im.colorize_depth(gt, dr), f"GT depth ({dr.lo:.1f}-{dr.hi:.0f} m)")
                if gt is not None
                else tile(im.blank_tile(th, tw, "no ground-truth depth"), "GT depth"),
                tile(im.colorize_ids(motion), "GT motion mask")
                if motion is not None
                else tile(im.blank_tile(th, tw, "no motion mask"), "GT motion"),
            ]
        ]
        clouds: dict[str, CloudSpec | None] = {}
        residuals: dict[str, np.ndarray] = {}
        epi_rows = []
        pick = None
        info = {"models": {}, "frame": i, "scene": view.scene}
        for m in app.models:
            p = m.predictions.get(view.scene)
            if p is None or not p.has_depth[i]:
                rows.append([tile(im.blank_tile(th, tw, "no prediction"), f"{m.name} depth")])
                clouds[m.name] = None
                continue
            d = np.asarray(p.depth[i], np.float32)
            s = float(p.metrics["scale"][i]) if np.isfinite(p.metrics["scale"][i]) else 1.0
            ds = d * s
            row = [tile(im.colorize_depth(ds, dr), f"{m.name} depth (x{s:.2f})")]
            if gt is not None:
                with np.errstate(divide="ignore", invalid="ignore"):
                    err = np.where(gt > 1e-3, np.abs(ds - gt) / gt, np.nan)
                row.append(
                    tile(im.colorize(err, ERROR_RANGE), f"{m.name} abs rel error (0-{ERROR_RANGE.hi:g})")
                )
            else:
                err = None
            if p.epi_log_weight is not None:
                residuals[m.name] = np.asarray(p.epi_log_weight[i], np.float32).ravel()
                wr = app.weight_range
                row.append(
                    tile(
                        im.colorize(_log10(np.asarray(p.epi_log_weight[i], np.float32)), wr),
                        f"{m.name} epipolar weight exp(r), r=1e{wr.lo:.1f}..1e{wr.hi:.1f}",
                    )
                )
            if p.explainability is not None:
                row.append(
                    tile(
                        im.colorize(np.asarray(p.explainability[i], np.float32), EXP_RANGE),
                        f"{m.name} explainability (0-1)",
                    )
                )
            rows.append(row)
            # ---- cloud (median-scaled; placed with the GT pose, else the model's own trajectory)
            traj = sc.trajectories.get(m.name)
            T_wc = T_gt if T_gt is not None else (traj[i] if traj is not None else np.eye(4))
            if not np.isfinite(T_wc).all():
                T_wc = np.eye(4)
            # where the ground truth says "no surface" (sky) a predicted depth has no meaning: left out
            shown = np.where(gt > 0, ds, np.nan) if gt is not None else ds
            pts, pix = cloud_points(shown, scene.K, T_wc, max_depth=dr.hi * 1.5, stride=_stride(H, W))
            if view.color_mode == "error" and err is not None:
                cols = error_colors(_at(err, pix, W), ERROR_RANGE)
            else:
                cols = _at(rgb, pix, W)
            clouds[m.name] = CloudSpec(pts, cols)
            if pick is None:
                pick = (pts, pix)
            if gt is not None:
                app._queue_cloud_metrics(view.scene, i, m.name, shown, gt, scene.K, dr.hi * 1.5)
            info["models"][m.name] = {"points": len(pts), "scale": s}
        if gt is not None:
            T_wc = T_gt if T_gt is not None else np.eye(4)
            pts, pix = cloud_points(gt, scene.K, T_wc, max_depth=dr.hi * 1.5, stride=_stride(H, W))
            clouds[GT_NAME] = CloudSpec(pts, _at(rgb, pix, W))
            pick = (pts, pix)
        else:
            clouds[GT_NAME] = None
        if pick is not None:
            app._pick = pick

        # ---- epipolar inspection
        epi_text = "_no pixel chosen: move the u / v sliders or click a point in the 3D view_"
        markers: dict[str, np.ndarray | None] = {}
        if view.pixel is not None:
            epi_rows, epi_text, markers = self._epipolar(rgb, gt, T_gt, tile, th, tw)
        rows.extend(epi_rows)
        mont = im.montage(rows)

        # ---- one atomic update of GUI and scene
        with app.server.atomic():
            app.images.gui_image.image = mont
            app.images.gui_metrics.content = app._metrics_text(view)
            if app.images.gui_weight_hist is not None:
                app.images.gui_weight_hist.figure = weight_histogram_figure(residuals)
            app.epi.gui_info.content = epi_text
            for name, spec in clouds.items():
                app.scene_view.set_cloud(name, spec, view.is_visible(name), view.point_size * sc.scale)
            K = scene.K
            app.scene_view.set_frustum(
                "ground_truth/target",
                T_gt,
                K,
                (H, W),
                sc.scale * 0.8,
                im.GT_COLOR,
                image=app.thumbnail(scene, i),
            )
            for j, o in enumerate(app.offsets):
                k = i + o
                ok = T_gt is not None and 0 <= k < len(scene)
                app.scene_view.set_frustum(
                    f"ground_truth/source_{j}",
                    scene.poses[k] if ok else None,
                    K,
                    (H, W),
                    sc.scale * 0.5,
                    (160, 160, 160),
                    image=app.thumbnail(scene, k) if ok else None,
                )
            for m in app.models:
                T = sc.trajectories.get(m.name)
                app.scene_view.set_frustum(
                    m.name,
                    T[i] if T is not None else None,
                    K,
                    (H, W),
                    sc.scale * 0.8,
                    app.scene_view.color_of(m.name),
                )
            for m in app.models:
                app.scene_view.set_marker(m.name, markers.get(m.name), sc.scale)
        info["montage_shape"] = mont.shape
        info["montage"] = mont
        return info

    def _epipolar(self, rgb, gt, T_gt, tile, th, tw):
        """Rows of the montage for the chosen pixel, the markdown readout, and 3D markers."""
        from workbench.app.sources import pixel_epipolar

        app, scene, i, sc = self.app, self.scene, self.i, self.sc
        u, v = self.view.pixel
        H, W = rgb.shape[:2]
        u, v = min(max(u, 0), W - 1), min(max(v, 0), H - 1)
        K = scene.K
        Kinv = np.linalg.inv(K)
        n = len(scene)
        tgt = rgb.copy()
        im.draw_marker(tgt, (u, v), (255, 255, 255), 6)
        tiles = [tile(tgt, f"target pixel ({u}, {v})")]
        lines = [
            f"**Pixel ({u}, {v})**, frame {i}; E from "
            + ("ground-truth poses" if scene.poses is not None else "the five-point cache"),
            "",
            "| model | source | warped (u, v) | epipolar residual | photometric |",
            "|---|---|---|---|---|",
        ]
        markers = {}
        for j, o in enumerate(app.offsets):
            k = i + o
            if not 0 <= k < n:
                tiles.append(tile(im.blank_tile(th, tw, "outside the sequence"), f"source {o:+d}"))
                continue
            src = app.read_image(scene, k).copy()
            E = sc.E[i, j] if sc.E is not None else None
            if E is not None and np.isfinite(E).all():
                F = Kinv.T @ E @ Kinv
                im.draw_line(src, F @ np.array([u, v, 1.0]), (255, 255, 255))
            if gt is not None and T_gt is not None and gt[v, u] > 0:
                X = gt[v, u] * (Kinv @ np.array([u, v, 1.0]))
                T = np.linalg.inv(scene.poses[k]) @ T_gt
                q = K @ (T[:3, :3] @ X + T[:3, 3])
                im.draw_marker(src, (q[0] / q[2], q[1] / q[2]), (255, 255, 255), 5)
            for m in app.models:
                p = m.predictions.get(scene.name)
                if p is None or not p.has_depth[i] or not np.isfinite(p.T_src_tgt[i, j]).all():
                    continue
                d = np.asarray(p.depth[i], np.float32)
                us, vs, res = pixel_epipolar(float(d[v, u]), u, v, p.T_src_tgt[i, j], E, K)
                color = app.scene_view.color_of(m.name)
                im.draw_marker(src, (us, vs), color, 4)
                photo = float("nan")
                if 0 <= us <= W - 1 and 0 <= vs <= H - 1:
                    sv = app.read_image(scene, k)[int(round(vs)), int(round(us))].astype(np.float64)
                    photo = float(np.abs(rgb[v, u].astype(np.float64) - sv).mean() / 127.5)
                lines.append(f"| {m.name} | {o:+d} | ({us:.1f}, {vs:.1f}) | {res:.2e} | {photo:.3f} |")
                if j == 0:
                    s = float(p.metrics["scale"][i]) if np.isfinite(p.metrics["scale"][i]) else 1.0
                    T_wc = T_gt if T_gt is not None else np.eye(4)
                    X = s * d[v, u] * (Kinv @ np.array([u, v, 1.0]))
                    markers[m.name] = T_wc[:3, :3] @ X + T_wc[:3, 3]
            tiles.append(tile(src, f"source {o:+d}: epipolar line, warps (GT white)"))
        return [tiles], "\n".join(lines), markers


def _at(img: np.ndarray, pix: np.ndarray, W: int) -> np.ndarray:
    """img (H, W, ...) at pixels pix (M, 2) [u, v] -> (M, ...), by flat index (one gather)."""
    flat = img.reshape((-1,) + img.shape[2:])
    return flat[pix[:, 1] * W + pix[:, 0]]


def _log10(r: np.ndarray) -> np.ndarray:
    """log10 of epipolar residuals r >= 0 (floored at 1e-7; NaN stays NaN)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log10(np.maximum(r, 1e-7))


def _stride(H: int, W: int) -> int:
    from workbench.app.scene import MAX_POINTS

    s = 1
    while (H // s) * (W // s) > MAX_POINTS:
        s += 1
    return s


def serve(app: WorkbenchApp, ready: Callable[[str], None] | None = None) -> None:
    """Run until Ctrl-C (or SIGTERM), then stop the server cleanly."""
    import signal

    stop = threading.Event()
    old = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        if ready:
            ready(app.url)
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        app.stop()
