"""What the app shows, per model: depth per frame, poses per snippet, epipolar weights and
explainability masks, with an on-disk cache so a second start is fast.

A model comes from one of three places, all behind :class:`ModelSource`:

- a checkpoint of this project or an imported SfmLearner-Pytorch checkpoint
  (:class:`CheckpointSource`, through ``workbench.inference.load_model``);
- SfMLearner-format predictions (:class:`PredictionsSource`): ``depth.npy`` (N, H, W) depth,
  ``frames.txt`` (``scene frame_stem`` per row) and optional ``poses/<scene>/%06d.txt`` snippet
  files (``t tx ty tz qx qy qz qw`` per line, relative to the snippet's first frame).

:func:`load_model_predictions` turns a source into one :class:`ScenePredictions` per scene of
the dataset: the raw predictions, the epipolar weight maps (computed here from the predicted
depth and pose and the five-point E, or taken from the objective's maps where the source has
them) and the per-frame metrics. The result is cached in ``<beside the model>/app_cache/``,
keyed by the model's and the scene's fingerprints, written atomically, and read back with
memory maps.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from workbench.atomic import atomic_directory
from workbench.data.folders import SceneData, list_scenes, read_image
from workbench.data.snippets import source_offsets
from workbench.errors import WorkbenchError
from workbench.evaluation.pose import read_snippet_file

__all__ = [
    "CACHE_VERSION",
    "RESIDUAL_BOUND",
    "Dataset",
    "open_dataset",
    "RawPredictions",
    "ScenePredictions",
    "ModelSource",
    "PredictionsSource",
    "CheckpointSource",
    "make_source",
    "parse_model_arg",
    "essential_for_scene",
    "epipolar_maps",
    "load_model_predictions",
    "pixel_epipolar",
]

CACHE_VERSION = 3
# exp(|p_s^T E p_t|) is unbounded; the app clips the residual where the objective does
# (losses.epipolar.DEFAULT_MAX_RESIDUAL), so its weights are the ones training saw.
from losses.epipolar import DEFAULT_MAX_RESIDUAL as RESIDUAL_BOUND  # noqa: E402

Progress = Callable[[str, int], "object"]  # (description, total) -> tqdm-like (update(), close())


def _tqdm(desc: str, total: int):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, leave=False)


# --------------------------------------------------------------------------------------------
# The dataset
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Dataset:
    """A dataset root of sequence folders, with one fingerprint per scene.

    image_size: (H, W) of each scene's frames
    """

    root: Path
    scenes: tuple[SceneData, ...]
    image_size: dict[str, tuple[int, int]]
    fingerprints: dict[str, str]

    def scene(self, name: str) -> SceneData:
        for s in self.scenes:
            if s.name == name:
                return s
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.scenes]

    @property
    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.fingerprints, sort_keys=True).encode()).hexdigest()[:16]


def _scene_fingerprint(scene: SceneData, size: tuple[int, int]) -> str:
    """Hash of what a prediction depends on: frame names, sizes and times, K, the image size."""
    h = hashlib.sha256()
    h.update(json.dumps({"name": scene.name, "size": size, "K": np.round(scene.K, 6).tolist()}).encode())
    for p in scene.image_paths:
        st = p.stat()
        h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:16]


def open_dataset(root: str | Path) -> Dataset:
    """Index a dataset root: every scene folder (a folder with a cam.txt) under it."""
    root = Path(root)
    if (root / "cam.txt").is_file():  # a single scene folder given directly
        from workbench.data.folders import load_scene

        scenes = [load_scene(root)]
    else:
        scenes = list_scenes(root)
    scenes = [s for s in scenes if len(s) > 0]
    if not scenes:
        raise WorkbenchError(f"{root}: no scene with frames")
    sizes, prints = {}, {}
    for s in scenes:
        img = read_image(s.image_paths[0])
        sizes[s.name] = (int(img.shape[0]), int(img.shape[1]))
        prints[s.name] = _scene_fingerprint(s, sizes[s.name])
    return Dataset(root=root, scenes=tuple(scenes), image_size=sizes, fingerprints=prints)


# --------------------------------------------------------------------------------------------
# Predictions
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class RawPredictions:
    """What a source predicts for one scene of N frames with S sources per snippet.

    depth: (N, H, W) float32 metres (up to scale), NaN rows where there is no prediction
    T_src_tgt: (N, S, 4, 4) float64, NaN where the frame is no snippet target or has no pose
    epi_weight: (N, H, W) float32 or None: the objective's epipolar weight, averaged over the
        sources with a valid warp (NaN where none)
    explainability: (N, H, W) float32 or None: mean over sources of the explainability mask
    """

    depth: np.ndarray
    T_src_tgt: np.ndarray
    epi_weight: np.ndarray | None = None
    explainability: np.ndarray | None = None


@dataclasses.dataclass
class ScenePredictions:
    """One model on one scene, as the app uses it (arrays may be read-only memory maps).

    depth: (N, H, W) float32, NaN rows where no prediction
    has_depth: (N,) bool
    T_src_tgt: (N, S, 4, 4) float64, NaN where none
    epi_log_weight: (N, H, W) float16 or None: log of the epipolar weight w = exp(r), r the
        bounded residual |p~_s^T E p~_t|, w averaged over the sources with a valid warp (the
        score of ``workbench.evaluation.moving``; 0 = on the epipolar lines). Stored as the log
        because w sits just above 1, where float16 cannot tell weights apart.
    explainability: (N, H, W) float16 or None
    metrics: per-frame arrays (N,), NaN where undefined: abs_rel, sq_rel, rmse, a1, scale
             (median(gt) / median(pred)), auc (moving-object AUC of the epipolar weight)
    """

    depth: np.ndarray
    has_depth: np.ndarray
    T_src_tgt: np.ndarray
    epi_log_weight: np.ndarray | None
    explainability: np.ndarray | None
    metrics: dict[str, np.ndarray]
    essential_source: str = "none"


class ModelSource(Protocol):
    """Where a model's predictions come from."""

    name: str
    kind: str  # "checkpoint" or "predictions"
    path: Path

    def fingerprint(self) -> str:
        """Changes whenever the predictions would change (file contents, sizes, times)."""

    def cache_root(self) -> Path:
        """Folder beside the model where the app may cache what it derives."""

    def check(self, dataset: Dataset) -> None:
        """Raise WorkbenchError if this model cannot describe `dataset` (e.g. other frames)."""

    def predict_scene(
        self, scene: SceneData, offsets: Sequence[int], progress: Progress
    ) -> RawPredictions | None:
        """Predictions for one scene, or None where the model has none for it."""


