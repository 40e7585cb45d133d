"""The evaluation runs behind `sfmwb eval depth` and `sfmwb eval pose`: which frames, where the
predictions come from, and the report (kept out of the command module so it can be called and
tested directly).

Depth items come from a KITTI raw tree and a split list (ground truth from velodyne + calib,
``test_files_eigen.txt`` order) or from sequence folders with ``depth/`` (synthetic, prepared
TUM). Predictions come from a checkpoint (workbench.inference) or an SfMLearner-format ``.npy``
(N, h, w) of depth: its rows follow the split's order, or ``frames.txt`` beside it (``scene
frame_stem`` per row, as `sfmwb predict` writes it) says which frame each row is.

Pose snippets come from sequence folders with ``poses.txt`` or from a KITTI odometry sequence;
poses from a checkpoint, a folder of SfMLearner snippet files, or the five-point algorithm alone.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import WorkbenchError
from workbench.evaluation import depth as D

__all__ = [
    "DepthItem",
    "kitti_raw_items",
    "folder_items",
    "Predictions",
    "load_prediction_array",
    "run_depth",
    "PoseSequence",
    "folder_pose_sequences",
    "odometry_pose_sequence",
    "run_pose",
    "parse_frame_range",
]

_KITTI_SCENE_RE = re.compile(r"^(\d{4}_\d{2}_\d{2}_drive_\d{4}_sync)_(\d{2})(?:_\d+)?$")


# --------------------------------------------------------------------------------------------
# Depth: items
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DepthItem:
    """One evaluated image. key: how frames.txt names it; label: how reports name it."""

    label: str
    key: tuple
    load_gt: Callable[[], np.ndarray]
    load_image: Callable[[], np.ndarray]
    K: np.ndarray  # (3, 3) at the ground truth's size
    load_motion: Callable[[], np.ndarray] | None = None
    scene: Any = None
    index: int = -1


def kitti_raw_items(
    raw: Path, split_file: Path, pixel_offset: int = 1, depth_kind: str = "velodyne_x"
) -> list[DepthItem]:
    """The images of a split list over a KITTI raw tree (ground truth: velodyne, no interpolation;
    depth_kind as workbench.data.kitti.velodyne_depth_map)."""
    from workbench.data import kitti

    raw = Path(raw)
    if not raw.is_dir():
        raise WorkbenchError(f"{raw}: KITTI raw folder missing")
    entries = kitti.read_eigen_files(split_file)
    K_cache: dict[tuple[str, int], np.ndarray] = {}
    items = []
    for e in entries:
        ck = (e.date, e.cam)
        if ck not in K_cache:
            K_cache[ck] = kitti.read_cam_to_cam(raw / e.date / "calib_cam_to_cam.txt", e.cam).K
        drive_path = raw / e.date / e.drive

        def gt(e=e):
            return kitti.raw_depth_map(raw, e.date, e.drive, e.frame, e.cam, pixel_offset, depth_kind)

        def img(e=e, drive_path=drive_path):
            from workbench.data.folders import read_image

            return read_image(kitti.resolve_raw_image(drive_path, e.cam, e.frame))

        items.append(
            DepthItem(
                label=f"{e.date}/{e.drive}/image_{e.cam:02d}/data/{e.frame:010d}",
                key=(e.drive, e.cam, e.frame),
                load_gt=gt,
                load_image=img,
                K=K_cache[ck],
            )
        )
    return items


def _scene_names(root: Path, split: str | None) -> list[str]:
    from workbench.data.folders import read_split

    if split in (None, "auto"):
        for s in ("test", "val"):
            if (root / f"{s}.txt").is_file():
                return read_split(root, s)
        split = "all"
    if split == "all":
        return sorted(p.name for p in root.iterdir() if (p / "cam.txt").is_file())
    return read_split(root, split)


def folder_items(root: Path, split: str | None = None, need: str = "depth") -> list[DepthItem]:
    """Frames with ground-truth depth (need='depth') of the scenes of a sequence-folder dataset
    (split: 'test', 'val', 'train', 'all', or None = test.txt, else val.txt, else all)."""
    from workbench.data.folders import load_scene

    root = Path(root)
    if not root.is_dir():
        raise WorkbenchError(f"{root}: dataset folder missing")
    items = []
    for name in _scene_names(root, split):
        scene = load_scene(root / name)
        for i in range(len(scene)):
            if need == "depth" and not scene.depth_path(i).is_file():
                continue
            motion = (lambda s=scene, i=i: s.read_motion(i)) if scene.motion_path(i).is_file() else None
            items.append(
                DepthItem(
                    label=f"{scene.name} {scene.frame_stem(i)}",
                    key=(scene.name, scene.frame_stem(i)),
                    load_gt=lambda s=scene, i=i: s.read_depth(i),
                    load_image=lambda s=scene, i=i: s.read_image(i),
                    K=scene.K,
                    load_motion=motion,
                    scene=scene,
                    index=i,
                )
            )
    if not items:
        raise WorkbenchError(
            f"{root}: no frames with ground-truth depth (depth/*.npy) in the chosen scenes "
            "(KITTI raw's ground truth is its velodyne: use --kitti-raw RAW)"
        )
    return items


# --------------------------------------------------------------------------------------------
# Depth: predictions
# --------------------------------------------------------------------------------------------


def load_prediction_array(path: Path) -> np.ndarray:
    """An SfMLearner-format predictions file: (N, h, w) (or (N, 1, h, w)) float depth, checked
    for NaN and non-positive values. The error names the file and the first bad row."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: predictions file missing")
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as e:
        raise WorkbenchError(f"{path}: not a numpy array file ({e})") from None
    if arr.ndim == 4 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 3:
        raise WorkbenchError(f"{path}: expected depth predictions of shape (N, H, W), got {arr.shape}")
    arr = np.asarray(arr, dtype=np.float32)
    bad_nan = ~np.isfinite(arr).reshape(len(arr), -1).all(1)
    if bad_nan.any():
        raise WorkbenchError(
            f"{path}: row {int(np.flatnonzero(bad_nan)[0])} holds NaN or infinite values "
            f"({int(bad_nan.sum())} rows affected)"
        )
    bad_neg = (arr <= 0).reshape(len(arr), -1).any(1)
    if bad_neg.any():
        raise WorkbenchError(
            f"{path}: row {int(np.flatnonzero(bad_neg)[0])} holds zero or negative depths "
            f"({int(bad_neg.sum())} rows; SfMLearner's format holds depth, not disparity)"
        )
    return arr


