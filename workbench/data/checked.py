"""The checks that every input reader applies to what it parsed, in one place.

A reader (``folders``, ``kitti``, ``tum``, ``sevenscenes``, ``oxts``, the snippet files of
``evaluation.predictions``) knows its format; these functions say what is wrong with the
numbers it found, in one line that names the file (and the line of the file, where there is
one): text that is not a number, a wrong count, NaN or infinity, a wrong shape, an empty file, a
pose whose rotation block is not a rotation or whose translation is absurd. A damaged file thus
stops the command that reads it with ``error: <file>:<line>: ...`` (exit status 2) before any
value of it reaches a metric, a cache or a written dataset.

The limits:

- :data:`MAX_TRANSLATION_M`: no camera in these datasets is a million metres from its origin; a
  larger translation is a unit error or a damaged file, and squaring it overflows the metrics.
- :data:`ROTATION_TOLERANCE`: the largest ``|R R^T - I|`` entry of a pose's rotation block
  (and ``|det R - 1|``). Recorded poses drift off orthonormal (7-Scenes' by up to 3e-4, KITTI
  odometry's files, printed to 7 digits, by 2e-7); a block off by more is not a rotation.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.errors import WorkbenchError

__all__ = [
    "MAX_TRANSLATION_M",
    "ROTATION_TOLERANCE",
    "where",
    "read_text_file",
    "parse_numbers",
    "numeric_lines",
    "finite_array",
    "rigid_poses",
    "binary_records",
]

MAX_TRANSLATION_M = 1e6
ROTATION_TOLERANCE = 1e-3


def where(path: str | Path, lineno: int | None = None) -> str:
    """``path`` or ``path:lineno``: how a message names the place it is about."""
    return f"{path}" if lineno is None else f"{path}:{lineno}"


def read_text_file(path: str | Path, what: str = "text file") -> str:
    """The UTF-8 text of `path`, or a WorkbenchError naming it (missing, a folder, binary)."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise WorkbenchError(f"{path}: not a {what} (binary, not UTF-8 text at byte {e.start})") from None
    except IsADirectoryError:
        raise WorkbenchError(f"{path}: is a folder, not a {what}") from None
    except FileNotFoundError:
        raise WorkbenchError(f"{path}: missing") from None
    except OSError as e:
        raise WorkbenchError(f"{path}: cannot read ({e.strerror or e})") from None


def parse_numbers(
    text: str, path: str | Path, what: str, lineno: int | None = None, count: int | None = None
) -> np.ndarray:
    """Whitespace-separated numbers -> (n,) float64, every one finite; `count`: exactly that many.
    WorkbenchError ``path[:lineno]: what: ...`` naming the first word that is not a number, the
    count found, or the first non-finite value."""
    tokens = text.split()
    values = np.empty(len(tokens), dtype=np.float64)
    for k, tok in enumerate(tokens):
        try:
            values[k] = float(tok)
        except ValueError:
            raise WorkbenchError(f"{where(path, lineno)}: {what}: {tok[:40]!r} is not a number") from None
    if count is not None and len(values) != count:
        raise WorkbenchError(f"{where(path, lineno)}: {what}: expected {count} numbers, found {len(values)}")
    return finite_array(values, path, what, lineno=lineno)


def numeric_lines(
    path: str | Path,
    what: str,
    count: int,
    comments: bool = False,
    file_kind: str | None = None,
) -> tuple[np.ndarray, list[int]]:
    """A text file of `count` numbers a line (blank lines skipped; with `comments`, lines that
    start with '#' too) -> ((N, count) float64, the N line numbers, 1-based). WorkbenchError
    naming the file and line for a word that is not a number, a line of another count, a NaN
    or inf; naming the file when it is empty or holds no line of numbers."""
    path = Path(path)
    text = read_text_file(path, file_kind or f"{what} file")
    rows, linenos = [], []
    for lineno, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if not stripped or (comments and stripped.startswith("#")):
            continue
        rows.append(parse_numbers(stripped, path, what, lineno, count))
        linenos.append(lineno)
    if not rows:
        empty = "empty (0 bytes)" if not text else "no line of numbers"
        raise WorkbenchError(f"{path}: {empty}; expected lines of {count} numbers ({what})")
    return np.stack(rows), linenos


def _shape_text(shape: Sequence[int | None]) -> str:
    return "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"


