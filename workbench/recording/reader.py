"""Reading recordings back: steps, entities, and per entity the arrays at a step or for all steps.

    rec = open_recording("recordings/run.rrd")
    rec.timelines()                      # ['step', 'wall']
    rec.steps()                          # every step that holds data: int64 (N,)
    rec.entities()                       # ['train/loss/total', 'world/target/image/rgb', ...]
    steps, values = rec.scalars(paths.LOSS_TOTAL)              # (N,), (N,) float64
    series = rec.series(paths.TARGET_RGB)                      # all steps, ONE query
    series.steps, series.values[0].shape                      # (M,), (H, W, 3) uint8
    rgb = rec.at(paths.TARGET_RGB, step=10)                     # the array logged at step 10

Each entity is read with one bulk query over all its rows (never one query per step); results
are cached. Values are decoded by archetype: JPEG/PNG images to (H, W, 3) / (H, W) uint8,
encoded depth to (H, W) float32 metres, raw images to their shape, Points3D/Points2D to (N, 3)
/ (N, 2) float32 (colours in ``series.extra['colors']`` as (N, 4) uint8 RGBA), line strips to a
list of (P, 2|3) arrays, Transform3D to (4, 4) float64, Pinhole to K (3, 3) (resolution in
``extra``), Scalars to float, text to str.

A truncated recording (a run killed mid-write, or a file still being written) is read up to its
last complete message: ``rec.truncated`` is then True. A file that is not a recording raises
WorkbenchError.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import WorkbenchError
from workbench.recording import paths
from workbench.recording.colormaps import decode_image

__all__ = ["Series", "Recording", "open_recording"]

_INDEX_NAMES = {"log_time", "log_tick"}  # Rerun's own timelines, not ours
_MESSAGE_HEADER = 16  # bytes before each message payload in an .rrd stream


@dataclass
class Series:
    """All rows of one entity on one timeline. steps: (N,) int64 index values; values: N decoded
    values (arrays, floats, strings); extra: per-row side data (e.g. 'colors', 'resolution')."""

    entity: str
    archetype: str
    steps: np.ndarray
    values: list
    extra: dict[str, list] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.values)

    def at(self, step: int) -> Any:
        """The value logged exactly at `step`. Raises KeyError if there is none."""
        idx = np.nonzero(self.steps == step)[0]
        if not len(idx):
            raise KeyError(
                f"{self.entity}: nothing logged at step {step} (logged at {self.steps.tolist()[:20]}...)"
            )
        return self.values[int(idx[-1])]


def open_recording(path: str | os.PathLike) -> Recording:
    """Open an .rrd file for reading (see the module docstring)."""
    return Recording(path)


class Recording:
    """A recording loaded into memory (a Rerun ChunkStore queried through DataFusion)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.is_file():
            raise WorkbenchError(f"{self.path}: no such recording file")
        if self.path.stat().st_size == 0:
            raise WorkbenchError(f"{self.path}: empty file, not a Rerun recording")
        self.truncated = False
        self._tmpdir: str | None = None
        reader = self._open_reader()
        try:
            recs = reader.recordings()
            self._blueprints = reader.blueprints()
            if not recs:
                raise WorkbenchError(
                    f"{self.path}: holds no recording (only {len(self._blueprints)} blueprint stores)"
                )
            self.application_id = recs[0].application_id
            self.recording_id = recs[0].recording_id
            self._store = reader.stream(store=recs[0]).collect()
        except RuntimeError as e:
            raise WorkbenchError(f"{self.path}: cannot read the recording ({e})") from e
        finally:
            if self._tmpdir:
                shutil.rmtree(self._tmpdir, ignore_errors=True)
        self._schema = self._store.schema()
        self._cache: dict[tuple[str, str | None], Series] = {}

    # -- opening, with recovery of truncated files ---------------------------------------------

    def _open_reader(self):
        from rerun.chunk import RrdReader

        source = self.path
        for _ in range(8):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # "no footer" for files still being written
                    reader = RrdReader(source)
                    reader.recordings()
                return reader
            except (RuntimeError, ValueError, OSError) as e:
                msg = str(e)
                m = re.search(r"payload \(start (\d+), length \d+\) exceeds file size", msg)
                cut = int(m.group(1)) - _MESSAGE_HEADER if m else None
                if cut is None:
                    # a partial message header at the very end
                    m = re.search(r"(?:offset|at byte|position) (\d+)", msg)
                    cut = int(m.group(1)) if m and "header" in msg.lower() else None
                if cut is None or cut <= 0:
                    raise WorkbenchError(f"{self.path}: not a readable Rerun recording ({msg})") from e
                if self._tmpdir is None:
                    self._tmpdir = tempfile.mkdtemp(prefix="sfmwb-rrd-")
                part = Path(self._tmpdir) / "prefix.rrd"
                with open(self.path, "rb") as f:
                    data = f.read(cut)
                part.write_bytes(data)
                source = part
                self.truncated = True
        raise WorkbenchError(
            f"{self.path}: not a readable Rerun recording (could not find a complete prefix)"
        )

    # -- listing --------------------------------------------------------------------------------

    @property
    def has_blueprint(self) -> bool:
        """True if a (default) blueprint is stored in the file."""
        return len(self._blueprints) > 0

    def timelines(self) -> list[str]:
        """Our timelines present in the recording (``step``, ``wall``, ``frame``)."""
        names = [c.name for c in self._schema.index_columns()]
        return [n for n in names if n not in _INDEX_NAMES]

    def entities(self) -> list[str]:
        """Every entity path holding data, without the leading '/', sorted."""
        out = {e.lstrip("/") for e in self._schema.entity_paths()}
        return sorted(e for e in out if e and not e.startswith("__"))

    def components(self, entity: str) -> list[str]:
        """Component names of an entity, e.g. ``['EncodedImage:blob', 'EncodedImage:media_type']``."""
        ent = "/" + entity.lstrip("/")
        return sorted({c.component for c in self._schema.component_columns() if c.entity_path == ent})

    def archetype(self, entity: str) -> str:
        """The archetype of an entity ('EncodedImage', 'Scalars', ...)."""
        comps = self.components(entity)
        if not comps:
            raise KeyError(f"{self.path}: no entity {entity!r}")
        archs = sorted({c.split(":")[0] for c in comps} - {"Clear"})  # a Clear is not the data
        return archs[0] if archs else "Clear"

    def steps(self, timeline: str = paths.STEP, entity: str | None = None) -> np.ndarray:
        """Sorted unique index values at which `entity` (or anything) was logged: (N,) int64."""
        self._check_timeline(timeline)
        contents = None if entity is None else ["/" + entity.lstrip("/")]
        table = self._store.reader(index=timeline, contents=contents).select(timeline).to_arrow_table()
        vals = _index_values(table.column(timeline))
        return np.unique(vals[vals != np.iinfo(np.int64).min])

    def _check_timeline(self, timeline: str) -> None:
        if timeline not in self.timelines():
            raise KeyError(f"{self.path}: no timeline {timeline!r} (has {self.timelines()})")

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self._cache.clear()

    # -- reading -------------------------------------------------------------------------------

    def series(self, entity: str, timeline: str | None = paths.STEP) -> Series:
        """All rows of `entity` on `timeline` (None: its static value), in one bulk query."""
        entity = entity.lstrip("/")
        key = (entity, timeline)
        if key in self._cache:
            return self._cache[key]
        if timeline is not None:
            self._check_timeline(timeline)
        arch = self.archetype(entity)
        ent = "/" + entity
        table = self._store.reader(index=timeline, contents=[ent]).to_arrow_table()
        cols = {
            name.split(":", 1)[1]: table.column(name)
            for name in table.column_names
            if name.startswith(ent + ":")
        }
        if timeline is None:
            steps = np.zeros(table.num_rows, np.int64)
        else:
            steps = _index_values(table.column(timeline))
        series = _decode(entity, arch, steps, cols)
        self._cache[key] = series
        return series

    def at(self, entity: str, step: int, timeline: str = paths.STEP) -> Any:
        """The value of `entity` logged exactly at `step`."""
        return self.series(entity, timeline).at(step)

    def scalars(self, entity: str, timeline: str = paths.STEP) -> tuple[np.ndarray, np.ndarray]:
        """A scalar series: (steps (N,) int64, values (N,) float64)."""
        s = self.series(entity, timeline)
        return s.steps, np.asarray(s.values, np.float64)

    def static(self, entity: str) -> Any:
        """The static value of `entity` (e.g. the run info text)."""
        s = self.series(entity, None)
        if not len(s):
            raise KeyError(f"{self.path}: {entity} has no static value")
        return s.values[-1]


