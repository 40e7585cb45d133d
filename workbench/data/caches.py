"""The per-scene caches beside the data: their file names, keys, versions and fingerprint rule,
and how they are read and checked (the writers that fill them live above the data layer, the
compute kernels they run below it).

Two caches per scene and snippet options, each written atomically, each refused when its
fingerprint (frames, content, size, K, options) differs from the scene on disk:

- ``<scene>/essential_L{length}_s{stride}.npz``: the five-point step (``workbench.fivepoint``),
  arrays ``targets (P,)``, ``sources (P,)``, ``E (P,3,3)``, ``R (P,3,3)``, ``t (P,3)``,
  ``inliers (P,)``, ``status (P,) int8`` (``workbench.fivepoint_kernels.STATUS_*``) and
  ``meta``, the JSON fingerprint (with ``e_frames``: size, K and kind of the frames E came from,
  by default the originals);
  read with :func:`load_essential_cache` -> :class:`EssentialCache`.
- ``<scene>/flow_dis_L{length}_s{stride}.npz``: DIS flow (``workbench.dense_flow``), arrays
  ``targets (P,)``, ``sources (P,)``, ``flow (P,H,W,2) float32`` and ``meta``; read with
  :func:`load_flow_cache` -> :class:`FlowCache`.

``config``, where a loader takes one, is the algorithm's settings object (anything with
``as_dict()``: ``FivePointConfig``, ``FlowConfig``); given, the cache must have been computed
with those settings. :data:`E_SOURCES` names where the E of a batch or a diagnostic came from
(the batch's ``E_source`` indexes it).

This module imports only numpy and OpenCV (no torch), like the algorithms that write the caches,
and of those only the status codes (``workbench.fivepoint_kernels``, a compute kernel).
"""

from __future__ import annotations

import dataclasses
import json
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from workbench.atomic import load_npz_arrays
from workbench.data.folders import SceneData
from workbench.data.snippets import check_snippet_options, snippet_pairs, snippet_targets
from workbench.errors import WorkbenchError
from workbench.fivepoint_kernels import STATUS_OK

__all__ = [
    "E_SOURCES",
    "ESSENTIAL_CACHE_FORMAT",
    "ESSENTIAL_CACHE_VERSION",
    "FLOW_CACHE_FORMAT",
    "FLOW_CACHE_VERSION",
    "essential_cache_path",
    "flow_cache_path",
    "image_size",
    "frame_content",
    "frames_fingerprint",
    "essential_cache_fingerprint",
    "flow_cache_fingerprint",
    "refuse_mismatch",
    "EssentialCache",
    "FlowCache",
    "load_essential_cache",
    "load_flow_cache",
    "check_essential_cache",
    "check_flow_cache",
]

E_SOURCES = ("five-point cache", "five-point on the fly", "ground-truth poses", "none")
"""Where the E of the diagnostics came from (the app and the recording say it)."""

ESSENTIAL_CACHE_FORMAT = "sfmwb-essential"
ESSENTIAL_CACHE_VERSION = 3  # 2: the fingerprint covers the frames' content; 3: E from the originals
FLOW_CACHE_FORMAT = "sfmwb-flow"
FLOW_CACHE_VERSION = 1

ESSENTIAL_KEYS = ("targets", "sources", "E", "R", "t", "inliers", "status", "meta")
FLOW_KEYS = ("targets", "sources", "flow", "meta")


class Settings(Protocol):
    """An algorithm's settings as a cache records them (FivePointConfig, FlowConfig)."""

    def as_dict(self) -> dict: ...


# --------------------------------------------------------------------------------------------
# Names and fingerprints
# --------------------------------------------------------------------------------------------


def essential_cache_path(scene: SceneData | Path, length: int, stride: int) -> Path:
    folder = scene.path if isinstance(scene, SceneData) else Path(scene)
    return folder / f"essential_L{length}_s{stride}.npz"


