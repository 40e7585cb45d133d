"""The one conventions module: poses, cameras, warping and epipolar geometry.

Every part of the project (data, losses, training, evaluation, recording, the app) uses these
functions, so there is one set of conventions (method.md section 2):

- Pose vector ``[tx, ty, tz, rx, ry, rz]``, Euler angles in radians, ``R = Rx @ Ry @ Rz``.
- ``T_src_tgt`` maps target-camera points to source-camera points: ``X_s = R X_t + t``.
  ``T_world_cam`` maps camera points to world points (the poses.txt / KITTI convention).
- Camera frame: x right, y down, z forward (OpenCV, KITTI, Rerun's RDF).
- Pixel centres at integer coordinates ``0..W-1``; normalised coordinates ``p~ = K^-1 p``.
- Essential matrix ``E = [t]x R`` with ``p~_s^T E p~_t = 0``, scaled to Frobenius norm sqrt(2)
  (singular values 1, 1, 0), as OpenCV returns it.

All functions are pure, batched, and work in float32 and float64 on any device.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

__all__ = [
    "check_shape",
    "euler_to_rotation",
    "rotation_to_euler",
    "pose_vec_to_mat",
    "mat_to_pose_vec",
    "invert_pose",
    "relative_pose",
    "pixel_grid",
    "backproject",
    "transform_points",
    "project",
    "camera_to_world",
    "WarpResult",
    "inverse_warp",
    "skew",
    "essential_from_pose",
    "normalize_essential",
    "fundamental_from_essential",
    "sampson_error",
    "to_normalized",
    "scale_intrinsics",
    "crop_intrinsics",
    "flip_intrinsics",
    "mirror_pose_x",
    "mirror_essential_x",
    "intrinsics_pyramid",
]

_EPS_Z = 1e-6  # depths below this count as behind the camera
_BORDER_TOL = 1e-3  # pixels: a sample this close outside the border still counts as inside


def check_shape(name: str, x: torch.Tensor, shape: tuple[int | None, ...]) -> None:
    """Raise ValueError unless `x` has `shape` (None matches any size)."""
    if x.dim() != len(shape) or any(s is not None and s != d for s, d in zip(shape, x.shape, strict=True)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")


# --------------------------------------------------------------------------------------------
# Rotations and poses
# --------------------------------------------------------------------------------------------


def euler_to_rotation(angles: torch.Tensor) -> torch.Tensor:
    """Euler angles to rotation matrices, ``R = Rx(rx) @ Ry(ry) @ Rz(rz)``.

    angles: (..., 3) radians [rx, ry, rz]  ->  (..., 3, 3)
    """
    rx, ry, rz = angles.unbind(-1)
    one, zero = torch.ones_like(rx), torch.zeros_like(rx)
    cx, sx, cy, sy, cz, sz = rx.cos(), rx.sin(), ry.cos(), ry.sin(), rz.cos(), rz.sin()
    Rx = torch.stack([one, zero, zero, zero, cx, -sx, zero, sx, cx], -1)
    Ry = torch.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], -1)
    Rz = torch.stack([cz, -sz, zero, sz, cz, zero, zero, zero, one], -1)
    shape = angles.shape[:-1] + (3, 3)
    return Rx.reshape(shape) @ Ry.reshape(shape) @ Rz.reshape(shape)


def rotation_to_euler(R: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`euler_to_rotation` (ry in [-pi/2, pi/2]).

    R: (..., 3, 3)  ->  (..., 3) [rx, ry, rz]

    With R = Rx Ry Rz: R[0,2] = sin(ry), R[1,2] = -sin(rx) cos(ry), R[2,2] = cos(rx) cos(ry),
    R[0,1] = -cos(ry) sin(rz), R[0,0] = cos(ry) cos(rz).
    """
    ry = torch.asin(R[..., 0, 2].clamp(-1.0, 1.0))
    rx = torch.atan2(-R[..., 1, 2], R[..., 2, 2])
    rz = torch.atan2(-R[..., 0, 1], R[..., 0, 0])
    return torch.stack([rx, ry, rz], -1)


def pose_vec_to_mat(vec: torch.Tensor) -> torch.Tensor:
    """Pose vectors to homogeneous matrices.

    vec: (..., 6) [tx, ty, tz, rx, ry, rz]  ->  T: (..., 4, 4), ``X_s = R X_t + t``
    """
    R = euler_to_rotation(vec[..., 3:])
    t = vec[..., :3].unsqueeze(-1)
    top = torch.cat([R, t], -1)  # (..., 3, 4)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], -2)


