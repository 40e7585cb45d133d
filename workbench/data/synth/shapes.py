"""Triangle soups, the geometry of the synthetic world (workbench.data.synth.world), and the
models of the objects in it (cars, pedestrians, cyclists), each in its own frame.

A soup holds three vertices per triangle (unshared), each triangle with a material
(workbench.data.synth.textures), a tint and per-vertex texture coordinates in metres fixed to
its object, so that a texture moves with the object.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from workbench.data.synth.textures import MATERIAL_INDEX

__all__ = [
    "Soup",
    "planar_uv",
    "box",
    "ellipsoid",
    "material_soup",
    "random_tint",
    "car_model",
    "person_model",
    "cyclist_model",
]


# --------------------------------------------------------------------------------------------
# Triangle soups
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Soup:
    """Triangles with their shading attributes.

    tris: (T, 3, 3) vertex positions; uv: (T, 3, 2) texture coordinates in metres;
    material: (T,) int; tint: (T, 3) float multiplier of the material's albedo
    """

    tris: np.ndarray
    uv: np.ndarray
    material: np.ndarray
    tint: np.ndarray

    @staticmethod
    def concat(soups: list[Soup]) -> Soup:
        soups = [s for s in soups if len(s.tris)]
        if not soups:
            return Soup(np.zeros((0, 3, 3)), np.zeros((0, 3, 2)), np.zeros(0, np.int64), np.zeros((0, 3)))
        return Soup(
            np.concatenate([s.tris for s in soups]),
            np.concatenate([s.uv for s in soups]),
            np.concatenate([s.material for s in soups]),
            np.concatenate([s.tint for s in soups]),
        )

    def transformed(self, T: np.ndarray) -> Soup:
        """The soup moved by a rigid transform T (4, 4); texture coordinates stay with it."""
        tris = self.tris @ T[:3, :3].T + T[:3, 3]
        return Soup(tris, self.uv, self.material, self.tint)


_BOX_FACES = np.array(
    [  # quads of the unit cube's corner indices (bit 0 = x, bit 1 = y, bit 2 = z)
        [0, 2, 6, 4],
        [1, 5, 7, 3],  # -x, +x
        [0, 4, 5, 1],
        [2, 3, 7, 6],  # -y, +y
        [0, 1, 3, 2],
        [4, 6, 7, 5],  # -z, +z
    ]
)
_CORNERS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], np.float64) - 0.5
# texture-plane axes of the box's 12 triangles (faces -x, +x -> (y, z); -y, +y -> (x, z); -z, +z -> (x, y))
_BOX_UV_AXES = np.array([[1, 2], [1, 2], [0, 2], [0, 2], [0, 1], [0, 1]] * 2)


def planar_uv(tris: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Texture coordinates by projecting each triangle on the local plane its normal faces most.
    tris (T, 3, 3) local positions -> (T, 3, 2)."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    axis = np.argmax(np.abs(n), axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # (T, 2): x-facing -> (y, z) ...
    uv = np.take_along_axis(tris, np.broadcast_to(keep[:, None, :], (len(tris), 3, 2)), axis=2)
    return uv + offset


def box(size, center, material: str, tint, uv_offset) -> Soup:
    """An axis-aligned box in its object's frame. size, center: (3,)."""
    corners = _CORNERS * np.asarray(size, np.float64) + np.asarray(center, np.float64)
    quads = corners[_BOX_FACES]  # (6, 4, 3)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    uv = tris[np.arange(12)[:, None, None], np.arange(3)[None, :, None], _BOX_UV_AXES[:, None, :]]
    return material_soup(tris, uv + np.asarray(uv_offset, np.float64), material, tint)