def _file_print(path: Path, head_bytes: int = 1 << 20) -> str:
    st = path.stat()
    h = hashlib.sha256(f"{path.name}:{st.st_size}:{st.st_mtime_ns}".encode())
    with open(path, "rb") as f:
        h.update(f.read(head_bytes))
    return h.hexdigest()[:16]


def _nonfinite_rows(depth: np.ndarray, chunk: int = 64) -> int:
    """How many rows of an (N, H, W) array (memory-mapped: read in chunks) hold NaN or inf."""
    n = 0
    for i in range(0, depth.shape[0], chunk):
        block = np.asarray(depth[i : i + chunk])
        n += int((~np.isfinite(block)).reshape(len(block), -1).any(1).sum())
    return n


class PredictionsSource:
    """SfMLearner-format predictions in a folder (``sfmwb predict`` writes this format)."""

    kind = "predictions"

    def __init__(self, name: str, path: Path):
        self.name = name
        self.path = Path(path)
        if not (self.path / "depth.npy").is_file():
            raise WorkbenchError(
                f"{self.path / 'depth.npy'}: missing (a predictions folder holds depth.npy and frames.txt)"
            )
        if not (self.path / "frames.txt").is_file():
            raise WorkbenchError(
                f"{self.path / 'frames.txt'}: missing (one 'scene frame_stem' line per row of depth.npy)"
            )
        try:
            self._depth = np.load(self.path / "depth.npy", mmap_mode="r")
        except (OSError, ValueError) as e:
            raise WorkbenchError(f"{self.path / 'depth.npy'}: cannot read ({e})") from None
        if self._depth.ndim != 3:
            raise WorkbenchError(
                f"{self.path / 'depth.npy'}: expected (N, H, W), got shape {self._depth.shape}"
            )
        self.warnings: list[str] = []
        bad = _nonfinite_rows(self._depth)
        if bad:
            where = f"{self.path / 'depth.npy'}"
            if bad == self._depth.shape[0]:
                raise WorkbenchError(f"{where}: every row holds NaN or inf; no usable depth")
            self.warnings.append(
                f"{where}: {bad} of {self._depth.shape[0]} rows hold NaN or inf (those frames show "
                "no depth and are left out of the metrics)"
            )
        self._rows: list[tuple[str, str]] = []
        for lineno, line in enumerate((self.path / "frames.txt").read_text().splitlines(), 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) != 2:
                raise WorkbenchError(
                    f"{self.path / 'frames.txt'}:{lineno}: expected 'scene frame_stem', got {line!r}"
                )
            self._rows.append((parts[0], parts[1]))
        if len(self._rows) != self._depth.shape[0]:
            raise WorkbenchError(
                f"{self.path / 'frames.txt'}: {len(self._rows)} frames for {self._depth.shape[0]} "
                "rows of depth.npy"
            )

    def fingerprint(self) -> str:
        h = hashlib.sha256()
        for f in sorted([self.path / "depth.npy", self.path / "frames.txt", *self._pose_files()]):
            st = f.stat()
            h.update(f"{f.relative_to(self.path)}:{st.st_size}:{st.st_mtime_ns};".encode())
        return h.hexdigest()[:16]

    def _pose_files(self) -> list[Path]:
        d = self.path / "poses"
        return sorted(d.rglob("*.txt")) if d.is_dir() else []

    def cache_root(self) -> Path:
        return self.path / "app_cache"

    def check(self, dataset: Dataset) -> None:
        """Rows of scenes the dataset does not have are ignored (predictions of a whole dataset,
        shown on part of it); a row naming a frame that a present scene lacks, or no row of any
        present scene, means the predictions belong to another dataset."""
        stems = {s.name: {s.frame_stem(i) for i in range(len(s))} for s in dataset.scenes}
        ours = [(i, sc, st) for i, (sc, st) in enumerate(self._rows) if sc in stems]
        if not ours:
            scenes = sorted({sc for sc, _ in self._rows})
            raise WorkbenchError(
                f"{self.path / 'frames.txt'}: none of its scenes "
                f"({', '.join(scenes[:4])}{'...' if len(scenes) > 4 else ''}) "
                f"is in {dataset.root}; these predictions belong to another dataset"
            )
        bad = [(i, sc, st) for i, sc, st in ours if st not in stems[sc]]
        if bad:
            i, sc, st = bad[0]
            raise WorkbenchError(
                f"{self.path / 'frames.txt'}: {len(bad)} of {len(self._rows)} rows name frames that "
                "are not in "
                f"{dataset.root} (first: line {i + 1}, scene {sc!r} frame {st!r}); these "
                "predictions belong to another dataset"
            )

    def predict_scene(
        self, scene: SceneData, offsets: Sequence[int], progress: Progress
    ) -> RawPredictions | None:
        import cv2

        index = {scene.frame_stem(i): i for i in range(len(scene))}
        rows = [(r, index[st]) for r, (sc, st) in enumerate(self._rows) if sc == scene.name and st in index]
        pose_dir = self.path / "poses" / scene.name
        if not rows and not pose_dir.is_dir():
            return None
        h, w = read_image(scene.image_paths[0]).shape[:2]
        n, s = len(scene), len(offsets)
        depth = np.full((n, h, w), np.nan, np.float32)
        for r, i in rows:
            d = np.asarray(self._depth[r], dtype=np.float32)
            if d.shape != (h, w):  # SfMLearner predicts at 128x416; show it at the image's size
                d = cv2.resize(d, (w, h), interpolation=cv2.INTER_LINEAR)
            depth[i] = d
        T = np.full((n, s, 4, 4), np.nan)
        if pose_dir.is_dir():
            half = max(abs(o) for o in offsets)
            stride = half // ((len(offsets)) // 2)
            for f in sorted(pose_dir.glob("*.txt")):
                first = index.get(f.stem)
                if first is None:
                    raise WorkbenchError(
                        f"{f}: names frame {f.stem!r}, which scene {scene.path} does not have"
                    )
                _, poses = read_snippet_file(f)
                if len(poses) != s + 1:
                    raise WorkbenchError(f"{f}: {len(poses)} poses, but snippets here have {s + 1} frames")
                tgt = first + half
                if tgt >= n:
                    raise WorkbenchError(f"{f}: snippet runs past the end of scene {scene.path} ({n} frames)")
                k_tgt = half // stride
                src_ks = [k for k in range(s + 1) if k != k_tgt]
                T_first_tgt = poses[k_tgt]
                for j, k in enumerate(src_ks):
                    T[tgt, j] = np.linalg.inv(poses[k]) @ T_first_tgt
        return RawPredictions(depth=depth, T_src_tgt=T)


