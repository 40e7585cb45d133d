"""Every scene's predictions of one model, from the on-disk cache where it is fresh, else
computed and cached in ``<beside the model>/app_cache/``, keyed by the model's and the scene's
fingerprints (and the five-point cache's and ground truth's), written atomically and read back
with memory maps."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from workbench.app.dataset_root import Dataset
from workbench.app.prediction_types import ModelSource, Progress, SceneMaps, ScenePredictions, tqdm_progress
from workbench.app.scene_maps import maps_of_predictions
from workbench.atomic import atomic_directory
from workbench.data.folders import SceneData
from workbench.data.snippets import source_offsets
from workbench.errors import WorkbenchError

__all__ = ["CACHE_VERSION", "load_model_predictions"]

CACHE_VERSION = 8  # 5: the maps of workbench.diagnostics; the moving score from sources with an E
# 6: the auto-mask margin and the flow-epipolar residual; 7: the AUC per motion class; 8: ours-flow's
# objective sees the scene's flow cache (as eval does), not DIS run again with default settings


def _cache_key(source: ModelSource, dataset: Dataset, scene: SceneData, offsets: Sequence[int]) -> str:
    from losses.epipolar import DEFAULT_MAX_RESIDUAL

    blob = json.dumps(
        {
            "v": CACHE_VERSION,
            "bound": DEFAULT_MAX_RESIDUAL,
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
    from workbench.fivepoint import cache_path

    length = 2 * (len(offsets) // 2) + 1
    stride = max(abs(o) for o in offsets) // (len(offsets) // 2)
    f = cache_path(scene, length, stride)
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

        maps = None
        if meta.get("maps") is not None:
            arrays = {k: opt(f"maps_{k}") for k in SceneMaps.ARRAYS}
            maps = SceneMaps(**arrays, **meta["maps"])
        return ScenePredictions(
            depth=np.load(folder / "depth.npy", mmap_mode="r"),
            has_depth=np.load(folder / "has_depth.npy"),
            T_src_tgt=np.load(folder / "T_src_tgt.npy"),
            maps=maps,
            metrics=dict(np.load(folder / "metrics.npz")),
        )
    except (OSError, ValueError, KeyError, TypeError, json.JSONDecodeError):
        return None


def _write_cache(folder: Path, pred: ScenePredictions) -> None:
    with atomic_directory(folder, overwrite=True) as tmp:
        np.save(tmp / "depth.npy", np.ascontiguousarray(pred.depth, np.float32))
        np.save(tmp / "has_depth.npy", pred.has_depth)
        np.save(tmp / "T_src_tgt.npy", pred.T_src_tgt)
        meta = {"version": CACHE_VERSION, "maps": None}
        if pred.maps is not None:
            for k in SceneMaps.ARRAYS:
                a = getattr(pred.maps, k)
                if a is not None:
                    np.save(tmp / f"maps_{k}.npy", np.ascontiguousarray(a))
            meta["maps"] = {
                f.name: getattr(pred.maps, f.name)
                for f in dataclasses.fields(SceneMaps)
                if f.name not in SceneMaps.ARRAYS
            }
        np.savez(tmp / "metrics.npz", **pred.metrics)
        (tmp / "meta.json").write_text(json.dumps(meta) + "\n")


def load_model_predictions(
    source: ModelSource,
    dataset: Dataset,
    offsets: Sequence[int] | None = None,
    progress: Progress = tqdm_progress,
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
        maps = raw.maps
        if maps is None:
            maps = maps_of_predictions(raw, scene, offsets, scene.read_image, progress)
        has = np.isfinite(raw.depth.reshape(len(scene), -1)[:, 0])
        auc, by_class = (None, None) if maps is None else (maps.auc, maps.auc_by_class)
        metrics = frame_metrics(scene, raw.depth, has, auc, progress, auc_by_class=by_class)
        pred = ScenePredictions(
            depth=raw.depth, has_depth=has, T_src_tgt=raw.T_src_tgt, maps=maps, metrics=metrics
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
