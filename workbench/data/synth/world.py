"""Scene layout: a curved road, what stands beside it, what moves on it, and the ego camera's path.

World frame (internal): x, y on the ground, z up, metres. The road is a centre line with gently
varying curvature; a place on it is (s, d, z): arc length s, lateral offset d (positive to the
left), height z. Cross-section, from the centre out on each side:

    |d| 0 .. 7    four lanes (3.5 m), markings at 0 (dashed), +-3.5 (dashed), +-7 (solid)
    |d| 7 .. 9    parking strip (road surface), parked cars at +-8
    |d| 9 .. 12   sidewalk, 0.15 m curb; poles at +-9.5, trees at +-10.8
    |d| 12 ..     building facades (varying setback, gaps), ground beyond

The ego camera drives in the lane at d = -1.75 (driving on the right), 1.65 m high, looking
along the road. Geometry is stored as triangle soups (workbench.data.synth.shapes, which also
holds the models of the cars and people placed here).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from workbench.data.synth.shapes import (
    Soup,
    box,
    car_model,
    cyclist_model,
    ellipsoid,
    material_soup,
    person_model,
    random_tint,
)

__all__ = [
    "CAMERA_HEIGHT",
    "EGO_LANE",
    "Road",
    "MovingObject",
    "MOTION_KINDS",
    "mix_order",
    "SceneLayout",
    "build_scene",
    "road_frame",
]

CAMERA_HEIGHT = 1.65
EGO_LANE = -1.75
ROAD_HALF = 9.0
SIDEWALK_OUT = 12.0
CURB = 0.15


# --------------------------------------------------------------------------------------------
# The road
# --------------------------------------------------------------------------------------------


class Road:
    """A centre line sampled every `step` metres, with heading from a smooth curvature profile."""

    def __init__(self, rng: np.random.Generator, s_min: float, s_max: float, step: float = 1.0):
        self.s = np.arange(s_min, s_max + step, step)
        # curvature: two slow sinusoids, radius of curvature at least about 120 m
        k = np.zeros_like(self.s)
        for _ in range(2):
            amp = rng.uniform(0.0, 1.0 / 250.0)
            period = rng.uniform(80.0, 250.0)
            k += amp * np.sin(2 * np.pi * self.s / period + rng.uniform(0, 2 * np.pi))
        heading = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * np.diff(self.s))])
        heading -= np.interp(0.0, self.s, heading)
        self.heading = heading
        mid = 0.5 * (heading[1:] + heading[:-1])
        steps = np.stack([np.cos(mid), np.sin(mid)], -1) * np.diff(self.s)[:, None]
        xy = np.concatenate([[[0.0, 0.0]], np.cumsum(steps, 0)])
        xy -= np.array([np.interp(0.0, self.s, xy[:, 0]), np.interp(0.0, self.s, xy[:, 1])])
        self.xy = xy

    def at(self, s: np.ndarray, d: np.ndarray, z: np.ndarray | float = 0.0) -> np.ndarray:
        """World points of road coordinates. s, d: (...) -> (..., 3)."""
        s = np.asarray(s, np.float64)
        d = np.broadcast_to(np.asarray(d, np.float64), s.shape)
        h = np.interp(s, self.s, self.heading)
        x = np.interp(s, self.s, self.xy[:, 0]) - d * np.sin(h)
        y = np.interp(s, self.s, self.xy[:, 1]) + d * np.cos(h)
        return np.stack([x, y, np.broadcast_to(np.asarray(z, np.float64), s.shape)], -1)

    def heading_at(self, s) -> np.ndarray:
        return np.interp(np.asarray(s, np.float64), self.s, self.heading)

    def strip(self, d0: float, d1: float, z0: float, z1: float, material: str, tint=(1.0, 1.0, 1.0)) -> Soup:
        """A band along the road between (d0, z0) and (d1, z1); texture coordinates (s, d) for a
        horizontal band, (s, z) for a vertical one."""
        s = self.s
        a0, a1 = self.at(s[:-1], d0, z0), self.at(s[1:], d0, z0)
        b0, b1 = self.at(s[:-1], d1, z1), self.at(s[1:], d1, z1)
        tris = np.concatenate([np.stack([a0, a1, b1], 1), np.stack([a0, b1, b0], 1)])
        vertical = d0 == d1
        c0 = z0 if vertical else d0
        c1 = z1 if vertical else d1
        uva = np.stack([s[:-1], np.full(len(s) - 1, c0)], -1)
        uvb = np.stack([s[1:], np.full(len(s) - 1, c0)], -1)
        uvc = np.stack([s[1:], np.full(len(s) - 1, c1)], -1)
        uvd = np.stack([s[:-1], np.full(len(s) - 1, c1)], -1)
        uv = np.concatenate([np.stack([uva, uvb, uvc], 1), np.stack([uva, uvc, uvd], 1)])
        return material_soup(tris, uv, material, tint)


def road_frame(road: Road, s, d, z, yaw) -> np.ndarray:
    """Object-to-world transforms of objects standing at road coordinates (s, d, z), x axis along
    the road heading turned by `yaw` (radians, to the left). Each (N,) -> (N, 4, 4)."""
    s = np.atleast_1d(np.asarray(s, np.float64))
    pos = road.at(s, np.broadcast_to(d, s.shape), np.broadcast_to(z, s.shape))
    h = road.heading_at(s) + np.broadcast_to(yaw, s.shape)
    T = np.tile(np.eye(4), (len(s), 1, 1))
    c, sn = np.cos(h), np.sin(h)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -sn, sn, c
    T[:, :3, 3] = pos
    return T


# --------------------------------------------------------------------------------------------
# Moving objects and the ego path
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class MovingObject:
    """An independently moving object. poses: (N, 4, 4) object-to-world at each frame."""

    kind: str
    soup: Soup
    poses: np.ndarray


def _smooth_noise(
    rng: np.random.Generator, n: int, terms: int = 3, period=(20.0, 60.0), at=None
) -> np.ndarray:
    """A smooth zero-mean signal of unit-ish amplitude over frames 0..n-1, or at the positions
    `at` if given. (n,) or at.shape."""
    t = np.arange(n, dtype=np.float64) if at is None else np.asarray(at, np.float64)
    out = np.zeros(t.shape)
    for _ in range(terms):
        out += np.sin(2 * np.pi * t / rng.uniform(*period) + rng.uniform(0, 2 * np.pi))
    return out / terms


def ego_speed(rng: np.random.Generator, n: int) -> np.ndarray:
    """Metres travelled from frame i to i+1, (n - 1,): around 1 m/frame, varying, with a
    stretch standing still (zero exactly) in most scenes of 40 frames or more."""
    v = rng.uniform(0.8, 1.1) + 0.25 * _smooth_noise(rng, n - 1)
    if n >= 40 and rng.random() < 0.75:
        length = int(rng.integers(5, 12))
        ramp = 6
        start = int(rng.integers(ramp, max(ramp + 1, n - 1 - length - ramp)))
        g = np.ones(n - 1)
        t = np.arange(n - 1, dtype=np.float64)
        down = np.clip((start - t) / ramp, 0, 1)
        up = np.clip((t - (start + length)) / ramp, 0, 1)
        g = np.maximum(down, up)
        g = g * g * (3 - 2 * g)
        v = v * g
    return np.clip(v, 0.0, 1.3)


@dataclasses.dataclass
class SceneLayout:
    """A whole scene: static geometry, moving objects, ego camera poses (internal world frame)."""

    road: Road
    static: Soup
    moving: list[MovingObject]
    T_world_cam: np.ndarray  # (N, 4, 4) camera-to-world, camera x right, y down, z forward


def _cam_rotation(yaw: np.ndarray) -> np.ndarray:
    """Camera-to-world rotations of a level camera looking along heading `yaw`. (N,) -> (N, 3, 3)."""
    c, s = np.cos(yaw), np.sin(yaw)
    z = np.stack([c, s, np.zeros_like(c)], -1)  # forward
    x = np.stack([s, -c, np.zeros_like(c)], -1)  # right
    y = np.broadcast_to([0.0, 0.0, -1.0], x.shape)  # down
    return np.stack([x, y, z], -1)


MOTION_KINDS = ("along", "ahead", "oncoming", "pedestrian", "crossing", "lane-change")
"""The kinds of moving object (``sfmwb synth --motion-mix KIND=COUNT,...``):