def finite_array(
    values,
    path: str | Path,
    what: str,
    shape: Sequence[int | None] | None = None,
    lineno: int | None = None,
    dtype=np.float64,
) -> np.ndarray:
    """`values` as an array of `dtype` (None: kept as they are, a real type required) whose
    entries are all finite and whose shape matches `shape` (None entries: any size, e.g.
    ``(None, 4)`` for a velodyne scan). WorkbenchError ``path[:lineno]: what ...`` otherwise,
    naming the first non-finite entry."""
    a = np.asarray(values)
    if a.dtype.kind not in "fiub":
        raise WorkbenchError(f"{where(path, lineno)}: {what} must be real numbers, got {a.dtype}")
    if dtype is not None:
        a = a.astype(dtype, copy=False)
    if shape is not None and (
        a.ndim != len(shape) or any(s is not None and n != s for n, s in zip(a.shape, shape, strict=True))
    ):
        raise WorkbenchError(
            f"{where(path, lineno)}: {what} has shape {tuple(a.shape)}, expected {_shape_text(shape)}"
        )
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a)
        if bad.any():
            first = tuple(int(i) for i in np.unravel_index(int(np.flatnonzero(bad)[0]), a.shape))
            index = "" if not first else f" at index {first[0] if len(first) == 1 else first}"
            raise WorkbenchError(
                f"{where(path, lineno)}: {what} holds {int(bad.sum())} non-finite value(s) "
                f"(first: {a[first]}{index})"
            )
    return a


def rigid_poses(
    T: np.ndarray,
    path: str | Path,
    what: str = "pose",
    linenos: Sequence[int] | None = None,
    max_translation: float = MAX_TRANSLATION_M,
    tolerance: float = ROTATION_TOLERANCE,
) -> np.ndarray:
    """Poses (N, 4, 4) or (N, 3, 4) (finite: :func:`finite_array` first) whose rotation blocks
    are rotations within `tolerance` (largest ``|R R^T - I|`` entry and ``|det R - 1|``) and
    whose translations are at most `max_translation` metres long. -> T unchanged.
    WorkbenchError naming the file and the line (``linenos[k]`` of pose k; else the pose's
    index) of the first that is not."""
    T = np.asarray(T, dtype=np.float64)
    R, t = T[:, :3, :3], T[:, :3, 3]

    def at(k: int) -> str:
        if linenos is not None:
            return where(path, linenos[k])
        return f"{path}" if len(T) == 1 else f"{path}: {what} {k}"

    with np.errstate(over="ignore", invalid="ignore"):
        # the largest component, not the norm: the square of 1e300 overflows
        far_m = np.abs(t).max(axis=1) if len(T) else np.zeros(0)
        far = ~(far_m <= max_translation)
        if far.any():
            k = int(np.flatnonzero(far)[0])
            raise WorkbenchError(
                f"{at(k)}: {what} translation component of {far_m[k]:.3g} m is absurd (more than "
                f"{max_translation:.0e} m from the origin; a unit error or a damaged file?)"
            )
        off = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2)) if len(T) else np.zeros(0)
        det = np.linalg.det(R) if len(T) else np.zeros(0)
    bad = ~((off <= tolerance) & (np.abs(det - 1.0) <= tolerance))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise WorkbenchError(
            f"{at(k)}: {what} rotation block is not a rotation (largest |R R^T - I| entry "
            f"{off[k]:.2g}, det {det[k]:.4g}; tolerance {tolerance:g})"
        )
    return T


def binary_records(path: str | Path, record_bytes: int, what: str, record: str = "record") -> int:
    """The number of `record_bytes`-byte records of a binary file (a velodyne scan: 16-byte
    points), at least one. WorkbenchError naming the file when it is missing, a folder, empty,
    or its size is not a whole number of records (truncated)."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise WorkbenchError(f"{path}: {what} missing") from None
    except OSError as e:
        raise WorkbenchError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    if not path.is_file():
        raise WorkbenchError(f"{path}: is a folder, not a {what}")
    if size == 0:
        raise WorkbenchError(f"{path}: {what} is empty (0 bytes)")
    if size % record_bytes:
        raise WorkbenchError(
            f"{path}: {what} of {size} bytes is not a whole number of {record_bytes}-byte {record}s "
            "(truncated?)"
        )
    return size // record_bytes