def flow_cache_path(scene: SceneData | Path, length: int, stride: int) -> Path:
    folder = scene.path if isinstance(scene, SceneData) else Path(scene)
    return folder / f"flow_dis_L{length}_s{stride}.npz"


def image_size(scene: SceneData) -> list[int] | None:
    """(H, W) of the first frame that can be read, or None."""
    for p in scene.image_paths[:3]:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is not None:
            return [int(img.shape[0]), int(img.shape[1])]
    return None


def frame_content(path: Path) -> list[int]:
    """[size in bytes, CRC-32] of a frame file ([-1, 0] when unreadable): cheap (a few ms a
    megabyte) and changes with any edit of the file."""
    try:
        with open(path, "rb") as f:
            crc, size = 0, 0
            while chunk := f.read(1 << 20):
                crc = zlib.crc32(chunk, crc)
                size += len(chunk)
    except OSError:
        return [-1, 0]
    return [size, crc]


def frames_fingerprint(scene: SceneData) -> dict:
    """The part of every per-scene cache's fingerprint that says which frames it was computed
    from: scene name, frame names, each frame's content (frame_content) and the image size."""
    return {
        "scene": scene.name,
        "frames": [p.name for p in scene.image_paths],
        "content": [frame_content(p) for p in scene.image_paths],
        "image_size": image_size(scene),
    }


def essential_cache_fingerprint(scene: SceneData, length: int, stride: int, config: dict | None) -> dict:
    """What a five-point cache must match to be used: frame names and content, image size, K,
    snippet options, settings (`config`: the five-point settings as a dict)."""
    return {
        "format": ESSENTIAL_CACHE_FORMAT,
        "version": ESSENTIAL_CACHE_VERSION,
        **frames_fingerprint(scene),
        "K": np.round(np.asarray(scene.K, dtype=np.float64), 6).tolist(),
        "length": length,
        "stride": stride,
        "config": config,
    }


def flow_cache_fingerprint(scene: SceneData, length: int, stride: int, config: dict | None) -> dict:
    """What a flow cache must match: frame names and content, image size, snippet options, DIS
    settings (`config`: as a dict)."""
    return {
        "format": FLOW_CACHE_FORMAT,
        "version": FLOW_CACHE_VERSION,
        **frames_fingerprint(scene),
        "length": length,
        "stride": stride,
        "config": config,
    }


def refuse_mismatch(
    path: Path, meta: dict, want: dict, fields: Sequence[str], scene: SceneData, rerun: str
) -> None:
    """The fingerprint rule of every per-scene cache: WorkbenchError naming `path` when one of
    `fields` of the stored `meta` differs from `want` (another dataset version or other
    settings), or, those matching, when the frames' content differs (stale: the frames were
    edited since), naming the first changed frame. `rerun`: the command that rebuilds it."""
    differ = [f for f in fields if meta.get(f) != want[f]]
    if not differ and meta.get("content") != want["content"]:
        have = meta.get("content") or []
        changed = [
            scene.image_paths[i].name
            for i, c in enumerate(want["content"])
            if i >= len(have) or list(have[i]) != c
        ]
        more = f" and {len(changed) - 1} more" if len(changed) > 1 else ""
        raise WorkbenchError(
            f"{path}: stale: computed from other frames ({changed[0] if changed else '?'}{more} "
            f"changed since); rerun `{rerun}`"
        )
    if differ:
        raise WorkbenchError(
            f"{path}: written for another version of the dataset or other settings "
            f"({', '.join(differ)} differ from the scene on disk); rerun `{rerun}`"
        )


