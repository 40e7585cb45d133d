"""The dataset the app shows: a root of sequence folders, with one fingerprint per scene (what
the prediction cache is keyed by)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from workbench.data.folders import SceneData, list_scenes, read_image
from workbench.errors import WorkbenchError

__all__ = ["Dataset", "open_dataset"]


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
    def has_motion(self) -> bool:
        """Whether any scene has ground-truth motion masks (``motion/``); without them there is
        no moving-object AUC, per-class AUC or hole rate to show or rank by."""
        return any(s.has_motion for s in self.scenes)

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
