"""A checkpoint as a model of the app (this project's, or an imported SfmLearner-Pytorch one):
depth for every frame, poses for every snippet and the diagnostics maps of each snippet target.

Each target goes once through ``workbench.diagnostics.diagnose_scene_snippet`` (the call eval
makes: the trainer's forward and objective, each network once per target, given the same E and
flow residual as the evidence, so the maps are what the loss of the checkpoint's variant saw,
plus the residual under the five-point E for every variant).
Frames that are no snippet target (the ends of a sequence) get their depth from the depth net
alone. Images go in at the model's input size; outputs are resized (bilinear) to the dataset's
image size for display.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.app.dataset_root import Dataset
from workbench.app.folder_source import file_print
from workbench.app.prediction_types import Progress, RawPredictions
from workbench.app.scene_maps import SceneMapsBuilder, snippet_targets_of
from workbench.data.folders import SceneData
from workbench.depth_metrics import resize_depth
from workbench.errors import WorkbenchError

__all__ = ["CheckpointSource", "predict_scene_with_checkpoint"]

BATCH = 4


class CheckpointSource:
    """A checkpoint file: predictions are computed once and cached beside it."""

    kind = "checkpoint"

    def __init__(self, name: str, path: Path):
        self.name = name
        self.path = Path(path)
        if not self.path.is_file():
            raise WorkbenchError(f"{self.path}: checkpoint missing")

    def fingerprint(self) -> str:
        return file_print(self.path)

    def cache_root(self) -> Path:
        return self.path.parent / "app_cache"

    def check(self, dataset: Dataset) -> None:
        return None

    def predict_scene(
        self, scene: SceneData, offsets: Sequence[int], progress: Progress
    ) -> RawPredictions | None:
        return predict_scene_with_checkpoint(self.path, scene, offsets, progress)


@functools.lru_cache(maxsize=4)
def _model(path: str, mtime_ns: int):
    from workbench.inference import load_model

    return load_model(path, device="cpu")


def predict_scene_with_checkpoint(
    path: Path, scene: SceneData, offsets: Sequence[int], progress: Progress
) -> RawPredictions:
    from workbench.diagnostics import diagnose_scene_snippet, objective_for
    from workbench.geometry import pose_vec_to_mat

    model = _model(str(path), Path(path).stat().st_mtime_ns)
    if model.num_views != len(offsets) + 1:
        raise WorkbenchError(
            f"{path}: the pose net takes snippets of {model.num_views} frames; the app was started with "
            f"{len(offsets) + 1} (use --snippet-length {model.num_views})"
        )
    ocfg = objective_for(model.variant, model.config, model.has_explainability, source=str(model.path))
    n = len(scene)
    imgs = [scene.read_image(i) for i in range(n)]
    H, W = imgs[0].shape[:2]
    S = len(offsets)
    depth = np.full((n, H, W), np.nan, np.float32)
    T_all = np.full((n, S, 4, 4), np.nan)
    weighting = ocfg.weighting if ocfg is not None else "none"
    maps = SceneMapsBuilder(n, S, H, W, weighting, model.has_explainability)

    targets = snippet_targets_of(n, offsets)
    bar = progress(f"depth, poses and maps {scene.name}", n)
    for t in targets:
        ev = diagnose_scene_snippet(
            scene,
            t,
            offsets,
            model=model,
            read_image=imgs.__getitem__,
            skip_damaged_epipolar=True,
        )
        disp = ev.outputs.disps[0][0, 0].cpu().numpy()
        model.check_finite(disp, "depth")
        depth[t] = resize_depth(1.0 / disp, (H, W))
        T_all[t] = pose_vec_to_mat(ev.outputs.pose_vec[0].double()).cpu().numpy()  # float64 for chaining
        maps.add(ev)
        bar.update(1)
    rest = [i for i in range(n) if i not in set(targets)]  # the ends: no snippet, depth only
    for i0 in range(0, len(rest), BATCH):
        chunk = rest[i0 : i0 + BATCH]
        d = model.predict_depth([imgs[i] for i in chunk], batch_size=BATCH)
        for k, i in enumerate(chunk):
            depth[i] = resize_depth(d[k], (H, W))
        bar.update(len(chunk))
    bar.close()
    return RawPredictions(depth=depth, T_src_tgt=T_all, maps=maps.build() if targets else None)