# --------------------------------------------------------------------------------------------
# The five-point cache
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class EssentialCache:
    """The five-point results of one scene, as read from its cache file.

    targets, sources: (P,) int64; E, R: (P, 3, 3) float64; t: (P, 3); inliers: (P,); status: (P,) int8
    """

    path: Path
    length: int
    stride: int
    num_frames: int
    targets: np.ndarray
    sources: np.ndarray
    E: np.ndarray
    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray
    status: np.ndarray
    meta: dict
    _index: dict = dataclasses.field(repr=False, compare=False, default_factory=dict)

    def __post_init__(self):
        self._index.update(
            {(int(a), int(b)): k for k, (a, b) in enumerate(zip(self.targets, self.sources, strict=True))}
        )

    def __len__(self) -> int:
        return len(self.targets)

    def pair_index(self, target: int, source: int) -> int:
        k = self._index.get((int(target), int(source)))
        if k is None:
            valid = snippet_targets(self.num_frames, self.length, self.stride)
            span = f"targets {valid[0]}..{valid[-1]}" if valid else "no complete snippet"
            raise WorkbenchError(
                f"{self.path}: no pair (target {target}, source {source}); snippets of length {self.length} "
                f"and stride {self.stride} in this {self.num_frames}-frame scene have {span} "
                "(a snippet at the edge of the sequence has no sources there)"
            )
        return k

    def for_snippet(self, target: int, sources: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """-> (E (S, 3, 3) float32, zeros where not usable; E_valid (S,) bool, status == ok)."""
        idx = [self.pair_index(target, s) for s in sources]
        valid = self.status[idx] == STATUS_OK
        E = self.E[idx].astype(np.float32)
        E[~valid] = 0.0
        return E, valid


def load_essential_cache(
    scene: SceneData, length: int, stride: int, config: Settings | None = None
) -> EssentialCache:
    """Read and check a scene's cache. Raises WorkbenchError (naming the file) when it is missing,
    unreadable, or was computed from another version of the dataset (or other settings)."""
    check_snippet_options(length, stride)
    path = essential_cache_path(scene, length, stride)
    if not path.is_file():
        raise WorkbenchError(
            f"{path}: five-point cache missing; run `sfmwb essential {scene.path.parent} "
            f"--length {length} --stride {stride}` first"
        )
    keys = ESSENTIAL_KEYS
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise WorkbenchError(
                    f"{path}: not a five-point cache (arrays {missing} missing); "
                    "rerun `sfmwb essential DATA --force`"
                )
            arrays = {k: z[k] for k in keys}
        meta = json.loads(str(arrays.pop("meta")))
    except WorkbenchError:
        raise
    except Exception as e:  # zipfile/pickle/json errors of a damaged file
        raise WorkbenchError(
            f"{path}: unreadable five-point cache ({e}); rerun `sfmwb essential DATA --force`"
        ) from None
    if meta.get("format") == ESSENTIAL_CACHE_FORMAT and meta.get("version") != ESSENTIAL_CACHE_VERSION:
        raise WorkbenchError(
            f"{path}: written by an older sfmwb (cache version {meta.get('version')}, now "
            f"{ESSENTIAL_CACHE_VERSION}: E from the full-size originals); rebuild it with "
            f"`sfmwb essential {scene.path.parent} --length {length} --stride {stride} --force`"
        )
    want = essential_cache_fingerprint(scene, length, stride, config.as_dict() if config else None)
    fields = ["format", "version", "frames", "image_size", "K", "length", "stride"] + (
        ["config"] if config else []
    )
    refuse_mismatch(path, meta, want, fields, scene, f"sfmwb essential {scene.path.parent} --force")
    P = len(arrays["targets"])
    expected = snippet_pairs(len(scene), length, stride)
    if P != len(expected) or arrays["E"].shape != (P, 3, 3) or arrays["status"].shape != (P,):
        raise WorkbenchError(f"{path}: inconsistent array shapes; rerun `sfmwb essential DATA --force`")
    ok = arrays["status"] == STATUS_OK
    bad = ok & ~np.isfinite(arrays["E"].reshape(P, 9)).all(axis=1)
    if bad.any():  # a usable pair's E must be finite: NaN would reach the loss as a weight
        k = int(np.flatnonzero(bad)[0])
        raise WorkbenchError(
            f"{path}: {int(bad.sum())} pair(s) marked usable hold a non-finite E (first: target "
            f"{int(arrays['targets'][k])}, source {int(arrays['sources'][k])}); rerun `sfmwb essential "
            f"{scene.path.parent} --force`"
        )
    return EssentialCache(path=path, length=length, stride=stride, num_frames=len(scene), meta=meta, **arrays)


def check_essential_cache(
    scene: SceneData, length: int, stride: int, config: Settings | None = None
) -> str | None:
    """None when the scene's cache exists and matches the scene (and `config`, if given);
    otherwise the reason it cannot be used."""
    try:
        load_essential_cache(scene, length, stride, config)
    except WorkbenchError as e:
        return str(e)
    return None


# --------------------------------------------------------------------------------------------
# The DIS flow cache
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FlowCache:
    """The DIS flows of one scene. targets, sources: (P,) int64; flow: (P, H, W, 2) float32."""

    path: Path
    targets: np.ndarray
    sources: np.ndarray
    flow: np.ndarray
    meta: dict

    def for_pair(self, target: int, source: int) -> np.ndarray:
        """(H, W, 2) flow from frame `target` to frame `source`."""
        hit = np.flatnonzero((self.targets == int(target)) & (self.sources == int(source)))
        if not len(hit):
            raise WorkbenchError(
                f"{self.path}: no pair (target {target}, source {source}) (the snippets of "
                f"length {self.meta.get('length')} and stride {self.meta.get('stride')} have none)"
            )
        return self.flow[hit[0]]


def flow_rerun(scene: SceneData, length: int, stride: int) -> str:
    """The command that rebuilds a scene's flow cache."""
    return f"sfmwb flow {scene.path.parent} --length {length} --stride {stride} --force"


def load_flow_cache(scene: SceneData, length: int, stride: int, config: Settings | None = None) -> FlowCache:
    """Read and check a scene's flow cache. WorkbenchError (naming the file) when it is missing,
    unreadable, stale, or of other settings (`config`, when given)."""
    check_snippet_options(length, stride)
    path = flow_cache_path(scene, length, stride)
    rerun = flow_rerun(scene, length, stride)
    if not path.is_file():
        raise WorkbenchError(
            f"{path}: flow cache missing; run `sfmwb flow {scene.path.parent} --length {length} "
            f"--stride {stride}` first"
        )
    arrays = load_npz_arrays(path, FLOW_KEYS, "flow cache", f"; rerun `{rerun}`")
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except ValueError as e:
        raise WorkbenchError(f"{path}: unreadable flow cache ({type(e).__name__}); rerun `{rerun}`") from None
    want = flow_cache_fingerprint(scene, length, stride, config.as_dict() if config else None)
    fields = ["format", "version", "frames", "image_size", "length", "stride"] + (
        ["config"] if config else []
    )
    refuse_mismatch(path, meta, want, fields, scene, rerun)
    P = len(arrays["targets"])
    size = want["image_size"] or [0, 0]
    if P != len(snippet_pairs(len(scene), length, stride)) or arrays["flow"].shape != (
        P,
        size[0],
        size[1],
        2,
    ):
        raise WorkbenchError(f"{path}: inconsistent array shapes; rerun `{rerun}`")
    finite = np.isfinite(arrays["flow"]).reshape(P, -1).all(axis=1)
    if not finite.all():  # DIS writes finite flow everywhere: NaN means a damaged cache
        k = int(np.flatnonzero(~finite)[0])
        raise WorkbenchError(
            f"{path}: {int((~finite).sum())} pair(s) hold non-finite flow (first: target "
            f"{int(arrays['targets'][k])}, source {int(arrays['sources'][k])}); rerun `{rerun}`"
        )
    return FlowCache(path=path, meta=meta, **arrays)


def check_flow_cache(
    scene: SceneData, length: int, stride: int, config: Settings | None = None
) -> str | None:
    """None when the scene's flow cache is usable (for `config`, if given), else why not."""
    try:
        load_flow_cache(scene, length, stride, config)
    except WorkbenchError as e:
        return str(e)
    return None