def _frames_txt_keys(path: Path, kitti_raw: bool) -> list[tuple]:
    """frames.txt ('scene frame_stem' per row) -> one key per row. For KITTI raw the scene is
    either a prepared test scene ``<drive>_<cam>`` (``sfmwb prepare kitti-raw --split test``) or
    the image folder ``<date>/<drive>/image_0k/data`` (``sfmwb predict CKPT test_files_eigen.txt``)."""
    from workbench.data import kitti
    from workbench.data.folders import read_text_file

    keys = []
    for lineno, line in enumerate(read_text_file(path, "frames list").splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2:
            raise WorkbenchError(f"{path}:{lineno}: expected 'scene frame_stem'")
        scene, stem = parts
        if not kitti_raw:
            keys.append((scene, stem))
            continue
        m = _KITTI_SCENE_RE.match(scene)
        if m and stem.isdigit():
            keys.append((m.group(1), int(m.group(2)), int(stem)))
        elif "/" in scene:
            e = kitti.parse_eigen_file_line(f"{scene}/{stem}.png", f"{path}:{lineno}")
            keys.append(e.key)
        else:
            raise WorkbenchError(
                f"{path}:{lineno}: {scene} {stem} does not name a KITTI raw frame (expected "
                "'<date>_drive_<nnnn>_sync_<cam> <frame>' or '<date>/<drive>/image_0k/data <frame>')"
            )
    return keys


@dataclasses.dataclass
class Predictions:
    """Rows of predictions for a list of items."""

    source: str
    get: Callable[[int], np.ndarray]  # item index -> (h, w) depth


def array_predictions(
    path: Path, items: Sequence[DepthItem], split_name: str, kitti_raw: bool, frames_file: Path | None = None
) -> Predictions:
    arr = load_prediction_array(path)
    frames_file = frames_file or (Path(path).parent / "frames.txt")
    if Path(frames_file).is_file():
        keys = _frames_txt_keys(Path(frames_file), kitti_raw)
        if len(keys) != len(arr):
            raise WorkbenchError(f"{frames_file}: {len(keys)} lines for {len(arr)} rows of {path}")
        row = {k: r for r, k in enumerate(keys)}
        missing = [it.label for it in items if it.key not in row]
        if missing:
            raise WorkbenchError(
                f"{frames_file}: no prediction for {len(missing)} of the {len(items)} images of "
                f"{split_name} (first: {missing[0]})"
            )
        index = [row[it.key] for it in items]
        return Predictions(f"{path} (rows by {frames_file})", lambda i: arr[index[i]])
    if len(arr) != len(items):
        raise WorkbenchError(
            f"{path}: {len(arr)} predictions, but {split_name} lists {len(items)} images "
            "(rows must follow its order, or a frames.txt beside the file must name them)"
        )
    return Predictions(str(path), lambda i: arr[i])


def model_predictions(model, items: Sequence[DepthItem], batch_size: int = 8) -> Predictions:
    cache: dict[int, np.ndarray] = {}

    def get(i: int) -> np.ndarray:
        if i not in cache:
            cache.clear()
            idx = list(range(i, min(i + batch_size, len(items))))
            preds = model.predict_depth([items[j].load_image() for j in idx], batch_size)
            cache.update(dict(zip(idx, preds, strict=True)))
        return cache[i]

    return Predictions(f"checkpoint {model.path}", get)


# --------------------------------------------------------------------------------------------
# Depth: the run
# --------------------------------------------------------------------------------------------


def run_depth(
    items: Sequence[DepthItem],
    preds: Predictions,
    caps: Sequence[float] = (80.0, 50.0),
    crop: str = "eigen",
    median_scaling: bool = True,
    pointclouds: bool = False,
    ply_dir: Path | None = None,
    recorder=None,
    moving: dict | None = None,
    moving_maps: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Score every item under each cap. Returns the report (means of the first cap at top level,
    every cap under 'caps', per-image metrics under 'images'). Nothing is written here except
    PLY files under ply_dir (each atomic)."""
    from workbench.data.resize import resize_rgb

    cfgs = [D.DepthEvalConfig(max_depth=float(c), crop=crop, median_scaling=median_scaling) for c in caps]
    per_cap: list[list[D.ImageDepthResult]] = [[] for _ in cfgs]
    images: list[dict] = []
    skipped: list[str] = []
    clouds: list[dict] = []
    if pointclouds or ply_dir:
        from workbench.evaluation import pointcloud as PC
    for k, item in enumerate(items):
        gt = item.load_gt()
        pred = np.asarray(preds.get(k), dtype=np.float32)
        D.check_prediction(pred, f"{preds.source}: {item.label}")
        results = [D.evaluate_image(gt, pred, c) for c in cfgs]
        if results[0] is None:
            skipped.append(item.label)
            continue
        rec = {
            "frame": item.label,
            "scale": results[0].scale,
            "n_valid": results[0].n_valid,
            **results[0].metrics,
        }
        for r, acc in zip(results, per_cap, strict=True):
            if r is not None:
                acc.append(r)
        if len(cfgs) > 1:
            rec["caps"] = {
                f"{c.max_depth:g}": (None if r is None else {"scale": r.scale, **r.metrics})
                for c, r in zip(cfgs, results, strict=True)
            }
        need_scaled = pointclouds or ply_dir or recorder is not None
        if need_scaled:
            c0 = cfgs[0]
            scaled = np.clip(D.resize_depth(pred, gt.shape) * results[0].scale, c0.min_depth, c0.max_depth)
        if pointclouds or ply_dir:
            region = D.eigen_crop_mask(*gt.shape) if crop == "eigen" else np.ones(gt.shape, bool)
            img = resize_rgb(item.load_image(), *gt.shape) if ply_dir else None
            p_pts, p_col = PC.backproject_depth(scaled, item.K, region & (scaled < c0.max_depth), img)
            g_pts, g_col = PC.backproject_depth(gt, item.K, D.valid_mask(gt, c0), img)
            if pointclouds:
                cmp = PC.compare_clouds(p_pts, g_pts)
                clouds.append({"frame": item.label, **cmp})
                rec["pointcloud"] = cmp
            if ply_dir:
                PC.write_ply(Path(ply_dir) / f"{k:06d}_pred.ply", p_pts, p_col)
                PC.write_ply(Path(ply_dir) / f"{k:06d}_gt.ply", g_pts, g_col)
        if recorder is not None:
            img = item.load_image()
            if img.shape[:2] != gt.shape:
                img = resize_rgb(img, *gt.shape)
            extra = {}
            if moving_maps and item.label in moving_maps:
                import cv2

                weight, motion = moving_maps[item.label]
                size = (gt.shape[1], gt.shape[0])
                extra = {
                    "epipolar_weight": cv2.resize(weight, size, interpolation=cv2.INTER_LINEAR),
                    "motion_mask": cv2.resize(
                        motion.astype(np.float32), size, interpolation=cv2.INTER_NEAREST
                    ).astype(np.int32),
                }
            recorder.log_frame(
                k,
                image=img,
                K=item.K,
                pred_depth=scaled,
                gt_depth=gt,
                metrics=results[0].metrics,
                name=item.label,
                **extra,
            )
        images.append(rec)
        if progress:
            progress(k + 1, len(items))
    if not per_cap[0]:
        raise WorkbenchError(
            f"no image had valid ground truth under the {cfgs[0].max_depth:g} m cap ({len(skipped)} skipped)"
        )
    report: dict[str, Any] = {**D.mean_metrics(per_cap[0]), "n_images": len(per_cap[0])}
    report["max_depth"] = cfgs[0].max_depth
    report["caps"] = {
        f"{c.max_depth:g}": {**D.mean_metrics(r), "n_images": len(r)} if r else None
        for c, r in zip(cfgs, per_cap, strict=True)
    }
    report["protocol"] = {
        "crop": crop,
        "median_scaling": median_scaling,
        "min_depth": cfgs[0].min_depth,
        "resize": "bilinear to the ground truth's size",
        "clamp": "[min_depth, cap]",
    }
    report["predictions"] = preds.source
    report["n_skipped"] = len(skipped)
    report["skipped"] = skipped
    if pointclouds:
        keys = ("chamfer", "pred_to_gt", "gt_to_pred", "icp_rmse", "icp_fitness")
        summary = {}
        for key in keys:
            v = np.array([c[key] for c in clouds], dtype=np.float64)
            v = v[np.isfinite(v)]
            summary[key] = float(v.mean()) if v.size else None
        summary["n_frames"] = len(clouds)
        report["pointclouds"] = summary
    if moving:
        report["moving"] = moving
    report["images"] = images
    return report


def run_moving(model, items: Sequence[DepthItem], stride: int = 1, maps_out: dict | None = None) -> dict:
    """Moving-object AUC on the frames of `items` that have a motion mask and a full snippet.
    E from the scene's five-point cache, computed on the fly where there is none.
    -> {score name: summary}. maps_out, if given, receives {label: (epipolar weight (h, w), motion (h, w))}
    at the model's size (for the recording)."""
    import cv2

    from workbench.data.snippets import source_offsets
    from workbench.evaluation.moving import MovingAccumulator, snippet_score_maps, source_mean

    L = model.num_views
    offsets = source_offsets(L, stride)
    epi = MovingAccumulator("epipolar_weight")
    exp = MovingAccumulator("explainability_inverted") if model.has_explainability else None
    caches: dict[str, Any] = {}
    n_on_the_fly = 0
    for item in items:
        scene = item.scene
        if scene is None or item.load_motion is None:
            continue
        t = item.index
        srcs = [t + o for o in offsets]
        if min(srcs) < 0 or max(srcs) >= len(scene):
            continue
        frames = sorted([t, *srcs])
        imgs = [scene.read_image(i) for i in frames]
        E, E_valid = _five_point_for(scene, t, srcs, imgs, frames, L, stride, caches)
        if caches.get(("on_the_fly", scene.name)):
            n_on_the_fly += 1
        maps = snippet_score_maps(model, imgs, scene.K, E, E_valid)
        h, w = maps["valid"].shape[1:]
        motion = cv2.resize(
            item.load_motion().astype(np.int32).astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST
        )
        score, ok = source_mean(maps["epipolar_weight"], maps["valid"])
        epi.add(item.label, score, motion, ok)
        if maps_out is not None:
            maps_out[item.label] = (np.where(ok, score, 1.0).astype(np.float32), motion.astype(np.int32))
        if exp is not None and "explainability" in maps:
            s2, ok2 = source_mean(1.0 - maps["explainability"], maps["valid"])
            exp.add(item.label, s2, motion, ok2)
    out = {"epipolar_weight": epi.summary()}
    if exp is not None:
        out["explainability_inverted"] = exp.summary()
    out["five_point"] = "cache" if n_on_the_fly == 0 else f"computed on the fly for {n_on_the_fly} frames"
    return out


def _estimate(img_t, img_s, K):
    """workbench.fivepoint.estimate_essential, or None where OpenCV itself fails on a pair
    (cv2.error inside findEssentialMat on near-degenerate input): the pair counts as unusable."""
    import cv2

    from workbench import fivepoint

    try:
        return fivepoint.estimate_essential(img_t, img_s, K)
    except cv2.error:
        return None


def _five_point_for(scene, t, srcs, imgs, frames, L, stride, caches):
    """(E (S,3,3), E_valid (S,)) for target t and sources srcs: the scene's cache, else on the fly."""
    from workbench import fivepoint

    key = scene.name
    if key not in caches:
        try:
            caches[key] = fivepoint.load_essential_cache(scene, L, stride)
        except WorkbenchError:
            caches[key] = None
            caches[("on_the_fly", key)] = True
    cache = caches[key]
    if cache is not None:
        E, valid = cache.for_snippet(t, srcs)
        return E, valid
    by_frame = dict(zip(frames, imgs, strict=True))
    Es, valid = [], []
    for s in srcs:
        est = _estimate(by_frame[t], by_frame[s], scene.K)
        Es.append(np.zeros((3, 3), np.float32) if est is None else est.E.astype(np.float32))
        valid.append(est is not None and est.ok)
    return np.stack(Es), np.array(valid)


# --------------------------------------------------------------------------------------------
# Pose
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PoseSequence:
    """Frames with ground-truth poses. frames: frame numbers (files of snippet predictions are
    named after them); poses: (N, 4, 4) T_world_cam of those frames; scene: SceneData or None."""

    name: str
    frames: tuple[int, ...]
    image_paths: tuple[Path, ...]
    poses: np.ndarray
    K: np.ndarray
    scene: Any = None

    def read_image(self, k: int) -> np.ndarray:
        from workbench.data.folders import read_image

        return read_image(self.image_paths[k])


def parse_frame_range(text: str | None) -> tuple[int, int] | None:
    """'12-14' -> (12, 14) inclusive; None -> None."""
    if not text:
        return None
    m = re.fullmatch(r"\s*(\d+)\s*-\s*(\d+)\s*", text)
    if not m or int(m.group(1)) > int(m.group(2)):
        raise WorkbenchError(f"--frames: expected FIRST-LAST (e.g. 12-14), got {text!r}")
    return int(m.group(1)), int(m.group(2))


def folder_pose_sequences(root: Path, split: str | None = None) -> list[PoseSequence]:
    from workbench.data.folders import load_scene

    root = Path(root)
    if not root.is_dir():
        raise WorkbenchError(f"{root}: dataset folder missing")
    if (root / "cam.txt").is_file():
        scenes = [load_scene(root)]
    else:
        scenes = [load_scene(root / n) for n in _scene_names(root, split)]
    out = []
    for s in scenes:
        if s.poses is None:
            continue
        out.append(PoseSequence(s.name, tuple(range(len(s))), s.image_paths, s.poses, s.K, s))
    if not out:
        raise WorkbenchError(f"{root}: no scene has ground-truth poses (poses.txt)")
    return out


def odometry_pose_sequence(
    root: Path, sequence: str | None = None, frames: tuple[int, int] | None = None, cam: int = 2
) -> PoseSequence:
    from workbench.data import kitti

    seq = kitti.find_odometry_sequence(root, sequence, cam)
    if seq.poses is None:
        raise WorkbenchError(f"{root}: no ground-truth poses found (poses/{seq.name}.txt)")
    keep = [k for k, f in enumerate(seq.frames) if frames is None or frames[0] <= f <= frames[1]]
    if not keep:
        raise WorkbenchError(f"{seq.image_dir}: no frames in {frames[0]}-{frames[1]}")
    fr = tuple(seq.frames[k] for k in keep)
    return PoseSequence(seq.name, fr, tuple(seq.image_paths[k] for k in keep), seq.poses[list(fr)], seq.K)


def _snippets(seq: PoseSequence, L: int, stride: int) -> list[list[int]]:
    """Positions (into seq.frames) of every snippet of L frames with frame stride `stride` whose
    frame numbers are consecutive in steps of `stride` (no gap in a trimmed copy)."""
    from workbench.data.snippets import check_snippet_options

    check_snippet_options(L, stride)
    pos = {f: k for k, f in enumerate(seq.frames)}
    out = []
    for f in seq.frames:
        want = [f + j * stride for j in range(L)]
        if all(w in pos for w in want):
            out.append([pos[w] for w in want])
    return out


def _infer_length(pred_dir: Path) -> int:
    files = sorted(p for p in pred_dir.rglob("*.txt") if p.stem.isdigit())
    if not files:
        raise WorkbenchError(f"{pred_dir}: no snippet pose files (%06d.txt)")
    from workbench.data.folders import read_text_file

    text = read_text_file(files[0], "snippet pose file")
    n = sum(1 for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#"))
    if n < 2:
        raise WorkbenchError(f"{files[0]}: {n} poses; a snippet has at least 2")
    return n


def run_pose(
    sequences: Sequence[PoseSequence],
    model=None,
    pred_dir: Path | None = None,
    length: int | None = None,
    stride: int = 1,
    five_point: str = "auto",
    progress: Callable[[int, int], None] | None = None,
    trajectory_out: list | None = None,
) -> dict:
    """Snippet ATE / ATDE over every snippet of the sequences.

    trajectory_out, if given, receives (scene, frames, T_world_gt (n, 4, 4), T_first_pred (n, 4, 4),
    scale) per predicted snippet (for the recording's trajectories).

    model: a LoadedModel, or pred_dir: SfMLearner snippet files (``DIR/<scene>/%06d.txt`` or
    ``DIR/%06d.txt``), or neither (five-point only). five_point: 'auto' (use a scene's cache where
    there is one), 'on' (cache, else compute on the fly), 'off'.
    """
    from workbench.evaluation.pose import evaluate_snippet, read_snippet_file, summarize
    from workbench.geometry_np import snippet_from_src_tgt

    if model is not None:
        L = model.num_views
        if length is not None and length != L:
            raise WorkbenchError(
                f"{model.path}: the pose net takes {L}-frame snippets, not --length {length}"
            )
    elif pred_dir is not None:
        pred_dir = Path(pred_dir)
        if not pred_dir.is_dir():
            raise WorkbenchError(f"{pred_dir}: predictions folder missing")
        if (pred_dir / "poses").is_dir() and not any(p.stem.isdigit() for p in pred_dir.glob("*.txt")):
            pred_dir = pred_dir / "poses"  # `sfmwb predict`'s OUT: OUT/poses/<scene>/%06d.txt
        L = length or _infer_length(pred_dir)
    else:
        L = length or 3
        if five_point == "off":
            raise WorkbenchError("nothing to evaluate: give --checkpoint, --predictions or --five-point")
        five_point = "on"
    target_index = L // 2
    results = []
    n_missing = 0
    missing: list[str] = []
    fp_status: dict[str, int] = {}
    all_snips = [(seq, s) for seq in sequences for s in _snippets(seq, L, stride)]
    if not all_snips:
        raise WorkbenchError(
            f"no complete {L}-frame snippet (stride {stride}) in "
            + ", ".join(f"{s.name} ({len(s.frames)} frames)" for s in sequences)
        )
    caches: dict[str, Any] = {}
    for n, (seq, pos) in enumerate(all_snips):
        frames = [seq.frames[p] for p in pos]
        T_gt = seq.poses[pos]
        pred = None
        imgs = None
        if model is not None:
            imgs = [seq.read_image(p) for p in pos]
            pred = snippet_from_src_tgt(model.predict_poses(imgs), target_index)
        elif pred_dir is not None:
            cand = [pred_dir / seq.name / f"{frames[0]:06d}.txt", pred_dir / f"{frames[0]:06d}.txt"]
            f = next((c for c in cand if c.is_file()), None)
            if f is None:
                n_missing += 1
                missing.append(str(cand[0]))
                continue
            _, pred = read_snippet_file(f, expected_lines=L)
        fp_t = None
        if five_point != "off":
            fp_t = _five_point_t(seq, pos, target_index, L, stride, five_point, caches, fp_status, imgs)
        res = evaluate_snippet(seq.name, frames, T_gt, pred, target_index, fp_t)
        results.append(res)
        if trajectory_out is not None and pred is not None:
            trajectory_out.append((seq.name, frames, T_gt, pred, res.scale))
        if progress:
            progress(n + 1, len(all_snips))
    if not results:
        raise WorkbenchError(
            f"{pred_dir}: no snippet file matches a snippet of the ground truth "
            f"(expected e.g. {pred_dir / all_snips[0][0].name / f'{all_snips[0][0].frames[0]:06d}.txt'})"
        )
    report = summarize(results)
    report.update(
        {
            "length": L,
            "stride": stride,
            "target_index": target_index,
            "source": (
                f"checkpoint {model.path}"
                if model is not None
                else f"snippet files {pred_dir}"
                if pred_dir is not None
                else "five-point only"
            ),
            "n_missing_files": n_missing,
            "missing_files": missing[:100],
            "five_point_status": fp_status,
            "formulas": {
                "ate": "SfMLearner: sqrt(sum_i ||s pred_i - gt_i||^2) / n, first poses aligned, "
                "least-squares s",
                "ate_rmse": "true RMSE: sqrt(sum_i ||s pred_i - gt_i||^2 / n)",
                "atde": "angle (rad) between predicted and true translation directions of T_src_tgt, "
                "per pair",
            },
            "snippets": [r.to_json() for r in results],
        }
    )
    return report


def _five_point_t(seq, pos, target_index, L, stride, mode, caches, status, imgs):
    """(S, 3) five-point T_src_tgt translations of a snippet (NaN rows where unusable), or None."""
    from workbench import fivepoint

    tgt = pos[target_index]
    srcs = [p for k, p in enumerate(pos) if k != target_index]
    if seq.scene is not None and seq.name not in caches:
        try:
            caches[seq.name] = fivepoint.load_essential_cache(seq.scene, L, stride)
        except WorkbenchError:
            caches[seq.name] = None
    cache = caches.get(seq.name)
    out = np.full((len(srcs), 3), np.nan)
    if cache is not None:
        for k, s in enumerate(srcs):
            j = cache.pair_index(tgt, s)
            st = int(cache.status[j])
            status[fivepoint.STATUS_NAMES.get(st, str(st))] = (
                status.get(fivepoint.STATUS_NAMES.get(st, str(st)), 0) + 1
            )
            if st == fivepoint.STATUS_OK:
                out[k] = cache.t[j]
        return out
    if mode != "on":
        return None
    by_pos = dict(zip(pos, imgs, strict=True)) if imgs is not None else {}
    img_t = by_pos.get(tgt) if tgt in by_pos else seq.read_image(tgt)
    for k, s in enumerate(srcs):
        img_s = by_pos.get(s) if s in by_pos else seq.read_image(s)
        est = _estimate(img_t, img_s, seq.K)
        name = ("failed" if est is None else est.status_name) + " (on the fly)"
        status[name] = status.get(name, 0) + 1
        if est is not None and est.ok:
            out[k] = est.t
    return out