class CheckpointSource:
    """A checkpoint (this project's, or an imported SfmLearner-Pytorch one): predictions are
    computed once with ``workbench.inference`` and cached beside it."""

    kind = "checkpoint"

    def __init__(self, name: str, path: Path):
        self.name = name
        self.path = Path(path)
        if not self.path.is_file():
            raise WorkbenchError(f"{self.path}: checkpoint missing")

    def fingerprint(self) -> str:
        return _file_print(self.path)

    def cache_root(self) -> Path:
        return self.path.parent / "app_cache"

    def check(self, dataset: Dataset) -> None:
        return None

    def predict_scene(
        self, scene: SceneData, offsets: Sequence[int], progress: Progress
    ) -> RawPredictions | None:
        from workbench.app._checkpoint import predict_scene_with_checkpoint

        return predict_scene_with_checkpoint(self.path, scene, offsets, progress)


def parse_model_arg(text: str) -> tuple[str, Path]:
    """``NAME=PATH`` -> (name, path)."""
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise WorkbenchError(f"--model {text!r}: expected NAME=PATH")
    return name, Path(path)


def make_source(name: str, path: Path) -> ModelSource:
    """A predictions folder (holds depth.npy) or a checkpoint file."""
    path = Path(path)
    if path.is_dir():
        return PredictionsSource(name, path)
    if path.is_file():
        return CheckpointSource(name, path)
    raise WorkbenchError(f"{path}: model {name!r} not found (give a checkpoint file or a predictions folder)")


