"""Recordings in the app: open a training or evaluation .rrd (``workbench.recording.reader``),
check that it belongs to the app's dataset, and scrub its steps: the images and maps logged at a
step, its point clouds in the 3D view, and the loss curves as a plot with the step marked.
"""

from __future__ import annotations

import dataclasses
import json
import re
import threading
from pathlib import Path

import numpy as np

from workbench.app import images as im
from workbench.app.dataset_root import Dataset
from workbench.errors import WorkbenchError

__all__ = ["RecordingData", "load_recording", "check_recording_dataset", "RecordingView"]

_IMAGE_ARCHS = ("EncodedImage", "Image", "DepthImage", "EncodedDepthImage", "SegmentationImage")
MAX_IMAGES = 15


@dataclasses.dataclass
class RecordingData:
    """One opened recording: its timeline ('step' for training, 'frame' for evaluation), the steps
    that hold images, and the entities by kind."""

    path: Path
    rec: object
    timeline: str
    steps: np.ndarray
    images: list[str]
    scalars: list[str]
    points: list[str]
    run_info: dict | None
    note: str = ""

    @property
    def name(self) -> str:
        return self.path.name


def _run_info(rec) -> dict | None:
    from workbench.recording import paths

    if paths.RUN_INFO not in rec.entities():
        return None
    try:
        text = rec.static(paths.RUN_INFO)
    except KeyError:
        return None
    m = re.search(r"```json\s*(.*?)```", text, re.S)
    try:
        info = json.loads(m.group(1) if m else text)
    except (json.JSONDecodeError, TypeError):
        return None
    return info if isinstance(info, dict) else None


def check_recording_dataset(
    path: Path, run_info: dict | None, frame_names: list[str], dataset: Dataset
) -> str:
    """Raise WorkbenchError if the recording names scenes the dataset does not have; return a
    note on how it was checked."""
    names = set(dataset.names)
    scenes = []
    if run_info:
        scenes = list(run_info.get("scene_names") or [])
    if scenes:
        missing = [s for s in scenes if s not in names]
        if missing:
            raise WorkbenchError(
                f"{path}: recorded on scenes {missing[:4]}{'...' if len(missing) > 4 else ''}, "
                f"which {dataset.root} "
                f"does not have; it belongs to another dataset"
            )
        return f"recorded on {len(scenes)} scene(s) of this dataset"
    # sequence-folder evaluations name frames "scene stem"; other layouts (KITTI raw paths) are
    # not compared with the scene names
    recorded = {n.split()[0] for n in frame_names if len(n.split()) == 2}
    if recorded:
        missing = sorted(recorded - names)
        if missing:
            raise WorkbenchError(
                f"{path}: evaluates frames of scenes {missing[:4]}, which {dataset.root} does not have; "
                "it belongs to another dataset"
            )
        return f"evaluates {len(recorded)} scene(s) of this dataset"
    return "the recording does not say which scenes it holds; not checked against the dataset"


def load_recording(path: Path, dataset: Dataset) -> RecordingData:
    from workbench.recording import paths
    from workbench.recording.reader import open_recording as _open

    path = Path(path)
    rec = _open(path)
    timelines = rec.timelines()
    timeline = paths.STEP if paths.STEP in timelines else paths.FRAME if paths.FRAME in timelines else None
    if timeline is None:
        raise WorkbenchError(f"{path}: no 'step' or 'frame' timeline; not a training or evaluation recording")
    images, scalars, points = [], [], []
    for e in rec.entities():
        try:
            arch = rec.archetype(e)
        except KeyError:
            continue
        if arch in _IMAGE_ARCHS:
            images.append(e)
        elif arch == "Scalars":
            scalars.append(e)
        elif arch == "Points3D":
            points.append(e)
    frame_names = []
    if paths.EVAL_FRAME_NAME in rec.entities():
        frame_names = [str(v) for v in rec.series(paths.EVAL_FRAME_NAME, timeline).values]
    note = check_recording_dataset(path, _run_info(rec), frame_names, dataset)
    scalars.sort(key=lambda e: (not e.endswith("loss/total"), "loss" not in e, e))  # the total loss first
    # the target's images first (rgb, depth, ground truth), then the maps, then the sources
    images.sort(
        key=lambda e: (
            0
            if "target/image" in e or e.startswith("world/camera")
            else 1
            if "target" in e
            else 2
            if e.startswith("maps/")
            else 3,
            e,
        )
    )
    image_steps = [rec.steps(timeline, e) for e in images[:4]]
    steps = np.unique(np.concatenate(image_steps)) if image_steps else rec.steps(timeline)
    if len(steps) == 0:
        raise WorkbenchError(f"{path}: holds no steps")
    if getattr(rec, "truncated", False):
        note += "; the file is truncated (read up to its last complete message)"
    return RecordingData(
        path, rec, timeline, steps, images[:MAX_IMAGES], scalars, points, _run_info(rec), note
    )


