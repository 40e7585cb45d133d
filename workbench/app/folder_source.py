"""SfMLearner-format predictions in a folder as a model of the app (``sfmwb predict`` writes this
format): ``depth.npy`` (N, H, W) depth, ``frames.txt`` (``scene frame_stem`` per row) and optional
``poses/<scene>/%06d.txt`` snippet files (``t tx ty tz qx qy qz qw`` per line, relative to the
snippet's first frame). A bare ``.npy`` file (:class:`PredictionsArraySource`, e.g. another
network's published predictions) is one row a frame of the dataset, scenes in the app's order.
The maps come from the predicted depth and poses through ``workbench.diagnostics``
(:func:`workbench.app.scene_maps.maps_of_predictions`)."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.app.dataset_root import Dataset
from workbench.app.prediction_types import Progress, RawPredictions
from workbench.data.folders import SceneData, read_image
from workbench.depth_metrics import resize_depth
from workbench.errors import WorkbenchError
from workbench.evaluation.predictions import read_snippet_file
from workbench.geometry_np import src_tgt_from_snippet

__all__ = ["PredictionsSource", "PredictionsArraySource", "file_print"]


def file_print(path: Path, head_bytes: int = 1 << 20) -> str:
    st = path.stat()
    h = hashlib.sha256(f"{path.name}:{st.st_size}:{st.st_mtime_ns}".encode())
    with open(path, "rb") as f:
        h.update(f.read(head_bytes))
    return h.hexdigest()[:16]


class PredictionsSource:
    """SfMLearner-format predictions in a folder (``sfmwb predict`` writes this format)."""

    kind = "predictions"

    def __init__(self, name: str, path: Path):
        self.name = name
        self.path = Path(path)
        self._read_depth(self.path / "depth.npy")
        self._rows: list[tuple[str, str]] = []
        from workbench.data.folders import read_text_file

        frames_txt = read_text_file(self.path / "frames.txt", "frames list")
        for lineno, line in enumerate(frames_txt.splitlines(), 1):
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

    def _read_depth(self, path: Path) -> None:
        """self._depth (N, H, W) from `path` by eval depth's rule (shape, type, no zero or negative
        depth), except that rows holding NaN are counted and shown as no depth instead of
        refusing the whole file (self.warnings says how many)."""
        from workbench.evaluation.predictions import open_prediction_array

        if not path.is_file():
            raise WorkbenchError(f"{path}: missing (a predictions folder holds depth.npy and frames.txt)")
        if not (path.parent / "frames.txt").is_file() and path.name == "depth.npy":
            raise WorkbenchError(
                f"{path.parent / 'frames.txt'}: missing (one 'scene frame_stem' line per row of depth.npy)"
            )
        self._depth, nonfinite = open_prediction_array(path, nonfinite_rows="count")
        self.warnings: list[str] = []
        bad = int(nonfinite.sum())
        if bad:
            if bad == self._depth.shape[0]:
                raise WorkbenchError(f"{path}: every row holds NaN or inf; no usable depth")
            self.warnings.append(
                f"{path}: {bad} of {self._depth.shape[0]} rows hold NaN or inf (those frames show "
                "no depth and are left out of the metrics)"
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
                d = resize_depth(d, (h, w))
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
                T[tgt] = src_tgt_from_snippet(poses, half // stride)
        return RawPredictions(depth=depth, T_src_tgt=T)


class PredictionsArraySource(PredictionsSource):
    """A bare SfMLearner-format depth array (``NAME=FILE.npy``, (N, H, W) depth up to scale, no
    frames.txt): row i is the i-th frame of the dataset, its scenes in the app's order, each scene
    in frame order. The count must match the dataset's frames, or the file is refused: a bare
    array carries nothing else that could tell a wrong pairing. No poses."""

    def __init__(self, name: str, path: Path):
        self.name = name
        self.path = Path(path)
        self._read_depth(self.path)
        self._rows = []

    def fingerprint(self) -> str:
        return file_print(self.path)

    def _pose_files(self) -> list[Path]:
        return []

    def cache_root(self) -> Path:
        return self.path.parent / "app_cache"

    def check(self, dataset: Dataset) -> None:
        rows = [(s.name, s.frame_stem(i)) for s in dataset.scenes for i in range(len(s))]
        if len(rows) != self._depth.shape[0]:
            raise WorkbenchError(
                f"{self.path}: {self._depth.shape[0]} rows of depth, but {dataset.root} has "
                f"{len(rows)} frames; a bare predictions array is one row a frame of the dataset, "
                "in its order (give a predictions folder with frames.txt otherwise)"
            )
        self._rows = rows

    def predict_scene(
        self, scene: SceneData, offsets: Sequence[int], progress: Progress
    ) -> RawPredictions | None:
        if not self._rows:
            raise WorkbenchError(f"{self.path}: checked against no dataset yet")
        return super().predict_scene(scene, offsets, progress)