# --------------------------------------------------------------------------------------------
# Decoding
# --------------------------------------------------------------------------------------------


def pa_array(mask: np.ndarray):
    import pyarrow as pa

    return pa.array(mask, type=pa.bool_())


def _index_values(col) -> np.ndarray:
    import pyarrow as pa

    arr = col.combine_chunks() if hasattr(col, "combine_chunks") else col
    if pa.types.is_duration(arr.type) or pa.types.is_timestamp(arr.type):
        arr = arr.cast(pa.int64())
    return arr.fill_null(np.iinfo(np.int64).min).to_numpy(zero_copy_only=False).astype(np.int64)


def _row(col, i: int):
    """The first instance of row i of a component column (a list column), or None."""
    v = col[i]
    if not v.is_valid or len(v.values) == 0:
        return None
    return v.values[0]


def _row_all(col, i: int):
    v = col[i]
    if not v.is_valid:
        return None
    return v.values


def _blob(scalar) -> bytes:
    return scalar.values.to_numpy(zero_copy_only=False).tobytes()


def _decode(entity: str, arch: str, steps: np.ndarray, cols: dict) -> Series:
    # keep the rows where the archetype's main component is present
    main = {
        "EncodedImage": "EncodedImage:blob",
        "EncodedDepthImage": "EncodedDepthImage:blob",
        "Image": "Image:buffer",
        "DepthImage": "DepthImage:buffer",
        "SegmentationImage": "SegmentationImage:buffer",
        "Scalars": "Scalars:scalars",
        "Points3D": "Points3D:positions",
        "Points2D": "Points2D:positions",
        "LineStrips2D": "LineStrips2D:strips",
        "LineStrips3D": "LineStrips3D:strips",
        "Transform3D": None,
        "Pinhole": "Pinhole:image_from_camera",
        "TextDocument": "TextDocument:text",
        "TextLog": "TextLog:text",
        "BarChart": "BarChart:values",
    }.get(arch)
    if main is None and arch != "Transform3D":
        main = next(iter(cols))
    n = len(steps)
    if arch == "Scalars" and main in cols:  # vectorised: long loss curves in one pass
        import pyarrow.compute as pc

        col = cols[main].combine_chunks()
        ok = pc.fill_null(pc.greater(pc.list_value_length(col), 0), False).to_numpy(zero_copy_only=False)
        vals = pc.list_element(col.filter(pa_array(ok)), 0).to_numpy(zero_copy_only=False)
        return Series(entity, arch, steps[ok], [float(v) for v in vals])
    if main is not None and main in cols:
        col = cols[main]
        rows = [i for i in range(n) if col[i].is_valid and len(col[i].values) > 0]
    else:
        rows = [i for i in range(n) if any(c[i].is_valid for c in cols.values())]
    values: list = []
    extra: dict[str, list] = {}

    def put(k, v):
        extra.setdefault(k, []).append(v)

    for i in rows:
        if arch in ("EncodedImage",):
            values.append(decode_image(_blob(_row(cols["EncodedImage:blob"], i))))
        elif arch == "EncodedDepthImage":
            codes = decode_image(_blob(_row(cols["EncodedDepthImage:blob"], i)))
            m = cols.get("EncodedDepthImage:meter")
            meter = float(_row(m, i).as_py()) if m is not None and _row(m, i) is not None else 1.0
            values.append(codes.astype(np.float32) / np.float32(meter))
            put("meter", meter)
        elif arch in ("Image", "DepthImage", "SegmentationImage"):
            values.append(_raw_image(arch, cols, i))
        elif arch == "Scalars":
            values.append(float(_row(cols["Scalars:scalars"], i).as_py()))
        elif arch in ("Points3D", "Points2D"):
            pos = _row_all(cols[f"{arch}:positions"], i)
            d = 3 if arch == "Points3D" else 2
            values.append(_fixed(pos, d, np.float32))
            c = cols.get(f"{arch}:colors")
            if c is not None and _row_all(c, i) is not None:
                put("colors", _rgba(_row_all(c, i)))
        elif arch in ("LineStrips2D", "LineStrips3D"):
            d = 2 if arch == "LineStrips2D" else 3
            strips = _row_all(cols[f"{arch}:strips"], i)
            values.append([_fixed(s.values, d, np.float32) for s in strips])
        elif arch == "Transform3D":
            T = np.eye(4)
            t = cols.get("Transform3D:translation")
            if t is not None and _row(t, i) is not None:
                T[:3, 3] = np.asarray(_row(t, i).as_py(), np.float64)
            m = cols.get("Transform3D:mat3x3")
            if m is not None and _row(m, i) is not None:
                T[:3, :3] = np.asarray(_row(m, i).as_py(), np.float64).reshape(3, 3).T  # column-major
            values.append(T)
        elif arch == "Pinhole":
            K = np.asarray(_row(cols["Pinhole:image_from_camera"], i).as_py(), np.float64).reshape(3, 3).T
            values.append(K)
            r = cols.get("Pinhole:resolution")
            if r is not None and _row(r, i) is not None:
                put("resolution", tuple(int(x) for x in _row(r, i).as_py()))
        elif arch in ("TextDocument", "TextLog"):
            values.append(str(_row(cols[f"{arch}:text"], i).as_py()))
        elif arch == "BarChart":  # -> {"values", "abscissa", "widths"} as float64 arrays (or None)
            bar = {}
            for key in ("values", "abscissa", "widths"):
                c = cols.get(f"BarChart:{key}")
                cell = c[i].as_py() if c is not None and c[i].is_valid else None
                if isinstance(cell, list) and cell and isinstance(cell[0], dict):  # TensorData
                    cell = cell[0]["buffer"]
                bar[key] = None if cell is None else np.asarray(cell, np.float64)
            values.append(bar)
        else:
            values.append({k: (c[i].as_py() if c[i].is_valid else None) for k, c in cols.items()})
    return Series(entity, arch, steps[rows] if rows else np.zeros(0, np.int64), values, extra)


