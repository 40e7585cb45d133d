"""GUI panel builders: each function adds one group of controls and returns its handles.

The builders only create handles; the app (``workbench.app.server``) attaches the callbacks,
which record the change in the :class:`~workbench.app.state.AppState` and ask for a render.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from workbench.app.failure import RANKINGS

__all__ = [
    "N_FAILURE_BUTTONS",
    "ScrubPanel",
    "ViewPanel",
    "EpipolarPanel",
    "FailurePanel",
    "ImagePanel",
    "build_scrub_panel",
    "build_view_panel",
    "build_epipolar_panel",
    "build_failure_panel",
    "build_image_panel",
    "metrics_markdown",
]

N_FAILURE_BUTTONS = 8


@dataclasses.dataclass
class ScrubPanel:
    gui_scene: object
    gui_frame: object
    gui_prev: object
    gui_play: object
    gui_next: object
    gui_fps: object


@dataclasses.dataclass
class ViewPanel:
    gui_visible: dict[str, object]
    gui_color: object
    gui_point_size: object
    gui_trajectories: object
    gui_camera: object


@dataclasses.dataclass
class EpipolarPanel:
    gui_u: object
    gui_v: object
    gui_clear: object
    gui_info: object


@dataclasses.dataclass
class FailurePanel:
    gui_ranking: object
    gui_model: object
    gui_other: object
    gui_cases: list[object]
    gui_note: object


@dataclasses.dataclass
class ImagePanel:
    gui_image: object
    gui_metrics: object
    gui_notices: object
    gui_weight_hist: object = None


def build_scrub_panel(server, scenes: Sequence[str], n_frames: int) -> ScrubPanel:
    with server.gui.add_folder("Sequence"):
        gui_scene = server.gui.add_dropdown("Sequence", tuple(scenes), initial_value=scenes[0])
        gui_frame = server.gui.add_slider("Frame", min=0, max=max(n_frames - 1, 0), step=1, initial_value=0)
        gui_prev = server.gui.add_button("Previous", icon="player-track-prev")
        gui_play = server.gui.add_button("Play", icon="player-play")
        gui_next = server.gui.add_button("Next", icon="player-track-next")
        gui_fps = server.gui.add_slider("Speed (frames/s)", min=1, max=30, step=1, initial_value=5)
    return ScrubPanel(gui_scene, gui_frame, gui_prev, gui_play, gui_next, gui_fps)


def build_view_panel(server, cloud_names: Sequence[str]) -> ViewPanel:
    with server.gui.add_folder("3D view"):
        vis = {name: server.gui.add_checkbox(f"Cloud: {name}", initial_value=True) for name in cloud_names}
        gui_color = server.gui.add_dropdown(
            "Colour clouds by", ("image", "error", "cloud"), initial_value="image"
        )  # cloud: each its model's colour, the ground truth white (tells overlapping clouds apart)
        gui_point_size = server.gui.add_slider("Point size", min=0.01, max=0.3, step=0.01, initial_value=0.08)
        gui_traj = server.gui.add_checkbox("Trajectories", initial_value=True)
        gui_camera = server.gui.add_button("View from behind the target camera", icon="camera")
    return ViewPanel(vis, gui_color, gui_point_size, gui_traj, gui_camera)


def build_epipolar_panel(server, size: tuple[int, int]) -> EpipolarPanel:
    H, W = size
    with server.gui.add_folder("Epipolar inspection"):
        server.gui.add_markdown("Pick a target pixel here, or click a point of the clouds in the 3D view.")
        gui_u = server.gui.add_slider("Pixel u", min=0, max=W - 1, step=1, initial_value=W // 2)
        gui_v = server.gui.add_slider("Pixel v", min=0, max=H - 1, step=1, initial_value=H // 2)
        gui_clear = server.gui.add_button("Clear pixel")
        gui_info = server.gui.add_markdown("_no pixel chosen_")
    return EpipolarPanel(gui_u, gui_v, gui_clear, gui_info)


def build_failure_panel(server, models: Sequence[str]) -> FailurePanel:
    with server.gui.add_folder("Failure cases"):
        gui_ranking = server.gui.add_dropdown("Rank frames by", RANKINGS, initial_value=RANKINGS[0])
        opts = tuple(models) if models else ("(no model)",)
        gui_model = server.gui.add_dropdown("Model", opts, initial_value=opts[0])
        # "where this model loses most to SfMLearner": compare against a baseline by default
        base = [m for m in opts[1:] if "sfmlearner" in m.lower()]
        other = base[0] if base else opts[-1]
        gui_other = server.gui.add_dropdown("Against", opts, initial_value=other)
        gui_note = server.gui.add_markdown("")
        cases = [server.gui.add_button(f"case {k + 1}", visible=False) for k in range(N_FAILURE_BUTTONS)]
    return FailurePanel(gui_ranking, gui_model, gui_other, cases, gui_note)


def build_image_panel(server, placeholder: np.ndarray):
    """The images and per-frame metrics, in their own panel docked beside the 3D view."""
    panel = server.gui.add_panel()
    with panel.add_tab("Images", "photo"):
        gui_notices = server.gui.add_markdown("", visible=False)
        gui_image = server.gui.add_image(placeholder, format="jpeg", jpeg_quality=85)
        gui_metrics = server.gui.add_markdown("")
        gui_weight_hist = server.gui.add_plotly(weight_histogram_figure({}), aspect=0.45)
    return panel, ImagePanel(gui_image, gui_metrics, gui_notices, gui_weight_hist)


HIST_BINS = np.linspace(-7.0, 1.0, 33)  # log10 of the epipolar residual r (weight exp(r))


def weight_histogram_figure(residuals: dict[str, np.ndarray]):
    """Plotly bars of each model's log10 epipolar residual on one frame (valid pixels), with the
    weight exp(r) it implies: median and 99th percentile in the legend. residuals: name -> r (n,)."""
    import plotly.graph_objects as go

    fig = go.Figure()
    centres = 0.5 * (HIST_BINS[1:] + HIST_BINS[:-1])
    for name, r in residuals.items():
        r = r[np.isfinite(r) & (r >= 0)]
        if r.size == 0:
            continue
        counts, _ = np.histogram(np.log10(np.maximum(r, 10 ** HIST_BINS[0])), bins=HIST_BINS)
        w50, w99 = np.exp(np.percentile(r, [50, 99]))
        fig.add_trace(
            go.Bar(
                x=centres,
                y=counts / r.size,
                name=f"{name}: exp(r) p50 {w50:.4f}, p99 {w99:.4f}",
                opacity=0.6,
            )
        )
    fig.update_layout(
        barmode="overlay",
        margin=dict(l=40, r=10, t=28, b=30),
        title=dict(text="epipolar residual of this frame (weight = exp(r))", font=dict(size=12)),
        xaxis_title="log10 r",
        yaxis_title="fraction of pixels",
        legend=dict(font=dict(size=10), x=0.01, y=0.99, bgcolor="rgba(255,255,255,0.6)"),
    )
    return fig


def _fmt(x: float, spec: str = ".3f") -> str:
    return "–" if x is None or not np.isfinite(x) else format(x, spec)


def metrics_markdown(
    frame: int, rows: Sequence[tuple[str, dict[str, float]]], auc_note: str | None = None
) -> str:
    """A markdown table of one frame's metrics, one row per model. auc_note: why there is no
    moving-object AUC (e.g. "no motion masks in this dataset"): then the table has no AUC
    column and the note stands under it instead of a '–' that reads like a missing value."""
    with_auc = auc_note is None
    auc_head = " moving AUC |" if with_auc else ""
    head = f"| model | abs rel | RMSE | δ<1.25 |{auc_head} chamfer | ICP RMSE |"
    lines = [
        f"**Frame {frame}**: depth median-scaled to ground truth; clouds compared in metres.",
        "",
        head,
        "|" + "---|" * (head.count("|") - 1),
    ]
    for name, m in rows:
        auc = f" {_fmt(m.get('auc'))} |" if with_auc else ""
        lines.append(
            f"| {name} | {_fmt(m.get('abs_rel'))} | {_fmt(m.get('rmse'), '.2f')} | {_fmt(m.get('a1'))} |"
            f"{auc} {_fmt(m.get('chamfer'), '.3f')} | {_fmt(m.get('icp_rmse'), '.3f')} |"
        )
    if not with_auc:
        lines += ["", f"moving-object AUC: _{auc_note}_"]
    return "\n".join(lines)