# --------------------------------------------------------------------------------------------
# Epipolar weights from depth + pose + E
# --------------------------------------------------------------------------------------------


def essential_for_scene(scene: SceneData, offsets: Sequence[int]) -> tuple[np.ndarray | None, str]:
    """E_ts per (target, source) of the scene: (N, S, 3, 3) float64 (NaN where none) and where it
    came from: the five-point cache if there is one, else the ground-truth poses, else None."""
    import torch

    from workbench.geometry import essential_from_pose, relative_pose

    n, s = len(scene), len(offsets)
    length = 2 * (len(offsets) // 2) + 1
    stride = max(abs(o) for o in offsets) // (len(offsets) // 2)
    try:
        from workbench import fivepoint

        if fivepoint.cache_path(scene, length, stride).is_file():
            cache = fivepoint.load_essential_cache(scene, length, stride)
            E = np.full((n, s, 3, 3), np.nan)
            for t in range(n):
                srcs = [t + o for o in offsets]
                if min(srcs) < 0 or max(srcs) >= n:
                    continue
                E_t, ok = cache.for_snippet(t, srcs)
                E_t = np.asarray(E_t, np.float64)
                ok = np.asarray(ok, bool)
                E[t, ok] = E_t[ok]
            return E, "five-point"
    except ImportError:
        pass
    except WorkbenchError as e:
        warnings.warn(f"{scene.path}: five-point cache not used ({e})", stacklevel=2)
    if scene.poses is None:
        return None, "none"
    P = torch.as_tensor(scene.poses)
    E = np.full((n, s, 3, 3), np.nan)
    for j, o in enumerate(offsets):
        tg = np.arange(max(0, -o), min(n, n - o))
        E[tg, j] = essential_from_pose(relative_pose(P[tg], P[tg + o])).numpy()
    return E, "ground-truth poses"


def epipolar_maps(
    depth: np.ndarray, T_src_tgt: np.ndarray, E_ts: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel epipolar residual of the warp of B targets to each of their S sources.

    depth: (B, H, W) target depths; T_src_tgt: (B, S, 4, 4); E_ts: (B, S, 3, 3) (NaN = no E);
    K: (3, 3) -> residual (B, S, H, W) float32 ``|p~_s^T E p~_t|`` (NaN where the warp leaves the
    source image, the depth is missing, or there is no E or pose), pixels (B, S, 2, H, W) float32.
    Computed in float32: the residuals of interest are far above its round-off.
    """
    import torch

    from workbench.geometry import backproject, pixel_grid, project, to_normalized, transform_points

    B, S = T_src_tgt.shape[:2]
    H, W = depth.shape[1:]
    N = B * S
    d = torch.as_tensor(np.nan_to_num(np.asarray(depth, np.float32), nan=0.0))[:, None]  # (B, 1, H, W)
    d = d.repeat_interleave(S, 0)  # (N, 1, H, W)
    Kt = torch.as_tensor(K, dtype=torch.float32).expand(N, 3, 3)
    T = torch.as_tensor(np.nan_to_num(T_src_tgt), dtype=torch.float32).reshape(N, 4, 4)
    pix_s, z = project(transform_points(T, backproject(d, Kt)), Kt)  # (N, 2, H, W), (N, 1, H, W)
    grid = pixel_grid(H, W, torch.float32)[:2].expand(N, 2, H, W)
    p_t = to_normalized(grid, Kt).reshape(N, 3, -1)  # (N, 3, HW)
    p_s = to_normalized(pix_s, Kt).reshape(N, 3, -1)
    E = torch.as_tensor(np.nan_to_num(E_ts), dtype=torch.float32).reshape(N, 3, 3)
    res = (p_s * (E @ p_t)).sum(1).abs().reshape(N, H, W)
    u, v = pix_s[:, 0], pix_s[:, 1]
    valid = (z[:, 0] > 1e-6) & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1) & (d[:, 0] > 0)
    ok = ~np.isnan(np.asarray(E_ts)).any((-1, -2)) & ~np.isnan(np.asarray(T_src_tgt)).any((-1, -2))  # (B, S)
    valid &= torch.as_tensor(ok.reshape(N))[:, None, None]
    res = torch.where(valid, res, torch.full_like(res, float("nan")))
    return res.reshape(B, S, H, W).numpy(), pix_s.reshape(B, S, 2, H, W).numpy()


def _derive_log_weights(
    raw: RawPredictions, scene: SceneData, E: np.ndarray | None, progress: Progress
) -> np.ndarray | None:
    """(N, H, W) float32 log epipolar weight (the bounded residual), max over sources, or None."""
    if raw.epi_weight is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.log(np.maximum(np.asarray(raw.epi_weight, np.float32), 1.0))
    if E is None:
        return None
    n, h, w = raw.depth.shape
    out = np.full((n, h, w), np.nan, np.float32)
    todo = [t for t in range(n) if np.isfinite(raw.depth[t, 0, 0]) and np.isfinite(raw.T_src_tgt[t]).all()]
    bar = progress(f"epipolar weights {scene.name}", len(todo))
    for k in range(0, len(todo), 8):
        batch = todo[k : k + 8]
        res, _ = epipolar_maps(raw.depth[batch], raw.T_src_tgt[batch], E[batch], scene.K)
        # the score `sfmwb eval` uses: the weight averaged over the sources whose warp is valid
        w = np.exp(np.minimum(res, RESIDUAL_BOUND))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out[batch] = np.log(np.nanmean(w, axis=1))
        bar.update(len(batch))
    bar.close()
    return out


# --------------------------------------------------------------------------------------------
# Cache and loading
# --------------------------------------------------------------------------------------------


def _cache_key(source: ModelSource, dataset: Dataset, scene: SceneData, offsets: Sequence[int]) -> str:
    blob = json.dumps(
        {
            "v": CACHE_VERSION,
            "bound": RESIDUAL_BOUND,
            "model": source.fingerprint(),
            "kind": source.kind,
            "scene": dataset.fingerprints[scene.name],
            "offsets": list(offsets),
            "essential": _essential_print(scene, offsets),
            "gt": _gt_print(scene),
        }
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _essential_print(scene: SceneData, offsets: Sequence[int]) -> str:
    length = 2 * (len(offsets) // 2) + 1
    stride = max(abs(o) for o in offsets) // (len(offsets) // 2)
    f = scene.path / f"essential_L{length}_s{stride}.npz"
    if f.is_file():
        st = f.stat()
        return f"{st.st_size}:{st.st_mtime_ns}"
    return "gt" if scene.poses is not None else "none"


def _gt_print(scene: SceneData) -> str:
    parts = []
    for sub in ("depth", "motion"):
        d = scene.path / sub
        if d.is_dir():
            st = d.stat()
            parts.append(f"{sub}:{st.st_mtime_ns}:{len(list(d.iterdir()))}")
    return ";".join(parts)


def _read_cache(folder: Path) -> ScenePredictions | None:
    try:
        meta = json.loads((folder / "meta.json").read_text())
        if meta.get("version") != CACHE_VERSION:
            return None

        def opt(name):
            f = folder / f"{name}.npy"
            return np.load(f, mmap_mode="r") if f.is_file() else None

        metrics = dict(np.load(folder / "metrics.npz"))
        return ScenePredictions(
            depth=np.load(folder / "depth.npy", mmap_mode="r"),
            has_depth=np.load(folder / "has_depth.npy"),
            T_src_tgt=np.load(folder / "T_src_tgt.npy"),
            epi_log_weight=opt("epi_log_weight"),
            explainability=opt("explainability"),
            metrics=metrics,
            essential_source=meta.get("essential_source", "none"),
        )
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None


def _write_cache(folder: Path, pred: ScenePredictions) -> None:
    with atomic_directory(folder, overwrite=True) as tmp:
        np.save(tmp / "depth.npy", np.ascontiguousarray(pred.depth, np.float32))
        np.save(tmp / "has_depth.npy", pred.has_depth)
        np.save(tmp / "T_src_tgt.npy", pred.T_src_tgt)
        if pred.epi_log_weight is not None:
            np.save(tmp / "epi_log_weight.npy", np.asarray(pred.epi_log_weight, np.float16))
        if pred.explainability is not None:
            np.save(tmp / "explainability.npy", np.asarray(pred.explainability, np.float16))
        np.savez(tmp / "metrics.npz", **pred.metrics)
        (tmp / "meta.json").write_text(
            json.dumps({"version": CACHE_VERSION, "essential_source": pred.essential_source}) + "\n"
        )


def load_model_predictions(
    source: ModelSource,
    dataset: Dataset,
    offsets: Sequence[int] | None = None,
    progress: Progress = _tqdm,
    log: Callable[[str], None] = lambda m: print(m, file=sys.stderr),
) -> dict[str, ScenePredictions]:
    """Every scene's predictions of one model: from the cache where it is fresh, else computed
    (with a progress bar) and cached. Raises WorkbenchError if the model does not fit the data."""
    from workbench.app.failure import frame_metrics

    offsets = list(offsets) if offsets is not None else source_offsets(3, 1)
    source.check(dataset)
    out: dict[str, ScenePredictions] = {}
    for scene in dataset.scenes:
        key = _cache_key(source, dataset, scene, offsets)
        folder = source.cache_root() / f"{scene.name}-{key}"
        cached = _read_cache(folder) if folder.is_dir() else None
        if cached is not None:
            out[scene.name] = cached
            continue
        raw = source.predict_scene(scene, offsets, progress)
        if raw is None:
            continue
        if source.kind == "checkpoint" and not np.all(np.isfinite(raw.depth)):
            raise WorkbenchError(
                f"{source.path}: predicts NaN or inf depth for scene {scene.name} (a diverged checkpoint)"
            )
        h, w = dataset.image_size[scene.name]
        if raw.depth.shape != (len(scene), h, w):
            raise WorkbenchError(
                f"{source.path}: depth for scene {scene.name} has shape {raw.depth.shape}, expected "
                f"{(len(scene), h, w)}"
            )
        E, e_src = essential_for_scene(scene, offsets)
        weights = _derive_log_weights(raw, scene, E, progress)
        has = np.isfinite(raw.depth.reshape(len(scene), -1)[:, 0])
        metrics = frame_metrics(scene, raw.depth, has, weights, progress)
        pred = ScenePredictions(
            depth=raw.depth,
            has_depth=has,
            T_src_tgt=raw.T_src_tgt,
            epi_log_weight=None if weights is None else np.asarray(weights, np.float16),
            explainability=None if raw.explainability is None else np.asarray(raw.explainability, np.float16),
            metrics=metrics,
            essential_source="objective" if raw.epi_weight is not None else e_src,
        )
        try:
            _write_cache(folder, pred)
            cached = _read_cache(folder)
            out[scene.name] = cached if cached is not None else pred
        except OSError as e:
            log(
                f"warning: cannot cache predictions of {source.name} in {folder} ({e}); they are "
                "kept in memory"
            )
            out[scene.name] = pred
    if not out:
        raise WorkbenchError(
            f"{source.path}: model {source.name!r} has no predictions for any scene of {dataset.root}"
        )
    return out


def pixel_epipolar(
    depth: float, u: float, v: float, T_src_tgt: np.ndarray, E_ts: np.ndarray | None, K: np.ndarray
):
    """One target pixel warped into one source: (u_s, v_s, |p~_s^T E p~_t|) (NaN residual without E).

    depth: the target depth at (u, v); T_src_tgt: (4, 4); E_ts: (3, 3) or None; K: (3, 3)
    """
    Kinv = np.linalg.inv(K)
    p_t = Kinv @ np.array([u, v, 1.0])
    X_s = T_src_tgt[:3, :3] @ (depth * p_t) + T_src_tgt[:3, 3]
    q = K @ X_s
    us, vs = q[0] / q[2], q[1] / q[2]
    res = float("nan")
    if E_ts is not None and np.isfinite(E_ts).all():
        p_s = Kinv @ np.array([us, vs, 1.0])
        res = float(abs(p_s @ E_ts @ p_t))
    return float(us), float(vs), res
