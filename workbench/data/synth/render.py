"""Ray casting (open3d RaycastingScene): colour, z-depth, moving-object ids and exact flow.

The static world is one RaycastingScene built once per scene. The moving objects are placed at
each frame's poses in a second, small scene built per frame; every ray is cast into both and
the nearer hit wins. Camera rays are ``R_world_cam K^-1 [u, v, 1]`` (unit z in the camera
frame), so the hit distance open3d returns (in units of the ray direction) is the z-depth.

Shading is Lambertian under one fixed sun plus ambient light: nothing depends on the viewing
direction, so a surface point has the same colour in every frame it is seen in (moving
objects' shading changes only as far as they turn relative to the sun).
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np

from workbench.data.synth.shapes import Soup
from workbench.data.synth.textures import MATERIAL_INDEX, MATERIALS, TextureAtlas, road_markings
from workbench.data.synth.world import SceneLayout
from workbench.geometry_np import invert_pose, relative_pose, to_normalized

__all__ = ["Frame", "Hits", "Renderer", "intrinsics"]

_SUN = np.array([0.35, 0.45, 0.82]) / np.linalg.norm([0.35, 0.45, 0.82])
_AMBIENT, _DIFFUSE = 0.5, 0.5
_SKY_HORIZON = np.array([0.78, 0.84, 0.92], np.float32)
_SKY_ZENITH = np.array([0.42, 0.58, 0.86], np.float32)
_PAINT = np.array([0.92, 0.92, 0.9], np.float32)


def intrinsics(height: int, width: int) -> np.ndarray:
    """KITTI-like intrinsics for an image of (height, width): fx = fy = 0.58 W, principal point
    at the image centre (pixel centres at integers). -> (3, 3) float64."""
    f = 0.58 * width
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


@dataclasses.dataclass
class Hits:
    """What a batch of N rays hit. t: (N,) float32 distance in units of the ray direction
    (inf = nothing); tri: (N,) index into the renderer's triangle attributes (static first, then
    moving); obj: (N,) moving-object id (1-based, 0 = static or nothing); bary: (N, 2); normal: (N, 3)."""

    t: np.ndarray
    tri: np.ndarray
    obj: np.ndarray
    bary: np.ndarray
    normal: np.ndarray


@dataclasses.dataclass
class Frame:
    """One rendered frame. rgb: (H, W, 3) uint8; depth: (H, W) float32 z-depth in metres, 0 = sky;
    motion: (H, W) uint16 moving-object id, 0 = static or sky."""

    rgb: np.ndarray
    depth: np.ndarray
    motion: np.ndarray


def rotate_soa(R: np.ndarray, X: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    """``R @ X + t`` for channel-major points, written out element-wise.

    R: (3, 3), X: (3, N) float32, t: optional (3,) -> (3, N) float32. numpy would hand a
    matrix product of this shape to OpenBLAS, whose worker threads spin and, next to open3d's
    own threads on a busy machine, cost more than the product itself (measured: a 65k-ray
    rotation took 24 ms of CPU that way, under 1 ms like this)."""
    R = np.asarray(R, np.float32)
    out = np.empty((3, X.shape[1]), np.float32)
    for r in range(3):
        out[r] = R[r, 0] * X[0] + R[r, 1] * X[1] + R[r, 2] * X[2]
        if t is not None:
            out[r] += np.float32(t[r])
    return out


def _scene(tris: np.ndarray):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    verts = np.ascontiguousarray(tris.reshape(-1, 3), dtype=np.float32)
    faces = np.arange(len(verts), dtype=np.uint32).reshape(-1, 3)
    scene.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(faces))
    return scene


class Renderer:
    """Renders the frames of one scene (see the module docstring).

    layout: the scene; K: (3, 3); atlas: the materials' textures.
    """

    def __init__(self, layout: SceneLayout, K: np.ndarray, height: int, width: int, atlas: TextureAtlas):
        self.layout = layout
        self.K = np.asarray(K, np.float64)
        self.height, self.width = height, width
        self.atlas = atlas
        self._static = _scene(layout.static.tris)
        self._n_static = len(layout.static.tris)
        moving = [o.soup for o in layout.moving]
        self._moving_soup = Soup.concat(moving)
        self._moving_obj = np.concatenate(
            [np.full(len(s.tris), k + 1, np.int64) for k, s in enumerate(moving)] or [np.zeros(0, np.int64)]
        )
        both = Soup.concat([layout.static, self._moving_soup])
        self._uv_t = np.ascontiguousarray(both.uv.astype(np.float32).transpose(1, 2, 0))  # (3, 2, T)
        self._material = both.material
        self._tint_t = np.ascontiguousarray(both.tint.astype(np.float32).T)  # (3, T)
        self._sun = _SUN.astype(np.float32)
        self._inv_f = np.float32(1.0 / self.K[0, 0])
        self._reflectance = np.array([m.reflectance for m in MATERIALS])[both.material]
        v, u = np.meshgrid(
            np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij"
        )
        pix = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3)
        self.pixels = pix[:, :2].reshape(height, width, 2).astype(np.float32)
        self.dirs_cam = to_normalized(pix[:, :2], self.K)  # (HW, 3), z = 1
        self._rays_soa = np.ascontiguousarray(self.dirs_cam.T.astype(np.float32))  # (3, HW)
        self._u = pix[:, 0].astype(np.float32)
        self._v = pix[:, 1].astype(np.float32)
        self._ray_len = np.linalg.norm(self.dirs_cam, axis=1).astype(np.float32)  # (HW,)
        self._local = threading.local()
        self._corners = []  # (8, 3) bounding-box corners of each moving object, its own frame
        for o in layout.moving:
            lo, hi = o.soup.tris.reshape(-1, 3).min(0), o.soup.tris.reshape(-1, 3).max(0)
            self._corners.append(
                np.array([[(hi if (k >> a) & 1 else lo)[a] for a in range(3)] for k in range(8)])
            )

    # ---------------------------------------------------------------------------------------
    def _dynamic(self, i: int):
        """The moving objects at frame i as a small ray-casting scene (None without any), cached
        per thread for the frame last asked for (the camera and the LiDAR of a frame share it;
        threads rendering different frames do not)."""
        cache = self._local
        if getattr(cache, "frame", None) != i:
            scene = None
            if len(self._moving_obj):
                poses = np.stack([o.poses[i] for o in self.layout.moving])  # (M, 4, 4)
                T = poses[self._moving_obj - 1]  # (Tm, 4, 4)
                tris = np.einsum("tij,tvj->tvi", T[:, :3, :3], self._moving_soup.tris) + T[:, None, :3, 3]
                scene = _scene(tris)
            cache.frame, cache.scene = i, scene
        return cache.scene

    def cast(
        self, origins: np.ndarray, dirs: np.ndarray, frame: int, candidates: np.ndarray | None = None
    ) -> Hits:
        """Cast rays at frame `frame` (moving objects at their poses then). origins, dirs: (N, 3)
        world frame; candidates: indices of the rays that may hit a moving object (None: all)
        -> Hits."""
        rays = np.empty((len(dirs), 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = dirs
        return self.cast_rays(rays, frame, candidates)

    def cast_rays(self, rays: np.ndarray, frame: int, candidates: np.ndarray | None = None) -> Hits:
        """:meth:`cast` for rays already packed as (N, 6) float32 [origin, direction]."""
        import open3d as o3d

        out = self._static.cast_rays(o3d.core.Tensor(rays))
        t = out["t_hit"].numpy()
        tri = out["primitive_ids"].numpy().astype(np.int64)
        bary = out["primitive_uvs"].numpy()
        normal = out["primitive_normals"].numpy()
        obj = np.zeros(len(t), np.int64)
        dyn = self._dynamic(frame)
        if dyn is not None:
            sel = np.arange(len(t)) if candidates is None else candidates
            if len(sel):
                d = dyn.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays[sel])))
                td = d["t_hit"].numpy()
                near = td < t[sel]
                if near.any():
                    hit_rays = sel[near]
                    tri_d = d["primitive_ids"].numpy()[near].astype(np.int64)
                    t[hit_rays] = td[near]
                    tri[hit_rays] = tri_d + self._n_static
                    bary[hit_rays] = d["primitive_uvs"].numpy()[near]
                    normal[hit_rays] = d["primitive_normals"].numpy()[near]
                    obj[hit_rays] = self._moving_obj[tri_d]
        hit = np.isfinite(t)
        tri[~hit] = 0
        return Hits(t, tri, obj, bary, normal)

    def _moving_pixels(self, i: int) -> np.ndarray:
        """Indices of the pixels of frame i whose rays may hit a moving object: the union of the
        objects' projected bounding boxes (the whole image when a box reaches behind the camera)."""
        H, W = self.height, self.width
        if not len(self._moving_obj):
            return np.zeros(0, np.int64)
        T_cam_world = invert_pose(self.layout.T_world_cam[i])
        mask = np.zeros((H, W), bool)
        for obj, corners in zip(self.layout.moving, self._corners, strict=True):
            M = T_cam_world @ obj.poses[i]
            c = corners @ M[:3, :3].T + M[:3, 3]  # (8, 3) camera frame
            if (c[:, 2] <= 0).all():
                continue
            if (c[:, 2] < 0.05).any():
                return np.arange(H * W)
            p = c @ self.K.T
            u, v = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
            u0, u1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 1, W - 1)
            v0, v1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 1, H - 1)
            if u0 <= u1 and v0 <= v1:
                mask[v0 : v1 + 1, u0 : u1 + 1] = True
        return np.flatnonzero(mask)

    def reflectance(self, hits: Hits) -> np.ndarray:
        """(N,) LiDAR reflectance of each hit's material (0 where nothing was hit)."""
        return np.where(np.isfinite(hits.t), self._reflectance[hits.tri], 0.0)

    # ---------------------------------------------------------------------------------------
    def render(self, i: int) -> Frame:
        """Frame i: colour, z-depth and moving-object ids."""
        T = self.layout.T_world_cam[i]
        dirs = rotate_soa(T[:3, :3], self._rays_soa)  # (3, HW) world, channel-major
        rays = np.empty((self.height * self.width, 6), np.float32)
        rays[:, :3] = T[:3, 3]
        rays[:, 3:] = dirs.T
        hits = self.cast_rays(rays, i, self._moving_pixels(i))
        hit = np.isfinite(hits.t)
        H, W = self.height, self.width

        rgb = np.empty((3, H * W), np.float32)  # channel-major while shading
        # sky: a gradient in the ray's elevation (no depth; it lies at infinity)
        sky = np.flatnonzero(~hit)
        if len(sky):
            elev = np.clip(dirs[2, sky] / self._ray_len[sky], 0.0, 1.0)
            rgb[:, sky] = _SKY_HORIZON[:, None] * (1 - elev) + _SKY_ZENITH[:, None] * elev
        idx = np.nonzero(hit)[0]
        if len(idx):
            tri, b = hits.tri[idx], hits.bary[idx].T
            uvt = np.take(self._uv_t, tri, axis=2)  # (3 vertices, 2, n)
            uv = uvt[0] + b[0] * (uvt[1] - uvt[0]) + b[1] * (uvt[2] - uvt[0])  # (2, n)
            n = np.ascontiguousarray(hits.normal[idx].T)  # (3, n)
            d = dirs[:, idx]
            dn = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
            dlen = self._ray_len[idx]
            cos = np.abs(dn) / dlen
            z = hits.t[idx]
            # metres one pixel covers on the surface (range / f, stretched by the slant)
            footprint = z * dlen * self._inv_f / np.maximum(cos, 0.25)
            mat = self._material[tri]
            albedo = self.atlas.sample(mat, uv, footprint)  # (3, n)
            road = np.nonzero(mat == MATERIAL_INDEX["road"])[0]
            if len(road):
                cover = road_markings(uv[0, road], uv[1, road], footprint[road])
                albedo[:, road] += (_PAINT[:, None] - albedo[:, road]) * cover
            # Lambertian: the normal turned to face the camera, one sun, ambient light
            ndl = (n[0] * self._sun[0] + n[1] * self._sun[1] + n[2] * self._sun[2]) * -np.sign(dn)
            shade = _AMBIENT + _DIFFUSE * np.clip(ndl, 0.0, 1.0)
            rgb[:, idx] = albedo * np.take(self._tint_t, tri, axis=1) * shade
        rgb = np.clip(rgb.T * 255.0 + 0.5, 0, 255).astype(np.uint8).reshape(H, W, 3)
        depth = np.where(hit, hits.t, np.float32(0.0)).astype(np.float32).reshape(H, W)
        motion = hits.obj.astype(np.uint16).reshape(H, W)
        return Frame(rgb, depth, motion)

    # ---------------------------------------------------------------------------------------
    def flow(self, i: int, j: int, depth: np.ndarray, motion: np.ndarray) -> np.ndarray:
        """Exact optical flow from frame i to frame j: (H, W, 2) float32 [du, dv] in pixels.

        Each pixel is back-projected with its depth, moved by its object's own motion from i to j
        if it lies on a moving object, and projected into camera j. Sky pixels (depth 0) get the
        flow of a point at infinity (rotation only). Points that end behind camera j get NaN.
        depth: (H, W) float32 as written; motion: (H, W) ids.
        """
        Ti, Tj = self.layout.T_world_cam[i], self.layout.T_world_cam[j]
        T_j_i = relative_pose(Ti, Tj)  # camera i -> camera j, static world
        d = depth.reshape(-1)
        ids = motion.reshape(-1)
        X = self._rays_soa * d  # (3, HW) camera i, channel-major
        Y = rotate_soa(T_j_i[:3, :3], X, T_j_i[:3, 3])
        sky = np.flatnonzero(d <= 0)
        if len(sky):  # points at infinity: rotation only
            Y[:, sky] = rotate_soa(T_j_i[:3, :3], self._rays_soa[:, sky])
        for k in np.unique(ids[ids > 0]):
            obj = self.layout.moving[int(k) - 1]
            # camera i -> world -> the object's own motion from i to j -> camera j
            M = invert_pose(Tj) @ obj.poses[j] @ invert_pose(obj.poses[i]) @ Ti
            sel = np.flatnonzero(ids == k)
            Y[:, sel] = rotate_soa(M[:3, :3], X[:, sel], M[:3, 3])
        K = self.K
        z = Y[2]
        ok = z > 1e-6
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_z = np.where(ok, np.float32(1.0) / z, np.float32(np.nan))
        flow = np.empty((self.height * self.width, 2), np.float32)
        flow[:, 0] = (K[0, 0] * Y[0] + K[0, 1] * Y[1]) * inv_z + (K[0, 2] - self._u)
        flow[:, 1] = K[1, 1] * Y[1] * inv_z + (K[1, 2] - self._v)
        return flow.reshape(self.height, self.width, 2)
