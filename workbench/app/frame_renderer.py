"""One render of one view: the image montage, the point clouds, the frustums and the epipolar
readout of the chosen pixel, all set in one ``server.atomic()`` update.

Every per-pixel value shown comes from the model's stored maps (``workbench.app.scene_maps``, made by
``workbench.diagnostics``): the render reads them, it recomputes no warp or residual. Tiles say
what each map is: the weight a model's variant *applies* (only variants that weight by the
epipolar residual have one), and the weight ``ours`` would give that model's warp, the
"residual it would see" (every model with poses), with the source of E.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from workbench.app import images as im
from workbench.app.cloud_metrics import CloudMetrics
from workbench.app.dataset_root import Dataset
from workbench.app.failure import DEPTH_CAP, NO_MOTION_MASKS
from workbench.app.frames import FrameCache
from workbench.app.gt_depth import NO_SCAN, frame_depth, spread_readings
from workbench.app.inputs import AppModel
from workbench.app.panels import EpipolarPanel, ImagePanel, metrics_markdown, weight_histogram_figure
from workbench.app.scene import GT_NAME, MAX_POINTS, CloudSpec, SceneView, cloud_points, error_colors
from workbench.app.scene_cache import SceneCaches, log10_weight
from workbench.app.state import ViewState
from workbench.data.folders import SceneData
from workbench.diagnostics.evidence import motion_or_none
from workbench.geometry_np import fundamental_from_essential, relative_pose, to_normalized, transform_points

__all__ = ["RenderView", "FrameRenderer", "metrics_text", "ERROR_RANGE", "EXP_RANGE", "FLOW_RANGE"]

TILE_MAX_WIDTH = 320  # the panel shows about 220 px a tile: larger tiles only cost JPEG time
TILE_MIN_WIDTH = 300
TILES_PER_ROW = 3  # the image panel is 680 px wide: three tiles of ~220 px keep labels readable
ERROR_RANGE = im.Range(0.0, 0.5, "magma")
EXP_RANGE = im.Range(0.0, 1.0, "viridis")
FLOW_RANGE = im.Range(0.0, 3.0, "inferno")  # Sampson px of the flow to the five-point lines


@dataclasses.dataclass(frozen=True)
class RenderView:
    """What a render reads of the running app (``workbench.app.server.WorkbenchApp`` builds it
    once its panels exist), and the one thing it hands back (`set_pick`). A render reads nothing
    else: the view state comes as its own argument.

    dataset: the scenes shown (``scene(name)``, ``has_motion``); models: every model, in the
        order of the panels (``name``, ``scene(name)``, ``metrics_from``); offsets: the source
        offsets of a snippet (e.g. (-1, 1));
    scene_caches: per scene its depth range, scale, trajectories and median scales;
    frames: the decoded frames and their thumbnails; cloud_metrics: the point-cloud metrics
        worker (its results read, new ones queued);
    weight_range: the log10 weight colour range shared by every model's weight tiles;
    scene_view: the 3D scene nodes (clouds, frustums, markers, colours of the models);
    images: the image panel (montage, metrics, weight histogram); epipolar: the epipolar panel
        (its readout);
    atomic: ``server.atomic``, the context in which one render sets every handle and node;
    set_pick: takes the points a click in the 3D view picks a pixel from: ((M, 3) world
        points, (M, 2) int [u, v] pixels) of the frame shown.
    """

    dataset: Dataset
    models: Sequence[AppModel]
    offsets: Sequence[int]
    scene_caches: SceneCaches
    frames: FrameCache
    cloud_metrics: CloudMetrics
    weight_range: im.Range
    scene_view: SceneView
    images: ImagePanel
    epipolar: EpipolarPanel
    atomic: Callable[[], contextlib.AbstractContextManager]
    set_pick: Callable[[tuple[np.ndarray, np.ndarray]], None]


def metrics_text(app: RenderView, view: ViewState) -> str:
    """The metrics table of one frame; app: what the running app shows (:class:`RenderView`)."""
    rows, sources = [], []
    for m in app.models:
        p = m.scene(view.scene)
        if p is None:
            continue
        row = {k: float(v[view.frame]) for k, v in p.metrics.items()}
        row.update(app.cloud_metrics.of(view.scene, view.frame, m.name))
        rows.append((m.name, row))
        sources.append(f"{m.name}: {p.e_source}")
    has_motion = app.dataset.has_motion
    text = metrics_markdown(view.frame, rows, auc_note=None if has_motion else NO_MOTION_MASKS)
    scene = app.dataset.scene(view.scene)
    if scene.has_depth and not scene.has_depth_at(view.frame):
        text += (
            f"\n\nground truth: _{NO_SCAN}_ (the sensor reads every few frames); depth shown at "
            "the median scale of the frames with one"
        )
    wr = app.weight_range
    text += (
        "\n\nTiles: *residual it would see* = the weight exp(r) `ours` would give that model's warp, "
        "r the epipolar residual under the five-point E (every model); *applied weight* = the weight "
        "its own loss applies (epipolar variants only); *applied mask* = its explainability mask. "
        f"Weights coloured by log10 r in [{wr.lo:.1f}, {wr.hi:.1f}]."
    )
    reports = [f"{m.name}: `{m.metrics_from.name}`" for m in app.models if m.metrics_from is not None]
    if reports:
        text += "\n\ndepth metrics and AUC from `sfmwb eval` reports (" + "; ".join(reports) + ")"
    if sources and has_motion:
        text += "\n\nmoving AUC: of the residual each model would see. E from " + "; ".join(sources)
    elif sources:
        text += "\n\nE from " + "; ".join(sources)
    return text


class FrameRenderer:
    """Builds and shows one view (call :meth:`run` under the app's render lock)."""

    def __init__(self, app: RenderView, view: ViewState):
        self.app, self.view = app, view
        self.scene: SceneData = app.dataset.scene(view.scene)
        self.sc = app.scene_caches[view.scene]
        self.i = view.frame

    def run(self) -> dict:
        app, scene, i, view, sc = self.app, self.scene, self.i, self.view, self.sc
        rgb = app.frames.read(scene, i)
        H, W = rgb.shape[:2]
        truth = frame_depth(scene, i)
        gt = truth.depth
        motion = motion_or_none(scene, i)
        T_gt = scene.poses[i] if scene.poses is not None else None
        T_wc = self._camera_pose(T_gt)  # every cloud of this frame: one camera, one pose
        f = (
            TILE_MAX_WIDTH / W
            if W > TILE_MAX_WIDTH
            else max(1, TILE_MIN_WIDTH // W + (TILE_MIN_WIDTH % W > 0))
        )
        th, tw = int(round(H * f)), int(round(W * f))  # small images are enlarged so labels fit
        tile = lambda img, text: im.label_tile(img, text, th, tw)  # noqa: E731
        dr = sc.depth_range
        wr = app.weight_range

        # ---- images
        rows = [
            [
                tile(rgb, f"target  {scene.name} #{i}"),
                tile(*truth.tile_image(dr, th, tw)),
                self._motion_tile(motion, tile)
                if motion is not None
                else tile(im.blank_tile(th, tw, self._no_motion_note()), "GT motion"),
            ]
        ]
        region = truth.prediction_region((H, W))
        # a scan keeps every reading up to the depth protocol's cap (its far points are real)
        cap = max(dr.hi * 1.5, DEPTH_CAP) if truth.sparse else dr.hi * 1.5
        clouds: dict[str, CloudSpec | None] = {}
        residuals: dict[str, np.ndarray] = {}
        pick = None
        info = {
            "models": {},
            "frame": i,
            "scene": view.scene,
            "ground_truth": {"note": truth.note, "sparse": truth.sparse, "points": truth.n_points},
            "motion_note": "" if motion is not None else self._no_motion_note(),
            "T_world_cam": T_wc,
        }
        for m in app.models:
            p = m.scene(view.scene)
            if p is None or not p.has_depth[i]:
                rows.append([tile(im.blank_tile(th, tw, "no prediction"), f"{m.name} depth")])
                clouds[m.name] = None
                continue
            d = np.asarray(p.depth[i], np.float32)
            s, own = sc.depth_scale(m.name, p.metrics["scale"], i)
            ds = d * s
            how = f"x{s:.2f}" if own else f"x{s:.2f}, scene median"
            row = [tile(im.colorize_depth(ds, dr), f"{m.name} depth ({how})")]
            err_label = f"{m.name} abs rel error (0-{ERROR_RANGE.hi:g})"
            if gt is not None:
                err = abs_rel_map(ds, gt)
                shown_err = abs_rel_map(ds, spread_readings(gt)) if truth.sparse else err
                row.append(tile(im.colorize_range(shown_err, ERROR_RANGE), err_label))
            else:
                err = None
                if truth.note == NO_SCAN:  # the layout stays from frame to frame
                    row.append(tile(im.blank_tile(th, tw, NO_SCAN), err_label))
            mp = p.maps
            tiles_info = {}
            if mp is not None:
                r = np.asarray(mp.residual[i], np.float32)
                if np.isfinite(r).any():
                    residuals[m.name] = r.ravel()
                # the same column for every model: what it would see, then what it applies
                seen = np.asarray(mp.ours_log_weight[i], np.float32)
                if np.isfinite(seen).any():
                    row.append(
                        tile(im.colorize_range(log10_weight(seen), wr), f"{m.name}: residual it would see")
                    )
                    tiles_info["would_see"] = seen
                else:  # the five-point step found no usable E for this frame (or it is no target)
                    row.append(tile(im.blank_tile(th, tw, "no five-point E here"), f"{m.name}: residual"))
                if mp.applied_log_weight is not None:
                    row.append(
                        tile(
                            im.colorize_range(log10_weight(mp.applied_log_weight[i]), wr),
                            f"{m.name}: applied weight",
                        )
                    )
                    tiles_info["applied"] = np.asarray(mp.applied_log_weight[i], np.float32)
                if mp.explainability is not None:
                    row.append(
                        tile(
                            im.colorize_range(np.asarray(mp.explainability[i], np.float32), EXP_RANGE),
                            f"{m.name}: applied mask (0-1)",
                        )
                    )
                row.extend(self._evidence_tiles(m.name, mp, tile, th, tw, tiles_info))
            rows.append(row)
            # ---- cloud (median-scaled; placed with the frame's camera pose): where dense ground
            # truth says "no surface" (sky) a predicted depth has no meaning, and above a scan's
            # rows nothing compares it: left out (FrameDepth.prediction_region)
            shown = np.where(region, ds, np.nan)
            pts, pix = cloud_points(shown, scene.K, T_wc, max_depth=cap, stride=_stride(H, W))
            if view.color_mode == "error" and err is not None:
                cols = error_colors(_at(err, pix, W), ERROR_RANGE)
            elif view.color_mode == "cloud":
                cols = _one_colour(app.scene_view.color_of(m.name), len(pts))
            else:
                cols = _at(rgb, pix, W)
            clouds[m.name] = CloudSpec(pts, cols)
            if pick is None:
                pick = (pts, pix)
            if gt is not None:
                app.cloud_metrics.queue(view.scene, i, m.name, shown, gt, scene.K, cap)
            info["models"][m.name] = {
                "points": len(pts),
                "scale": s,
                "e_source": p.e_source,
                "maps": tiles_info,
            }
        if gt is not None:
            # a scan's every reading (a regular pixel grid would drop most of them)
            stride = _stride_of_readings(truth.n_points) if truth.sparse else _stride(H, W)
            pts, pix = cloud_points(gt, scene.K, T_wc, max_depth=cap, stride=stride)
            cols = _one_colour(im.GT_COLOR, len(pts)) if view.color_mode == "cloud" else _at(rgb, pix, W)
            clouds[GT_NAME] = CloudSpec(pts, cols)
            pick = (pts, pix)
        else:
            clouds[GT_NAME] = None
        if pick is not None:
            app.set_pick(pick)

        # ---- epipolar inspection
        epi_text = "_no pixel chosen: move the u / v sliders or click a point in the 3D view_"
        markers: dict[str, np.ndarray | None] = {}
        if view.pixel is not None:
            epi_rows, epi_text, markers = self._epipolar(rgb, gt, T_gt, tile, th, tw)
            rows.extend(epi_rows)
        mont = im.montage(wrap_rows(rows, TILES_PER_ROW))

        # ---- one atomic update of GUI and scene
        with app.atomic():
            app.images.gui_image.image = mont
            app.images.gui_metrics.content = metrics_text(app, view)
            if app.images.gui_weight_hist is not None:
                app.images.gui_weight_hist.figure = weight_histogram_figure(residuals)
            app.epipolar.gui_info.content = epi_text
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
                image=app.frames.thumbnail(scene, i),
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
                    image=app.frames.thumbnail(scene, k) if ok else None,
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

    def _evidence_tiles(self, name: str, mp, tile, th: int, tw: int, info: dict) -> list[np.ndarray]:
        """Tiles of the moving-object evidence beside the weight maps, where the maps hold them (a
        blank tile on frames without a value, so the layout stays): the flow-epipolar residual (px)
        and the auto-mask (white: masked out, the unwarped source does at least as well as the warp)."""
        out = []
        if mp.flow_residual is not None:
            flow = np.asarray(mp.flow_residual[self.i], np.float32)
            label = f"{name}: flow residual (0-{FLOW_RANGE.hi:g} px)"
            if np.isfinite(flow).any():
                out.append(tile(im.colorize_range(flow, FLOW_RANGE), label))
                info["flow_residual"] = flow
            else:
                out.append(tile(im.blank_tile(th, tw, "no flow residual here"), label))
        if mp.auto_mask is not None:
            margin = np.asarray(mp.auto_mask[self.i], np.float32)
            label = f"{name}: auto-mask (white: masked)"
            if np.isfinite(margin).any():
                mask = np.where(np.isfinite(margin), (margin >= 0) * 235 + 20, 40).astype(np.uint8)
                out.append(tile(np.repeat(mask[..., None], 3, -1), label))
                info["auto_mask"] = margin
            else:
                out.append(tile(im.blank_tile(th, tw, "no auto-mask here"), label))
        return out

    def _camera_pose(self, T_gt: np.ndarray | None) -> np.ndarray:
        """T_world_cam (4, 4) of the shown frame: the ground truth's, else the first model's
        trajectory (a real drive without poses), else the identity."""
        candidates = [T_gt] + [self.sc.trajectories.get(m.name) for m in self.app.models]
        for k, T in enumerate(candidates):
            T = T if k == 0 or T is None else T[self.i]
            if T is not None and np.isfinite(T).all():
                return T
        return np.eye(4)

    def _no_motion_note(self) -> str:
        if not self.app.dataset.has_motion:
            return NO_MOTION_MASKS
        return "no motion mask for this frame"

    def _motion_tile(self, motion: np.ndarray, tile) -> np.ndarray:
        """The GT motion tile: the motion class of each mover (across / along / with-camera, by
        ``workbench.diagnostics.snippet_motion_classes``, with a legend) where the scene has
        ``epipolar/``, else one colour per object id."""
        from workbench.app.scene_maps import motion_classes_of

        # None also for a damaged epipolar file: the ids still show
        classes = motion_classes_of(self.scene, self.i, [self.i + o for o in self.app.offsets], motion)
        if classes is None:
            return tile(im.colorize_ids(motion), "GT motion mask")
        out = tile(im.colorize_classes(classes), "GT motion classes")
        im.draw_legend(out, im.MOTION_CLASS_COLORS)
        return out

    def _epipolar(self, rgb, gt, T_gt, tile, th, tw):
        """Rows of the montage for the chosen pixel, the markdown readout, and 3D markers; the
        warped pixel, residual and photometric error are read from each model's maps."""
        app, scene, i = self.app, self.scene, self.i
        u, v = self.view.pixel
        H, W = rgb.shape[:2]
        u, v = min(max(u, 0), W - 1), min(max(v, 0), H - 1)
        K = scene.K
        ray = to_normalized(np.array([u, v], np.float64), K)  # K^-1 [u, v, 1] (3,)
        n = len(scene)
        tgt = rgb.copy()
        im.draw_marker(tgt, (u, v), (255, 255, 255), 6)
        tiles = [tile(tgt, f"target pixel ({u}, {v})")]
        with_maps = [(m, m.scene(scene.name)) for m in app.models]
        with_maps = [(m, p) for m, p in with_maps if p is not None and p.maps is not None and p.has_depth[i]]
        sources = sorted({p.e_source for _, p in with_maps}) or ["none"]
        lines = [
            f"**Pixel ({u}, {v})**, frame {i}; E from {', '.join(sources)}",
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
            src = app.frames.read(scene, k).copy()
            E = next((p.maps.E[i, j] for _, p in with_maps if np.isfinite(p.maps.E[i, j]).all()), None)
            if E is not None:
                F = fundamental_from_essential(E, K)
                im.draw_line(src, F @ np.array([u, v, 1.0]), (255, 255, 255))
            if gt is not None and T_gt is not None and gt[v, u] > 0:
                # where the ground truth puts the pixel (GT depth, GT pose), for reference
                T_src_tgt = relative_pose(T_gt, scene.poses[k])
                q = K @ transform_points(T_src_tgt, gt[v, u] * ray)
                im.draw_marker(src, (q[0] / q[2], q[1] / q[2]), (255, 255, 255), 5)
            for m, p in with_maps:
                us, vs = (float(x) for x in p.maps.src_pixels[i, j, :, v, u])
                if not (np.isfinite(us) and np.isfinite(vs)):
                    lines.append(f"| {m.name} | {o:+d} | outside the source | | |")
                    continue
                res = float(p.maps.residual[i, j, v, u])
                photo = float(p.maps.photometric[i, j, v, u])
                im.draw_marker(src, (us, vs), app.scene_view.color_of(m.name), 4)
                lines.append(f"| {m.name} | {o:+d} | ({us:.1f}, {vs:.1f}) | {res:.2e} | {photo:.3f} |")
                if j == 0:
                    s, _ = self.sc.depth_scale(m.name, p.metrics["scale"], i)
                    markers[m.name] = transform_points(
                        self._camera_pose(T_gt), s * float(p.depth[i][v, u]) * ray
                    )
            tiles.append(tile(src, f"source {o:+d}: epipolar line, warps (GT white)"))
        return [tiles], "\n".join(lines), markers


def _at(img: np.ndarray, pix: np.ndarray, W: int) -> np.ndarray:
    """img (H, W, ...) at pixels pix (M, 2) [u, v] -> (M, ...), by flat index (one gather)."""
    flat = img.reshape((-1,) + img.shape[2:])
    return flat[pix[:, 1] * W + pix[:, 0]]


def _one_colour(rgb: tuple[int, int, int], n: int) -> np.ndarray:
    """(n, 3) uint8 of one colour."""
    return np.tile(np.asarray(rgb, np.uint8), (n, 1))


def wrap_rows(rows: list[list[np.ndarray]], per_row: int) -> list[list[np.ndarray]]:
    """Rows of tiles with at most `per_row` tiles each: a longer row (a model's depth, error,
    weight and evidence tiles) continues on the next line."""
    return [r[k : k + per_row] for r in rows for k in range(0, max(len(r), 1), per_row)]


def abs_rel_map(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """|pred - gt| / gt (H, W), NaN where gt has no reading (<= 1e-3 m)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(gt > 1e-3, np.abs(pred - gt) / gt, np.nan)


def _stride_of_readings(n: int) -> int:
    """The pixel stride that keeps a sparse depth of n readings under MAX_POINTS (1 almost
    always: a Velodyne scan has some 20k readings in view)."""
    s = 1
    while n // (s * s) > MAX_POINTS:
        s += 1
    return s


def _stride(H: int, W: int) -> int:
    s = 1
    while (H // s) * (W // s) > MAX_POINTS:
        s += 1
    return s