def _fixed(arr, d: int, dtype) -> np.ndarray:
    if arr is None or len(arr) == 0:
        return np.zeros((0, d), dtype)
    flat = arr.flatten().to_numpy(zero_copy_only=False)
    return flat.reshape(-1, d).astype(dtype)


def _rgba(arr) -> np.ndarray:
    """Rerun colours are packed uint32 0xRRGGBBAA -> (N, 4) uint8."""
    u = arr.to_numpy(zero_copy_only=False).astype(np.uint32)
    return np.stack([(u >> 24) & 255, (u >> 16) & 255, (u >> 8) & 255, u & 255], 1).astype(np.uint8)


# Rerun's ChannelDatatype codes -> numpy
_CHANNEL_DTYPES = {6: np.uint8, 7: np.int8, 8: np.uint16, 9: np.int16, 10: np.uint32, 11: np.int32,
                   12: np.uint64, 13: np.int64, 33: np.float16, 34: np.float32, 35: np.float64}  # fmt: skip
_COLOR_CHANNELS = {1: 1, 2: 3, 3: 4, 4: 3, 5: 4}  # ColorModel L, RGB, RGBA, BGR, BGRA


def _raw_image(arch: str, cols: dict, i: int) -> np.ndarray:
    buf = _blob(_row(cols[f"{arch}:buffer"], i))
    fmt = _row(cols[f"{arch}:format"], i).as_py()
    H, W = int(fmt["height"]), int(fmt["width"])
    dtype = _CHANNEL_DTYPES.get(fmt.get("channel_datatype"), np.uint8)
    a = np.frombuffer(buf, dtype)
    ch = _COLOR_CHANNELS.get(fmt.get("color_model"), 1) if arch == "Image" else 1
    return a.reshape(H, W, ch) if ch > 1 else a.reshape(H, W)
