"""Procedural materials: tileable textures with mipmaps, sampled in each object's own coordinates.

Every material is a 256x256 RGB tile covering ``256 * texel`` metres, built from several octaves
of periodic value noise plus a pattern (asphalt grain, paving joints, bricks, windows, stripes).
Surfaces carry texture coordinates in metres fixed to their object, so the texture moves with
the object. Sampling is trilinear: bilinear in the two mipmap levels that bracket the pixel's
footprint, blended, so distant surfaces do not alias (aliasing would break photometric matching).
Road markings are drawn analytically (antialiased by the footprint) from road coordinates.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

__all__ = ["MATERIALS", "MATERIAL_INDEX", "TextureAtlas", "build_atlas", "road_markings"]

TILE = 256
LEVELS = 9  # 256 .. 1
# Mipmap level = log2(pixel footprint / texel) + LOD_BIAS: a little blur keeps the finest texture
# at about two pixels, so that bilinear re-sampling of a rendered frame (the photometric warp)
# reproduces it closely.
LOD_BIAS = 0.5


@dataclasses.dataclass(frozen=True)
class Material:
    name: str
    texel: float  # metres per texel at level 0
    reflectance: float  # LiDAR reflectance in [0, 1]


MATERIALS = (
    Material("road", 0.02, 0.25),
    Material("sidewalk", 4.0 / TILE, 0.35),
    Material("curb", 0.01, 0.4),
    Material("grass", 0.02, 0.3),
    Material("brick", 0.01, 0.3),
    Material("plaster", 0.02, 0.45),
    Material("car", 0.01, 0.6),
    Material("glass", 0.01, 0.1),
    Material("bark", 0.01, 0.2),
    Material("foliage", 0.02, 0.3),
    Material("metal", 0.01, 0.7),
    Material("cloth", 0.005, 0.3),
)
MATERIAL_INDEX = {m.name: i for i, m in enumerate(MATERIALS)}


def _value_noise(rng: np.random.Generator, cells: int) -> np.ndarray:
    """Periodic value noise on a TILE x TILE grid with `cells` lattice cells per side, in [0, 1]."""
    lattice = rng.random((cells, cells))
    x = np.arange(TILE) * cells / TILE
    i0 = np.floor(x).astype(int)
    f = x - i0
    f = f * f * (3 - 2 * f)  # smoothstep
    i1 = (i0 + 1) % cells
    # separable: interpolate along x on the (cells, TILE) lattice rows first, then gather rows;
    # the same products and sums as interpolating the four corners per texel, 4x fewer gathers
    rows = lattice[:, i0] * (1 - f)[None, :] + lattice[:, i1] * f[None, :]
    return rows[i0] * (1 - f)[:, None] + rows[i1] * f[:, None]


def _fbm(rng: np.random.Generator, first: int = 4, octaves: int = 6, gain: float = 0.8) -> np.ndarray:
    """Several octaves of value noise, zero mean, unit standard deviation. (TILE, TILE)."""
    total = np.zeros((TILE, TILE))
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        cells = min(first * 2**o, TILE)
        total += amp * (_value_noise(rng, cells) - 0.5)
        norm += amp
        amp *= gain
    total -= total.mean()
    return total / total.std()


def _grid(period_u: float, period_v: float):
    """Texel coordinates (u along columns, v along rows) in units of the given periods."""
    v, u = np.meshgrid(np.arange(TILE) + 0.5, np.arange(TILE) + 0.5, indexing="ij")
    return u / period_u, v / period_v


def _color(base, *layers) -> np.ndarray:
    img = np.broadcast_to(np.asarray(base, dtype=np.float64), (TILE, TILE, 3)).copy()
    for layer in layers:
        img = img + layer[..., None] if layer.ndim == 2 else img + layer
    return np.clip(img, 0.02, 0.98)


def _windows(per_tile: int, width=0.45, height=0.55) -> tuple[np.ndarray, np.ndarray]:
    """A window mask (1 inside glass) and a frame mask for `per_tile` x `per_tile` windows."""
    u, v = _grid(TILE / per_tile, TILE / per_tile)
    fu, fv = u % 1.0, v % 1.0
    glass = (np.abs(fu - 0.5) < width / 2) & (np.abs(fv - 0.45) < height / 2)
    frame = (np.abs(fu - 0.5) < width / 2 + 0.04) & (np.abs(fv - 0.45) < height / 2 + 0.04) & ~glass
    return glass, frame


def _make_tile(name: str, rng: np.random.Generator) -> np.ndarray:
    n1, n2, n3 = _fbm(rng), _fbm(rng, first=16, octaves=4), _fbm(rng, first=2, octaves=3)
    if name == "road":
        patches = 0.05 * np.tanh(3 * _fbm(rng, first=2, octaves=2))  # repaired patches
        return _color([0.36, 0.36, 0.37], 0.09 * n1, 0.05 * n2, patches)
    if name == "sidewalk":
        u, v = _grid(TILE / 8, TILE / 8)  # 8 x 8 slabs of 0.5 m per tile
        joint = (np.minimum(u % 1, 1 - u % 1) < 0.04) | (np.minimum(v % 1, 1 - v % 1) < 0.04)
        slab = rng.random((8, 8))[(v.astype(int)) % 8, (u.astype(int)) % 8] - 0.5
        img = _color([0.62, 0.58, 0.52], 0.08 * n1, 0.04 * n2, 0.2 * slab)
        img[joint] *= 0.55
        return img
    if name == "curb":
        return _color([0.7, 0.7, 0.68], 0.1 * n1, 0.05 * n2)
    if name == "grass":
        return _color([0.25, 0.42, 0.16], (0.12 * n1)[..., None] * [0.6, 1.0, 0.4], 0.06 * n2)
    if name == "brick":
        # bricks 0.256 x 0.08 m (10 x 32 per 2.56 m tile), every other course shifted by half,
        # one window per tile
        u, v = _grid(TILE / 10, TILE / 32)
        row = v.astype(int)
        uu = u + 0.5 * (row % 2)
        col = uu.astype(int)
        mortar = (np.minimum(uu % 1, 1 - uu % 1) < 0.05) | (np.minimum(v % 1, 1 - v % 1) < 0.12)
        tone = rng.random((32, 21))[row % 32, col % 21] - 0.5
        img = _color([0.55, 0.27, 0.2], 0.25 * tone, 0.04 * n2, 0.1 * n1)
        img[mortar] = np.clip(0.75 + 0.05 * n2[mortar, None], 0, 1)
        glass, frame = _windows(1)
        img[glass] = np.clip(np.array([0.18, 0.22, 0.3]) + 0.08 * n1[glass, None] * [1, 1, 1.2], 0.02, 0.98)
        img[frame] = np.clip(0.85 + 0.04 * n2[frame, None], 0, 1)
        return img
    if name == "plaster":
        base = rng.choice([[0.8, 0.74, 0.6], [0.7, 0.72, 0.76], [0.82, 0.66, 0.52]])
        img = _color(base, 0.1 * n1, 0.04 * n2, 0.05 * n3)
        glass, frame = _windows(2, width=0.4, height=0.5)
        img[glass] = np.clip(np.array([0.15, 0.2, 0.28]) + 0.08 * n1[glass, None], 0.02, 0.98)
        img[frame] = np.clip(0.3 + 0.05 * n2[frame, None], 0, 1)
        return img
    if name == "car":
        u, v = _grid(TILE / 8, TILE / 8)
        stripes = 0.08 * np.sign(np.sin(2 * np.pi * v))  # bands fixed to the body
        return _color([0.7, 0.7, 0.7], 0.1 * n1, 0.05 * n2, stripes)
    if name == "glass":
        return _color([0.14, 0.16, 0.2], 0.06 * n1, 0.03 * n2)
    if name == "bark":
        u, v = _grid(TILE / 24, TILE)
        streaks = 0.1 * np.sin(2 * np.pi * u + 3 * n3)
        return _color([0.35, 0.25, 0.16], 0.08 * n1, streaks)
    if name == "foliage":
        return _color([0.22, 0.4, 0.14], (0.14 * n1)[..., None] * [0.7, 1.0, 0.5], 0.06 * n2)
    if name == "metal":
        return _color([0.5, 0.52, 0.55], 0.08 * n1, 0.04 * n2)
    if name == "cloth":
        u, v = _grid(TILE / 16, TILE / 16)
        check = 0.18 * np.sign(np.sin(np.pi * u) * np.sin(np.pi * v))
        return _color([0.5, 0.5, 0.5], check, 0.08 * n1, 0.04 * n2)
    raise ValueError(f"unknown material {name!r}")


def _downsample(tile: np.ndarray) -> np.ndarray:
    return 0.25 * (tile[0::2, 0::2] + tile[1::2, 0::2] + tile[0::2, 1::2] + tile[1::2, 1::2])


@dataclasses.dataclass(frozen=True)
class TextureAtlas:
    """All materials' mipmap chains in one array, laid out for one gather per lookup.

    quads: (sum over materials and levels of size_l^2, 12) uint8: for each texel (y, x) the RGB
        of (y, x), (y, x+1), (y+1, x), (y+1, x+1), wrapping, so a bilinear lookup is one row
    offsets: (M, LEVELS) int64 start of each (material, level) tile in `quads`
    texel: (M,) float32 metres per texel at level 0
    """

    quads: np.ndarray
    offsets: np.ndarray
    texel: np.ndarray

    def _bilinear(self, base: np.ndarray, size: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """One bilinear lookup per point at the given tiles. -> (3, N) float32 in [0, 255]."""
        x = u - np.float32(0.5)
        y = v - np.float32(0.5)
        x0 = np.floor(x)
        y0 = np.floor(y)
        wx = x - x0
        wy = y - y0
        mask = size - 1  # sizes are powers of two: & wraps like a modulo
        ix = x0.astype(np.int64) & mask
        iy = y0.astype(np.int64) & mask
        q = np.take(self.quads, base + iy * size + ix, axis=0)  # (N, 12)
        # channel-major from here: contiguous rows are several times faster than (N, 3) slices
        q = np.ascontiguousarray(q.T).astype(np.float32).reshape(4, 3, -1)
        top = q[0] + (q[1] - q[0]) * wx
        bot = q[2] + (q[3] - q[2]) * wx
        return top + (bot - top) * wy

    def sample(self, mat: np.ndarray, uv: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        """Trilinear lookup. mat (N,) material index, uv (2, N) metres, footprint (N,) metres
        covered by one pixel -> (3, N) float32 RGB albedo in [0, 1] (channel-major)."""
        texel = self.texel[mat]
        lod = np.clip(np.log2(np.maximum(footprint / texel, 1e-9)) + LOD_BIAS, 0.0, LEVELS - 1.0)
        l0 = np.minimum(lod.astype(np.int64), LEVELS - 2)
        frac = (lod - l0).astype(np.float32)
        out = None
        for level, weight in ((l0, 1.0 - frac), (l0 + 1, frac)):
            inv = 1.0 / (texel * (1 << level).astype(np.float32))
            size = TILE >> level
            s = self._bilinear(self.offsets[mat, level], size, uv[0] * inv, uv[1] * inv) * weight
            out = s if out is None else out + s
        return out * np.float32(1.0 / 255.0)


def _mip_quads(tile: np.ndarray) -> list[np.ndarray]:
    """The (size^2, 12) quad rows (see TextureAtlas) of every mipmap level of `tile`, finest first."""
    out = []
    for level in range(LEVELS):
        q = np.round(np.clip(tile, 0, 1) * 255).astype(np.uint8)
        right = np.roll(q, -1, axis=1)
        quad = np.concatenate([q, right, np.roll(q, -1, axis=0), np.roll(right, -1, axis=0)], axis=2)
        out.append(quad.reshape(-1, 12))
        if level < LEVELS - 1:
            tile = _downsample(tile)
    return out


def _material_quads(seed: int, m: int) -> list[np.ndarray]:
    return _mip_quads(_make_tile(MATERIALS[m].name, np.random.default_rng([seed, 7919, m])))


@functools.lru_cache(maxsize=4)
def build_atlas(seed: int) -> TextureAtlas:
    """Every material's tile and mipmaps, drawn from `seed` (the same seed gives the same atlas;
    cached, read-only)."""
    from concurrent.futures import ThreadPoolExecutor

    # each material draws from its own generator, so building them in threads (numpy releases
    # the GIL in the array work) gives the same bytes as building them one after the other
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="synth-atlas") as pool:
        per_material = list(pool.map(lambda m: _material_quads(seed, m), range(len(MATERIALS))))
    chunks, offsets, pos = [], np.zeros((len(MATERIALS), LEVELS), np.int64), 0
    for m, levels in enumerate(per_material):
        for level, quad in enumerate(levels):
            offsets[m, level] = pos
            chunks.append(quad)
            pos += len(quad)
    texel = np.array([m.texel for m in MATERIALS], np.float32)
    quads = np.ascontiguousarray(np.concatenate(chunks))
    for a in (quads, offsets, texel):
        a.flags.writeable = False
    return TextureAtlas(quads, offsets, texel)


# Road markings, in road coordinates (s along the road, d to the left of the centre line), metres.
_LINE_HALF = 0.075
# Lines every 3.5 m across the road (lane width) up to +-7 m: dashed (3 m of every 9 m)
# inside, solid at the edges of the four lanes.
_LINE_SPACING = 3.5
_EDGE = 7.0
_DASH, _PERIOD = 3.0, 9.0


def road_markings(s: np.ndarray, d: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Coverage in [0, 1] of white paint at road coordinates. s, d, footprint: (N,) -> (N,).

    Antialiased: the edge of a line is smoothed over one pixel footprint. Lines are far apart
    compared with their width, so only the nearest one matters at each point."""
    fp = np.maximum(footprint, np.float32(1e-4))
    d0 = np.clip(np.round(d / _LINE_SPACING) * _LINE_SPACING, -_EDGE, _EDGE)
    cover = np.clip((_LINE_HALF - np.abs(d - d0)) / fp + 0.5, 0.0, 1.0)
    dashed = np.abs(d0) < _EDGE - 0.1
    phase = np.mod(s, _PERIOD)
    along = np.clip((_DASH / 2 - np.abs(phase - _DASH / 2)) / fp + 0.5, 0.0, 1.0)
    return np.where(dashed, cover * along, cover)