def mat_to_pose_vec(T: torch.Tensor) -> torch.Tensor:
    """Homogeneous matrices (..., 4, 4) or (..., 3, 4) to pose vectors (..., 6)."""
    return torch.cat([T[..., :3, 3], rotation_to_euler(T[..., :3, :3])], -1)


def invert_pose(T: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid transforms, exact (R^T, -R^T t). T: (..., 4, 4) -> (..., 4, 4)."""
    R = T[..., :3, :3]
    t = T[..., :3, 3:]
    Rt = R.transpose(-1, -2)
    top = torch.cat([Rt, -Rt @ t], -1)
    return torch.cat([top, T[..., 3:, :]], -2)


def relative_pose(T_world_tgt: torch.Tensor, T_world_src: torch.Tensor) -> torch.Tensor:
    """Target-to-source transform from two camera-to-world poses.

    T_world_tgt, T_world_src: (..., 4, 4)  ->  T_src_tgt: (..., 4, 4) = inv(T_world_src) T_world_tgt
    """
    return invert_pose(T_world_src) @ T_world_tgt


# --------------------------------------------------------------------------------------------
# Cameras: back-projection, projection, warping
# --------------------------------------------------------------------------------------------


def pixel_grid(height: int, width: int, dtype=torch.float32, device=None) -> torch.Tensor:
    """Homogeneous pixel coordinates, pixel centres at integers.

    -> (3, H, W): [u, v, 1] with u = column index, v = row index.
    Cheap to build, but callers in a hot loop may cache it and pass it in.
    """
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    return torch.stack([u, v, torch.ones_like(u)], 0)


def backproject(depth: torch.Tensor, K: torch.Tensor, grid: torch.Tensor | None = None) -> torch.Tensor:
    """Depth map to 3D points in the camera frame, ``X = D(p) K^-1 p``.

    depth: (B, 1, H, W), K: (B, 3, 3), grid: optional (3, H, W) from :func:`pixel_grid`
    -> points: (B, 3, H, W)
    """
    B, _, H, W = depth.shape
    check_shape("depth", depth, (B, 1, H, W))
    check_shape("K", K, (B, 3, 3))
    if grid is None:
        grid = pixel_grid(H, W, depth.dtype, depth.device)
    rays = torch.linalg.inv(K) @ grid.reshape(1, 3, H * W)  # (B, 3, HW)
    return (rays * depth.reshape(B, 1, H * W)).reshape(B, 3, H, W)


def transform_points(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply rigid transforms. T: (B, 4, 4), points: (B, 3, H, W) -> (B, 3, H, W)."""
    B = points.shape[0]
    check_shape("T", T, (B, 4, 4))
    flat = points.reshape(B, 3, -1)
    out = T[:, :3, :3] @ flat + T[:, :3, 3:]
    return out.reshape(points.shape)


def project(points: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera-frame points to pixels.

    points: (B, 3, H, W), K: (B, 3, 3) -> (pixels (B, 2, H, W) [u, v], z (B, 1, H, W))
    Points at or behind the camera get z <= 0; their pixels are computed with z clamped to a
    small positive value so that the result stays finite (callers mask them out with z).
    """
    B, _, H, W = points.shape
    check_shape("K", K, (B, 3, 3))
    cam = (K @ points.reshape(B, 3, -1)).reshape(B, 3, H, W)
    z = cam[:, 2:3]
    pixels = cam[:, :2] / z.clamp(min=_EPS_Z)
    return pixels, points[:, 2:3]


def camera_to_world(depth: torch.Tensor, K: torch.Tensor, T_world_cam: torch.Tensor) -> torch.Tensor:
    """Depth map to world-frame points. depth: (B, 1, H, W), K: (B, 3, 3), T_world_cam: (B, 4, 4)
    -> (B, 3, H, W)."""
    return transform_points(T_world_cam, backproject(depth, K))


class WarpResult(NamedTuple):
    """Output of :func:`inverse_warp`.

    warped: (B, C, H, W) the source sampled at the target's projected pixels
    pixels: (B, 2, H, W) the source pixel [u, v] each target pixel lands on
    valid:  (B, 1, H, W) bool, True where the point is in front of the source camera and lands
            inside the source image (pixel centres 0..W-1, 0..H-1)
    """

    warped: torch.Tensor
    pixels: torch.Tensor
    valid: torch.Tensor


def inverse_warp(
    source: torch.Tensor,
    depth: torch.Tensor,
    T_src_tgt: torch.Tensor,
    K: torch.Tensor,
    grid: torch.Tensor | None = None,
    padding_mode: str = "zeros",
) -> WarpResult:
    """Rebuild the target view by sampling the source (paper eq. 2): ``p_s = K (R D(p_t) K^-1 p_t + t)``.

    source: (B, C, H, W), depth: (B, 1, H, W) target depth, T_src_tgt: (B, 4, 4), K: (B, 3, 3)
    -> WarpResult(warped (B, C, H, W), pixels (B, 2, H, W), valid (B, 1, H, W))
    Bilinear sampling; gradients flow to the source, the depth and the pose.
    """
    B, C, H, W = source.shape
    check_shape("depth", depth, (B, 1, H, W))
    points_tgt = backproject(depth, K, grid)  # (B, 3, H, W)
    points_src = transform_points(T_src_tgt, points_tgt)  # (B, 3, H, W)
    pixels, z = project(points_src, K)  # (B, 2, H, W), (B, 1, H, W)
    u, v = pixels[:, 0], pixels[:, 1]
    tol = _BORDER_TOL  # round-off must not drop border pixels of an identity warp
    valid = (z[:, 0] > _EPS_Z) & (u >= -tol) & (u <= W - 1 + tol) & (v >= -tol) & (v <= H - 1 + tol)
    # grid_sample with align_corners=True maps -1 and +1 to the centres of the border pixels,
    # matching pixel centres at integer coordinates.
    sample = torch.stack([2.0 * u / max(W - 1, 1) - 1.0, 2.0 * v / max(H - 1, 1) - 1.0], -1)
    warped = F.grid_sample(source, sample, mode="bilinear", padding_mode=padding_mode, align_corners=True)
    return WarpResult(warped, pixels, valid.unsqueeze(1))


# --------------------------------------------------------------------------------------------
# Epipolar geometry
# --------------------------------------------------------------------------------------------


def skew(t: torch.Tensor) -> torch.Tensor:
    """Cross-product matrices, ``skew(t) @ x = t x x``. t: (..., 3) -> (..., 3, 3)."""
    tx, ty, tz = t.unbind(-1)
    zero = torch.zeros_like(tx)
    rows = [zero, -tz, ty, tz, zero, -tx, -ty, tx, zero]
    return torch.stack(rows, -1).reshape(t.shape[:-1] + (3, 3))


def normalize_essential(E: torch.Tensor) -> torch.Tensor:
    """Scale essential matrices to Frobenius norm sqrt(2) (singular values 1, 1, 0).
    E: (..., 3, 3) -> (..., 3, 3). A zero matrix stays zero."""
    norm = torch.linalg.matrix_norm(E, keepdim=True)
    return E * (2.0**0.5) / norm.clamp(min=torch.finfo(E.dtype).tiny)


def essential_from_pose(T_src_tgt: torch.Tensor) -> torch.Tensor:
    """Essential matrix of a relative pose, ``E = [t]x R``, with ``p~_s^T E p~_t = 0``.

    T_src_tgt: (..., 4, 4) -> E: (..., 3, 3), Frobenius norm sqrt(2); zero where t = 0
    (no translation: the essential matrix is undefined, there is no epipolar constraint).
    """
    R = T_src_tgt[..., :3, :3]
    t = T_src_tgt[..., :3, 3]
    return normalize_essential(skew(t) @ R)


def fundamental_from_essential(E: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """``F = K^-T E K^-1``: the epipolar constraint in pixels, ``p_s^T F p_t = 0`` with p = [u, v, 1]
    (one K for both views). E, K: (B, 3, 3) -> (B, 3, 3)."""
    check_shape("K", K, (E.shape[0], 3, 3))
    Kinv = torch.linalg.inv(K)
    return Kinv.transpose(1, 2) @ E @ Kinv


def sampson_error(
    M: torch.Tensor, x_src: torch.Tensor, x_tgt: torch.Tensor, eps: float = 1e-12
) -> torch.Tensor:
    """Signed Sampson error (first-order geometric distance) of correspondences under the bilinear
    form ``x_src^T M x_tgt = 0``: ``x_s^T M x_t / sqrt((M x_t)_1^2 + (M x_t)_2^2 + (M^T x_s)_1^2 +
    (M^T x_s)_2^2)``, its absolute value the distance. M an essential matrix on normalised
    coordinates gives normalised units; a fundamental matrix on pixels, pixels.

    M: (B, 3, 3); x_src, x_tgt: (B, 3, P) homogeneous -> (B, P). `eps` keeps a zero M finite (0,
    not NaN), its gradient too; in float32 it is far below the squared line normal of any camera.
    """
    B, _, P = x_src.shape
    check_shape("M", M, (B, 3, 3))
    check_shape("x_tgt", x_tgt, (B, 3, P))
    line_src = M @ x_tgt  # (B, 3, P): the epipolar line of each target point in the source
    line_tgt = M.transpose(1, 2) @ x_src  # (B, 3, P): the epipolar line of each source point
    num = (x_src * line_src).sum(1)  # (B, P)
    den = line_src[:, 0] ** 2 + line_src[:, 1] ** 2 + line_tgt[:, 0] ** 2 + line_tgt[:, 1] ** 2
    return num / (den + eps).sqrt()


def to_normalized(pixels: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Pixel coordinates to homogeneous normalised camera coordinates ``p~ = K^-1 [u, v, 1]``.

    pixels: (B, 2, H, W), K: (B, 3, 3) -> (B, 3, H, W)
    """
    B = pixels.shape[0]
    check_shape("K", K, (B, 3, 3))
    ones = torch.ones_like(pixels[:, :1])
    homog = torch.cat([pixels, ones], 1).reshape(B, 3, -1)
    return (torch.linalg.inv(K) @ homog).reshape(B, 3, *pixels.shape[2:])


# --------------------------------------------------------------------------------------------
# Intrinsics under image operations
# --------------------------------------------------------------------------------------------


def scale_intrinsics(K: torch.Tensor, sx: float, sy: float) -> torch.Tensor:
    """Intrinsics of an image resized by factors (sx, sy) (new size = old size * s).

    With pixel centres at integers and a half-pixel-aligned resize (OpenCV, PIL,
    ``F.interpolate(align_corners=False)``): ``u' = (u + 0.5) sx - 0.5``, so
    ``fx' = sx fx`` and ``cx' = sx (cx + 0.5) - 0.5``. K: (..., 3, 3) -> (..., 3, 3)
    """
    out = K.clone()
    out[..., 0, 0] = K[..., 0, 0] * sx
    out[..., 0, 1] = K[..., 0, 1] * sx
    out[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    out[..., 1, 1] = K[..., 1, 1] * sy
    out[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return out


def crop_intrinsics(K: torch.Tensor, x0: float, y0: float) -> torch.Tensor:
    """Intrinsics of a crop whose top-left pixel was (x0, y0) in the original.
    K: (..., 3, 3) -> (..., 3, 3)"""
    out = K.clone()
    out[..., 0, 2] = K[..., 0, 2] - x0
    out[..., 1, 2] = K[..., 1, 2] - y0
    return out


def flip_intrinsics(K: torch.Tensor, width: int) -> torch.Tensor:
    """Intrinsics of an image mirrored left-right (``u' = W - 1 - u``), seen as the camera of the
    mirrored world ``x' = -x`` (so fx stays positive): ``cx' = W - 1 - cx``, skew negated.
    K: (..., 3, 3) -> (..., 3, 3)"""
    out = K.clone()
    out[..., 0, 1] = -K[..., 0, 1]
    out[..., 0, 2] = (width - 1) - K[..., 0, 2]
    return out


def mirror_pose_x(T: torch.Tensor) -> torch.Tensor:
    """A rigid transform in the world mirrored by ``x' = -x``: ``M T M``, M = diag(-1, 1, 1, 1)
    (still a rotation: the two reflections cancel). T: (..., 4, 4) -> (..., 4, 4)"""
    m = torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=T.dtype, device=T.device)
    return T * m[:, None] * m[None, :]


def mirror_essential_x(E: torch.Tensor) -> torch.Tensor:
    """The essential matrix of ``mirror_pose_x(T)`` from that of T: ``-F E F``, F = diag(-1, 1, 1)
    (``[F t]_x = -F [t]_x F``), so ``essential_from_pose`` commutes with the mirror exactly.
    E: (..., 3, 3) -> (..., 3, 3)"""
    f = torch.tensor([-1.0, 1.0, 1.0], dtype=E.dtype, device=E.device)
    return -(E * f[:, None] * f[None, :])


def intrinsics_pyramid(K: torch.Tensor, num_scales: int, half_pixel: bool = True) -> list[torch.Tensor]:
    """K at scales 0..num_scales-1, image size divided by 2^l.

    ``half_pixel`` (the default) is the K of a half-pixel-aligned downsampling (area pooling,
    ``F.interpolate(mode="area")``): ``cx' = (cx + 0.5) / 2^l - 0.5``. False divides the first two
    rows of K by 2^l, principal point included, as SfmLearner-Pytorch does (its principal point
    is then 0.25 / 0.375 / 0.4375 px of its scale off at scales 1 / 2 / 3).
    K: (..., 3, 3) -> list of (..., 3, 3)"""
    if half_pixel:
        return [scale_intrinsics(K, 0.5**s, 0.5**s) for s in range(num_scales)]
    out = []
    for s in range(num_scales):
        Ks = K.clone()
        Ks[..., :2, :] = K[..., :2, :] * 0.5**s
        out.append(Ks)
    return out