- ``along``: a car driving the ego direction in the outer lane, overtaking or overtaken;
- ``ahead``: a car ahead in the ego lane, never caught up (it moves with the camera: image
  motion like that of a point at infinity, where monocular depth gets "holes");
- ``oncoming``: a car in one of the two oncoming lanes;
- ``pedestrian``: a pedestrian or (every second one) a cyclist crossing the road ahead;
- ``crossing``: a car crossing the road at an intersection ahead (a side street cut through
  the buildings);
- ``lane-change``: a car ahead changing between the outer and the ego-direction inner lane.

Under forward ego motion the first three move (nearly) along the epipolar lines; the last three
cross them much of the time (a crossing car near the horizon at the side of the image moves along
its line; the ground truth in epipolar/ classifies each object per frame).

The default world (no mix) cycles along / oncoming / pedestrian, every second ``along`` being an
``ahead`` car and every second pedestrian a cyclist."""

DEFAULT_ROTATION = ("along", "oncoming", "pedestrian")


def _car_along(rng, road: Road, s_ego: np.ndarray, in_ego_lane: bool) -> MovingObject:
    """Same direction, outer lane (or ahead in the ego lane), level with the camera about 10 m
    ahead at a random moment."""
    n = len(s_ego)
    t = np.arange(n, dtype=np.float64)
    lane = EGO_LANE if in_ego_lane else -5.25
    v = rng.uniform(1.3, 1.9) if lane == EGO_LANE else rng.uniform(0.5, 1.9)
    tm = rng.uniform(0.2, 0.6) * (n - 1)
    ahead = rng.uniform(7, 14)
    s = np.interp(tm, t, s_ego) + ahead + v * (t - tm) + 0.8 * _smooth_noise(rng, n)
    if lane == EGO_LANE:  # never caught up: stay ahead of the camera
        s = np.maximum(s, s_ego + 6.0)
    d = lane + 0.25 * _smooth_noise(rng, n)
    yaw = np.arctan2(np.gradient(d), np.maximum(np.gradient(s), 1e-3))
    soup = car_model(rng)
    return MovingObject("ahead" if in_ego_lane else "along", soup, road_frame(road, s, d, 0.0, yaw))


def _car_oncoming(rng, road: Road, s_ego: np.ndarray, inner: bool) -> MovingObject:
    n = len(s_ego)
    t = np.arange(n, dtype=np.float64)
    lane = 1.75 if inner else 5.25
    v = rng.uniform(0.8, 1.5)
    tm = rng.uniform(0.5, 0.9) * (n - 1)
    s = np.interp(tm, t, s_ego) + 3.0 - v * (t - tm) + 0.5 * _smooth_noise(rng, n)
    d = lane + 0.25 * _smooth_noise(rng, n)
    yaw = np.pi + np.arctan2(-np.gradient(d), np.maximum(-np.gradient(s), 1e-3))
    soup = car_model(rng)
    return MovingObject("oncoming", soup, road_frame(road, s, d, 0.0, yaw))


def _walker(rng, road: Road, s_ego: np.ndarray, cyclist: bool) -> MovingObject:
    """Crosses the centre line at frame tm, 12-20 m ahead of the camera then. Walking to the
    left it is past the ego lane before the camera arrives; walking to the right it must have
    cleared the ego lane (d < -3.5) by the time the camera (at most 1.3 m/frame) can reach it,
    so it starts far enough ahead."""
    n = len(s_ego)
    t = np.arange(n, dtype=np.float64)
    v = rng.uniform(0.3, 0.5) if cyclist else rng.uniform(0.15, 0.3)
    direction = rng.choice([-1.0, 1.0])
    tm = rng.uniform(0.2, 0.7) * (n - 1)
    ahead = rng.uniform(12, 20)
    if direction < 0:
        ahead = max(ahead, 1.3 * 4.5 / v)
    s0 = np.interp(tm, t, s_ego) + ahead
    d = direction * v * (t - tm)
    s = s0 + 0.3 * _smooth_noise(rng, n)
    yaw = np.full(n, direction * np.pi / 2)
    soup = cyclist_model(rng) if cyclist else person_model(rng)
    return MovingObject("pedestrian", soup, road_frame(road, s, d, 0.0, yaw))


SIDE_STREET_WIDTH = 12.0  # metres of road surface across the main road at an intersection


def _car_crossing(rng, road: Road, s_ego: np.ndarray) -> tuple[MovingObject, float]:
    """A car on a side street crossing the road ahead: it passes the centre line at frame tm,
    10-25 m ahead of the camera then, at 0.6-1.4 m/frame, and at least far enough ahead that it
    is 6 m clear of the centre line before the camera (at most 1.3 m/frame) can get there.
    Returns the object and the arc length of the intersection (the static world leaves a gap
    there)."""
    n = len(s_ego)
    t = np.arange(n, dtype=np.float64)
    v = rng.uniform(0.6, 1.4)
    direction = rng.choice([-1.0, 1.0])
    tm = rng.uniform(0.2, 0.7) * (n - 1)
    ahead = max(rng.uniform(10, 25), 1.3 * 6.0 / v)
    s_c = float(np.interp(tm, t, s_ego) + ahead)
    lane = -direction * 1.75  # drives on the right of the side street
    d = direction * v * (t - tm)
    s = np.full(n, s_c + lane)
    yaw = np.full(n, direction * np.pi / 2)
    soup = car_model(rng)
    return MovingObject("crossing", soup, road_frame(road, s, d, 0.0, yaw)), s_c


def _car_lane_change(rng, road: Road, s_ego: np.ndarray) -> MovingObject:
    """A car ahead in the ego direction that moves from the outer lane to the inner one (or
    back) over 10-20 frames, 8-20 m ahead of the camera while it does; it drives a little
    faster than the camera so that it stays ahead."""
    n = len(s_ego)
    t = np.arange(n, dtype=np.float64)
    v = rng.uniform(1.2, 1.6)
    tm = rng.uniform(0.2, 0.7) * (n - 1)
    duration = rng.uniform(10, 20)
    ahead = rng.uniform(8, 20)
    s = np.interp(tm, t, s_ego) + ahead + v * (t - tm)
    s = np.maximum(s, s_ego + 8.0)
    g = np.clip((t - tm) / duration + 0.5, 0.0, 1.0)
    g = g * g * (3 - 2 * g)
    d0, d1 = (-5.25, EGO_LANE) if rng.random() < 0.5 else (EGO_LANE, -5.25)
    d = d0 + (d1 - d0) * g
    yaw = np.arctan2(np.gradient(d), np.maximum(np.gradient(s), 1e-3))
    soup = car_model(rng)
    return MovingObject("lane-change", soup, road_frame(road, s, d, 0.0, yaw))


def _moving_objects(rng, road: Road, s_ego: np.ndarray, count: int) -> list[MovingObject]:
    """The default world's movers: along / oncoming / pedestrian in rotation."""
    out = []
    for k in range(count):
        kind = DEFAULT_ROTATION[k % 3]
        second = (k // 3) % 2 == 1
        if kind == "along":
            out.append(_car_along(rng, road, s_ego, in_ego_lane=second))
        elif kind == "oncoming":
            out.append(_car_oncoming(rng, road, s_ego, inner=not second))
        else:
            out.append(_walker(rng, road, s_ego, cyclist=second))
    return out


def mix_order(mix: dict[str, int]) -> list[str]:
    """The kinds of a motion mix in the order their objects get ids: round robin over the kinds
    in MOTION_KINDS order, so that every kind gets low ids. {kind: count} -> [kind, ...]."""
    left = {k: int(mix.get(k, 0)) for k in MOTION_KINDS}
    order = []
    while any(left.values()):
        for k in MOTION_KINDS:
            if left[k] > 0:
                order.append(k)
                left[k] -= 1
    return order


def _mixed_objects(
    rng, road: Road, s_ego: np.ndarray, mix: dict[str, int]
) -> tuple[list[MovingObject], list[float]]:
    """Movers of a motion mix (see MOTION_KINDS) and the arc lengths of the intersections."""
    out, intersections = [], []
    seen: dict[str, int] = {}
    for kind in mix_order(mix):
        second = seen.get(kind, 0) % 2 == 1
        seen[kind] = seen.get(kind, 0) + 1
        if kind in ("along", "ahead"):
            out.append(_car_along(rng, road, s_ego, in_ego_lane=kind == "ahead"))
        elif kind == "oncoming":
            out.append(_car_oncoming(rng, road, s_ego, inner=not second))
        elif kind == "pedestrian":
            out.append(_walker(rng, road, s_ego, cyclist=second))
        elif kind == "crossing":
            obj, s_c = _car_crossing(rng, road, s_ego)
            out.append(obj)
            intersections.append(s_c)
        else:
            out.append(_car_lane_change(rng, road, s_ego))
    return out, intersections


def _side_streets(road: Road, intersections: list[float]) -> list[Soup]:
    """Road surface of each side street on both sides beyond the main road (whose own surface
    covers the middle): thin slabs level with the sidewalks."""
    parts = []
    far = SIDEWALK_OUT + 48.0
    for s_c in intersections:
        T = road_frame(road, s_c, 0.0, 0.0, 0.0)[0]
        for side in (-1.0, 1.0):
            centre = [0.0, side * (ROAD_HALF + far) / 2, CURB + 0.01]
            slab = box([SIDE_STREET_WIDTH, far - ROAD_HALF, 0.02], centre, "road", [1, 1, 1], [0.0, 0.0])
            parts.append(slab.transformed(T))
    return parts


def _in_gap(s_lo: float, s_hi: float, gaps: list[float]) -> bool:
    """Whether [s_lo, s_hi] overlaps an intersection (its side street plus 2 m either side)."""
    half = SIDE_STREET_WIDTH / 2 + 2.0
    return any(s_lo < g + half and s_hi > g - half for g in gaps)


def _static_objects(rng, road: Road, s0: float, s1: float, gaps: list[float] = ()) -> list[Soup]:
    """Buildings, parked cars, poles and trees on both sides; nothing is placed across an
    intersection in `gaps` (arc lengths), and the random draws are the same with or without."""
    parts = []
    for side in (-1.0, 1.0):
        # buildings, with gaps and varying setback
        s = s0
        while s < s1:
            width = rng.uniform(8, 22)
            if rng.random() < 0.25:
                s += rng.uniform(4, 12)
                continue
            setback = rng.uniform(0, 5)
            depth, height = rng.uniform(8, 14), rng.uniform(5, 18)
            sc = s + width / 2
            d = side * (SIDEWALK_OUT + setback + depth / 2)
            material = "brick" if rng.random() < 0.5 else "plaster"
            tint = random_tint(rng, 0.2)
            soup = box([width, depth, height], [0, 0, height / 2], material, tint, rng.uniform(0, 10, 2))
            if not _in_gap(s, s + width, gaps):
                parts.append(soup.transformed(road_frame(road, sc, d, CURB, 0.0)[0]))
            s += width + rng.uniform(0, 1.5)
        # parked cars
        s = s0 + rng.uniform(0, 8)
        while s < s1:
            if rng.random() < 0.55:
                yaw = 0.0 if side < 0 else np.pi
                T = road_frame(
                    road, s, side * 8.0 + rng.uniform(-0.2, 0.2), 0.0, yaw + rng.uniform(-0.05, 0.05)
                )[0]
                car = car_model(rng)
                if not _in_gap(s - 2.5, s + 2.5, gaps):
                    parts.append(car.transformed(T))
            s += rng.uniform(5.5, 9)
        # poles
        s = s0 + rng.uniform(0, 20)
        while s < s1:
            T = road_frame(road, s, side * 9.5, CURB, 0.0)[0]
            pole = Soup.concat(
                [
                    box(
                        [0.18, 0.18, 6.0], [0, 0, 3.0], "metal", random_tint(rng, 0.1), rng.uniform(0, 10, 2)
                    ),
                    box(
                        [0.12, 1.6, 0.12],
                        [0, -side * 0.8, 5.9],
                        "metal",
                        random_tint(rng, 0.1),
                        rng.uniform(0, 10, 2),
                    ),
                ]
            )
            if not _in_gap(s - 1.0, s + 1.0, gaps):
                parts.append(pole.transformed(T))
            s += rng.uniform(18, 35)
        # trees
        s = s0 + rng.uniform(0, 10)
        while s < s1:
            if rng.random() < 0.7:
                T = road_frame(road, s, side * 10.8, CURB, rng.uniform(0, np.pi))[0]
                h = rng.uniform(2.2, 3.2)
                r = rng.uniform(1.3, 2.2)
                tree = Soup.concat(
                    [
                        box(
                            [0.35, 0.35, h + 0.5],
                            [0, 0, (h + 0.5) / 2],
                            "bark",
                            random_tint(rng, 0.15),
                            rng.uniform(0, 10, 2),
                        ),
                        ellipsoid(
                            [r, r, r * rng.uniform(0.8, 1.2)],
                            [0, 0, h + r * 0.8],
                            "foliage",
                            random_tint(rng, 0.2),
                            rng.uniform(0, 10, 2),
                        ),
                    ]
                )
                if not _in_gap(s - r, s + r, gaps):
                    parts.append(tree.transformed(T))
            s += rng.uniform(9, 20)
    return parts


def _ego_turns(rng, s_ego: np.ndarray, max_yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Stretches where the ego camera turns: an S-shaped swerve inside its lane, its heading
    following its path. In each stretch of length P the lateral offset is
    ``sign * A P / (2 pi) * (1 - cos(2 pi u))`` (u = arc length into the stretch / P), so the
    heading turns by up to ``atan(A)`` = max_yaw (radians) and back, and the camera returns to
    its lane centre; P is set so the swerve reaches 1.25 m (22 m at 10 degrees). Stretches
    10-40 m apart, at least one. -> (yaw (N,) radians to add, lateral offset (N,) metres)."""
    A = np.tan(max_yaw)
    P = np.pi * 1.25 / A
    end = float(s_ego[-1])
    yaw, shift = np.zeros_like(s_ego), np.zeros_like(s_ego)
    cursor = rng.uniform(0.0, 10.0)
    starts = []
    while cursor + P <= end or not starts:
        starts.append(min(cursor, max(end - P, 0.0)))
        cursor = starts[-1] + P + rng.uniform(10.0, 40.0)
    for s0 in starts:
        sign = rng.choice([-1.0, 1.0])
        u = np.clip((s_ego - s0) / P, 0.0, 1.0)
        shift += sign * A * P / (2 * np.pi) * (1 - np.cos(2 * np.pi * u))
        yaw += np.arctan(sign * A * np.sin(2 * np.pi * u))
    return yaw, shift


def build_scene(
    rng: np.random.Generator,
    frames: int,
    moving: int,
    motion_mix: dict[str, int] | None = None,
    ego_turn_deg: float = 0.0,
) -> SceneLayout:
    """Draw one scene: the ego path first (it fixes how much road is needed), then the road, the
    static world along it and the moving objects.

    Without `motion_mix` the movers are the default rotation (`moving` of them) and, with
    `ego_turn_deg` 0, the draws are those of every earlier version (the same bytes per seed).
    With a mix ({kind: count}, kinds in MOTION_KINDS; `moving` is ignored) the movers are drawn
    before the static world, which leaves the intersections of crossing cars free.
    `ego_turn_deg` > 0 adds stretches where the camera swerves and turns by up to that many
    degrees (drawn last)."""
    v = ego_speed(rng, frames)
    s_ego = np.concatenate([[0.0], np.cumsum(v)])
    s0, s1 = -30.0, s_ego[-1] + 160.0
    road = Road(rng, s0 - 10, s1 + 10)
    static = [
        road.strip(-ROAD_HALF, ROAD_HALF, 0.0, 0.0, "road"),
    ]
    for side in (-1.0, 1.0):
        static += [
            road.strip(side * ROAD_HALF, side * ROAD_HALF, 0.0, CURB, "curb"),
            road.strip(side * ROAD_HALF, side * SIDEWALK_OUT, CURB, CURB, "sidewalk"),
            road.strip(side * SIDEWALK_OUT, side * 60.0, CURB, CURB, "grass"),
        ]
    if motion_mix is None:
        static += _static_objects(rng, road, s0, s1)
        objects = _moving_objects(rng, road, s_ego, moving)
    else:
        objects, intersections = _mixed_objects(rng, road, s_ego, motion_mix)
        static += _side_streets(road, intersections)
        static += _static_objects(rng, road, s0, s1, intersections)
    # camera: lane centre with a gentle weave, looking along the road (plus a slight yaw wobble),
    # both functions of the distance driven, so that standing still is exactly still
    d_ego = EGO_LANE + 0.15 * _smooth_noise(rng, frames, period=(40.0, 120.0), at=s_ego)
    yaw = 0.01 * _smooth_noise(rng, frames, period=(30.0, 90.0), at=s_ego)
    if ego_turn_deg > 0:
        turn_yaw, shift = _ego_turns(rng, s_ego, np.deg2rad(ego_turn_deg))
        yaw, d_ego = yaw + turn_yaw, d_ego + shift
    T = road_frame(road, s_ego, d_ego, CAMERA_HEIGHT, yaw)
    T_world_cam = T.copy()
    T_world_cam[:, :3, :3] = _cam_rotation(road.heading_at(s_ego) + yaw)
    return SceneLayout(road, Soup.concat(static), objects, T_world_cam)