def ellipsoid(radii, center, material: str, tint, uv_offset, rings: int = 6, segments: int = 10) -> Soup:
    """A faceted ellipsoid (tree crowns)."""
    th = np.linspace(0, np.pi, rings + 1)
    ph = np.linspace(0, 2 * np.pi, segments + 1)
    P = np.stack(
        [
            np.sin(th)[:, None] * np.cos(ph)[None],
            np.sin(th)[:, None] * np.sin(ph)[None],
            np.cos(th)[:, None] * np.ones_like(ph),
        ],
        -1,
    ) * np.asarray(radii) + np.asarray(center)
    a, b, c, d = P[:-1, :-1], P[1:, :-1], P[1:, 1:], P[:-1, 1:]
    tris = np.concatenate(
        [np.stack([a, b, c], 2).reshape(-1, 3, 3), np.stack([a, c, d], 2).reshape(-1, 3, 3)]
    )
    area = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    tris = tris[area > 1e-9]
    return material_soup(tris, planar_uv(tris, np.asarray(uv_offset, np.float64)), material, tint)


def material_soup(tris, uv, material: str, tint) -> Soup:
    """Triangles of one material and one tint: tris (T, 3, 3), uv (T, 3, 2), tint (3,) -> Soup."""
    T = len(tris)
    return Soup(
        np.asarray(tris, np.float64),
        np.asarray(uv, np.float64),
        np.full(T, MATERIAL_INDEX[material], np.int64),
        np.broadcast_to(np.asarray(tint, np.float64), (T, 3)).copy(),
    )


# --------------------------------------------------------------------------------------------
# Object models
# --------------------------------------------------------------------------------------------


def random_tint(rng, spread=0.25) -> np.ndarray:
    """A tint (3,) drawn uniformly within 1 +- spread per channel."""
    return rng.uniform(1 - spread, 1 + spread, 3)


def car_model(rng: np.random.Generator) -> Soup:
    """A car in its own frame: x forward, origin on the ground under its centre. ~4.2 x 1.8 x 1.5 m."""
    L, W = rng.uniform(3.8, 4.6), rng.uniform(1.7, 1.9)
    paint = rng.choice(
        [
            [0.9, 0.15, 0.12],
            [0.15, 0.3, 0.8],
            [0.9, 0.9, 0.9],
            [0.38, 0.38, 0.42],
            [0.9, 0.75, 0.2],
            [0.3, 0.6, 0.3],
        ]
    )
    paint = np.asarray(paint) * 1.3
    off = rng.uniform(0, 10, 2)
    parts = [
        box([L, W, 0.75], [0, 0, 0.3 + 0.375], "car", paint, off),
        box([L * 0.55, W * 0.9, 0.55], [-0.1 * L, 0, 1.05 + 0.275], "glass", [1, 1, 1], off),
        box([L * 0.5, W * 0.92, 0.08], [-0.1 * L, 0, 1.6 + 0.04], "car", paint, off),
    ]
    for x in (0.32 * L, -0.32 * L):
        for y in (0.42 * W, -0.42 * W):
            parts.append(box([0.6, 0.25, 0.6], [x, y, 0.3], "glass", [0.6, 0.6, 0.6], off))
    return Soup.concat(parts)


def person_model(rng: np.random.Generator) -> Soup:
    """A pedestrian: x forward (walking direction), ~0.5 x 0.6 x 1.75 m."""
    off = rng.uniform(0, 10, 2)
    cloth = random_tint(rng, 0.4) * rng.uniform(0.8, 1.4)
    return Soup.concat(
        [
            box([0.3, 0.5, 0.85], [0, 0, 0.425], "cloth", cloth[::-1], off),
            box([0.35, 0.6, 0.65], [0, 0, 1.175], "cloth", cloth, off),
            box([0.25, 0.25, 0.25], [0, 0, 1.63], "bark", [1.6, 1.3, 1.1], off),
        ]
    )


def cyclist_model(rng: np.random.Generator) -> Soup:
    off = rng.uniform(0, 10, 2)
    cloth = random_tint(rng, 0.4)
    return Soup.concat(
        [
            box([1.7, 0.12, 0.7], [0, 0, 0.35], "metal", random_tint(rng), off),
            box([0.45, 0.55, 0.75], [-0.1, 0, 1.2], "cloth", cloth, off),
            box([0.25, 0.25, 0.25], [-0.05, 0, 1.72], "bark", [1.6, 1.3, 1.1], off),
        ]
    )