def _as_rgb(value: np.ndarray, arch: str) -> np.ndarray:
    v = np.asarray(value)
    if arch == "SegmentationImage":
        return im.colorize_ids(v)
    if v.dtype != np.uint8:  # depth in metres
        d = v.astype(np.float32)
        ok = d[np.isfinite(d) & (d > 0)]
        lo, hi = np.percentile(ok, [2, 98]) if ok.size else (1.0, 80.0)
        return im.colorize_depth(d, im.Range(float(max(lo, 1e-3)), float(max(hi, lo * 1.5 + 1e-3)), "turbo"))
    if v.ndim == 2:
        return np.repeat(v[..., None], 3, -1)
    return v[..., :3]


class RecordingView:
    """The 'Recording' tab of the image panel and the /recording scene nodes."""

    def __init__(self, server, recordings: list[RecordingData], panel):
        """server: the app's ``viser.ViserServer``; panel: the image panel's tab group."""
        self.server = server
        self.recordings = {r.name: r for r in recordings}
        self.lock = threading.Lock()
        s = server
        names = tuple(self.recordings)
        with panel.add_tab("Recording", "chart-line"):
            self.gui_file = s.gui.add_dropdown("Recording", names, initial_value=names[0])
            first = recordings[0]
            self.gui_step = s.gui.add_slider(
                "Step", min=0, max=max(len(first.steps) - 1, 0), step=1, initial_value=0
            )
            self.gui_info = s.gui.add_markdown("")
            self.gui_image = s.gui.add_image(np.zeros((8, 8, 3), np.uint8), format="jpeg", jpeg_quality=85)
            import plotly.graph_objects as go

            self.gui_plot = s.gui.add_plotly(go.Figure(), aspect=1.8)
        self.clouds: dict[str, object] = {}
        self.gui_file.on_update(lambda _: self._file_changed())
        self.gui_step.on_update(lambda _: self.render())
        self._file_changed()

    @property
    def current(self) -> RecordingData:
        return self.recordings[self.gui_file.value]

    def _file_changed(self) -> None:
        r = self.current
        self.gui_step.max = max(len(r.steps) - 1, 0)
        self.gui_step.value = 0
        self._plot(r)
        self.render()

    def _plot(self, r: RecordingData) -> None:
        import plotly.graph_objects as go

        fig = go.Figure()
        curves = [e for e in r.scalars if "loss" in e] or r.scalars[:6]
        for e in curves:
            steps, vals = r.rec.scalars(e, r.timeline)
            fig.add_trace(go.Scatter(x=steps, y=vals, mode="lines", name=e.split("/", 1)[-1]))
        fig.update_layout(
            height=260,
            margin=dict(l=40, r=10, t=30, b=30),
            template="plotly_dark",
            title="loss curves",
            legend=dict(orientation="h", y=-0.25),
            xaxis_title=r.timeline,
        )
        self.fig = fig
        self.gui_plot.figure = fig

    def render(self) -> None:
        """Show the images, point clouds and scalars of the chosen step (the plot marks it)."""
        with self.lock:
            r = self.current
            k = int(self.gui_step.value)
            step = int(r.steps[min(k, len(r.steps) - 1)])
            tiles = []
            for e in r.images:
                try:
                    value = r.rec.at(e, step, r.timeline)
                except KeyError:
                    continue
                rgb = _as_rgb(value, r.rec.archetype(e))
                h, w = rgb.shape[:2]
                f = 200 / w
                tiles.append(im.label_tile(rgb, e, max(int(h * f), 1), 200, strip=16))
            rows = [tiles[i : i + 3] for i in range(0, len(tiles), 3)] or [
                [im.blank_tile(60, 200, "no images here")]
            ]
            mont = im.montage(rows)
            lines = [f"**{r.name}**, {r.timeline} {step} ({k + 1} of {len(r.steps)}); {r.note}", ""]
            for e in r.scalars[:6]:
                steps, vals = r.rec.scalars(e, r.timeline)
                at = vals[steps == step]
                if at.size:
                    lines.append(f"- `{e}`: {at[-1]:.4g}")
            with self.server.atomic():
                self.gui_image.image = mont
                self.gui_info.content = "\n".join(lines)
                for e in r.points:
                    try:
                        pts = np.asarray(r.rec.at(e, step, r.timeline), np.float32)
                        series = r.rec.series(e, r.timeline)
                        idx = int(np.nonzero(series.steps == step)[0][-1])
                        cols = series.extra.get("colors", [])
                        col = (
                            np.asarray(cols[idx])[:, :3]
                            if idx < len(cols) and len(cols[idx]) == len(pts)
                            else (200, 200, 200)
                        )
                    except (KeyError, IndexError):
                        pts, col = np.zeros((1, 3), np.float32), (0, 0, 0)
                    name = "/recording/" + re.sub(r"[^A-Za-z0-9_/]", "_", e)
                    h = self.clouds.get(e)
                    if h is None:
                        self.clouds[e] = self.server.scene.add_point_cloud(
                            name, pts, col, point_size=0.03, precision="float32", point_shape="rounded"
                        )
                    else:
                        h.points = pts
                        h.colors = (
                            col
                            if isinstance(col, np.ndarray)
                            else np.tile(np.array(col, np.uint8), (len(pts), 1))
                        )
            self.shown_step = step
            self.montage = mont
