"""The original frames a prepared scene was made from, so the five-point step can run on them.

``sfmwb prepare`` shrinks the source's frames to the training size (and may crop them); both change
K only. An essential matrix in normalised coordinates (``p~_s^T E p~_t = 0`` with ``p~ = K^-1 p``)
does not depend on K, so E computed from the full-size originals with their own K is the E of the
prepared frames too, and SIFT finds 5-10x more matches there: the five-point ATDE on KITTI 07 is
0.013 rad at 1226x370 against 0.076 at 416x128 (docs/results.md, five-point by baseline).

A prepared scene records its originals in ``<scene>/originals.json``::

    {"format": "sfmwb-originals", "version": 1,
     "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],      # intrinsics of the originals, pixels
     "image_size": [H, W],                             # size of every original frame
     "frames": ["/abs/path/of/the/original/of/frame/0", ...]}   # one per prepared frame, in order

The paths are absolute (the dataset may be used from another working directory) and point into
the user's source tree; a moved or deleted source makes :func:`frame_source` refuse
``--size original`` with a message that says how to go on (``--size prepared``).

:func:`frame_source` is what ``sfmwb essential`` reads frames through: the originals, the prepared
frames themselves, or the originals resized to a size the user names, each with its K.

This module imports only numpy and OpenCV (no torch), like the five-point step.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.data.caches import image_size
from workbench.data.folders import SceneData, check_intrinsics, read_image
from workbench.errors import WorkbenchError

__all__ = [
    "ORIGINALS_FILE",
    "ORIGINALS_FORMAT",
    "Originals",
    "FrameSource",
    "parse_size",
    "originals_payload",
    "read_originals",
    "frame_source",
]

ORIGINALS_FILE = "originals.json"
ORIGINALS_FORMAT = "sfmwb-originals"
ORIGINALS_VERSION = 1

_SIZE_RE = re.compile(r"^(\d+)x(\d+)$")


@dataclasses.dataclass(frozen=True)
class Originals:
    """What originals.json says: K (3, 3) and size (H, W) of the originals, one path a frame."""

    path: Path
    K: np.ndarray
    image_size: tuple[int, int]
    frames: tuple[Path, ...]


@dataclasses.dataclass(frozen=True)
class FrameSource:
    """The frames the five-point step reads for one scene: `paths[i]` is frame i, read and (when
    `resize_to` is set) resized to `size` (H, W); K (3, 3) is the intrinsics at that size.
    `kind`: 'original', 'prepared' or 'resized' (originals at a size the user named)."""

    kind: str
    paths: tuple[Path, ...]
    K: np.ndarray
    size: tuple[int, int]
    resize_to: tuple[int, int] | None = None

    def read(self, i: int) -> np.ndarray:
        """Frame i as (H, W, 3) uint8 RGB at `size`; WorkbenchError naming the file if unreadable."""
        from workbench.data.resize import resize_image

        img = read_image(self.paths[i])
        if self.resize_to is not None:
            return resize_image(img, *self.resize_to)
        if img.shape[:2] != self.size:
            raise WorkbenchError(
                f"{self.paths[i]}: image size {img.shape[1]}x{img.shape[0]} differs from the "
                f"{self.size[1]}x{self.size[0]} its scene records"
            )
        return img

    def fingerprint(self) -> dict:
        """What a cache records of the frames E came from (size, K, which frames)."""
        return {
            "kind": self.kind,
            "size": [int(self.size[0]), int(self.size[1])],
            "K": np.round(np.asarray(self.K, dtype=np.float64), 6).tolist(),
        }


def parse_size(text: str) -> str | tuple[int, int]:
    """'original', 'prepared' or 'HxW' (e.g. 370x1226) -> the same word or (H, W); ValueError
    with the reason otherwise (the argparse type of `sfmwb essential --size` wraps it)."""
    text = str(text).strip()
    if text in ("original", "prepared"):
        return text
    m = _SIZE_RE.match(text)
    if not m:
        raise ValueError(f"expected 'original', 'prepared' or HxW such as 370x1226, got {text!r}")
    h, w = int(m.group(1)), int(m.group(2))
    if not (8 <= h <= 16384 and 8 <= w <= 16384):
        raise ValueError(f"each side must be 8..16384 pixels, got {h}x{w}")
    return h, w


def originals_payload(K: np.ndarray, image_size: tuple[int, int], frames: Sequence[Path]) -> str:
    """The text of an originals.json (what `sfmwb prepare` writes beside a scene's frames)."""
    K = np.asarray(K, dtype=np.float64)
    return json.dumps(
        {
            "format": ORIGINALS_FORMAT,
            "version": ORIGINALS_VERSION,
            "K": K.tolist(),
            "image_size": [int(image_size[0]), int(image_size[1])],
            "frames": [os.path.abspath(p) for p in frames],
        },
        indent=1,
    )


def read_originals(scene: SceneData) -> Originals | None:
    """The scene's originals.json, checked (format, K, size, one frame a prepared frame), or None
    when the scene has none (a synthetic world, frames written by hand)."""
    path = scene.path / ORIGINALS_FILE
    if not path.is_file():
        return None
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise WorkbenchError(f"{path}: unreadable ({e}); rerun `sfmwb prepare` or delete it") from None
    if not isinstance(d, dict) or d.get("format") != ORIGINALS_FORMAT:
        raise WorkbenchError(f"{path}: not an originals file (format {ORIGINALS_FORMAT!r} expected)")
    if d.get("version") != ORIGINALS_VERSION:
        raise WorkbenchError(f"{path}: version {d.get('version')!r}, this sfmwb reads {ORIGINALS_VERSION}")
    try:
        K = np.asarray(d["K"], dtype=np.float64)
        size = tuple(int(v) for v in d["image_size"])
        frames = tuple(Path(str(p)) for p in d["frames"])
    except (KeyError, TypeError, ValueError) as e:
        raise WorkbenchError(f"{path}: field missing or malformed ({e})") from None
    if K.shape != (3, 3):
        raise WorkbenchError(f"{path}: K must be 3x3, got shape {K.shape}")
    check_intrinsics(K, path)
    if len(size) != 2 or min(size) < 1:
        raise WorkbenchError(f"{path}: image_size must be [H, W] of positive sizes, got {d['image_size']}")
    if len(frames) != len(scene):
        raise WorkbenchError(
            f"{path}: names {len(frames)} original frames but the scene has {len(scene)}; "
            "rerun `sfmwb prepare ... --force`"
        )
    if not all(p.is_absolute() for p in frames):
        raise WorkbenchError(f"{path}: original frame paths must be absolute")
    return Originals(path=path, K=K, image_size=(size[0], size[1]), frames=frames)


def frame_source(scene: SceneData, size: str | tuple[int, int] = "original") -> FrameSource:
    """The frames to run the five-point step on, at `size`:

    - 'original': the originals of originals.json at their size and K; a scene without that file
      is its own original (the prepared frames, e.g. the synthetic world);
    - 'prepared': the frames as stored, with cam.txt's K;
    - (H, W): the originals resized to H x W, K scaled (the prepared frames where no originals).
    """
    from workbench.data.resize import scaled_K

    prepared_size = tuple(image_size(scene) or (0, 0))
    prepared = FrameSource("prepared", tuple(scene.image_paths), np.asarray(scene.K), prepared_size)
    if size == "prepared":
        return prepared
    originals = read_originals(scene)
    if originals is None:
        base = dataclasses.replace(prepared, kind="original")
    else:
        missing = [p for p in originals.frames if not p.is_file()]
        if missing:
            more = f" and {len(missing) - 1} more" if len(missing) > 1 else ""
            raise WorkbenchError(
                f"{originals.path}: original frame {missing[0]}{more} missing (source moved or "
                "deleted?); pass --size prepared to compute E from the prepared frames"
            )
        base = FrameSource("original", originals.frames, originals.K, originals.image_size)
    if size == "original":
        return base
    h, w = size
    return FrameSource("resized", base.paths, scaled_K(base.K, base.size, (h, w)), (h, w), resize_to=(h, w))
