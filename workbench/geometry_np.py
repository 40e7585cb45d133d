"""The numpy twin of :mod:`workbench.geometry`, for code that holds numpy arrays (data readers,
the synthetic world, the five-point step, evaluation, recording) and must not need torch.

Same conventions (method.md section 2), the same names where a function has a torch twin:

- Pose vector ``[tx, ty, tz, rx, ry, rz]``, Euler angles in radians, ``R = Rx @ Ry @ Rz``.
- ``T_src_tgt`` maps target-camera points to source-camera points: ``X_s = R X_t + t``.
  ``T_world_cam`` maps camera points to world points (the poses.txt / KITTI convention).
- Camera frame: x right, y down, z forward. Pixel centres at integer coordinates;
  normalised coordinates ``p~ = K^-1 p``.
- Essential matrix ``E = [t]x R`` with ``p~_s^T E p~_t = 0``, Frobenius norm sqrt(2).

Points are row-major here, ``(..., 3)`` (numpy's habit), where the torch module is channel-major
``(B, 3, H, W)``. Only numpy has: quaternions (TUM's and SfMLearner's ``[qx, qy, qz, qw]``),
the rotation-vector exponential, the snippet pose conversion of SfMLearner's pose files, and
the clipping of image lines (epipolar lines) to the image, for drawing them.
``tests/test_geometry_np.py`` checks every twin against :mod:`workbench.geometry`.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "euler_to_rotation",
    "rotation_to_euler",
    "pose_vec_to_mat",
    "mat_to_pose_vec",
    "invert_pose",
    "relative_pose",
    "transform_points",
    "to_normalized",
    "backproject_pixels",
    "project",
    "skew",
    "normalize_essential",
    "essential_from_pose",
    "fundamental_from_essential",
    "sampson_error",
    "clip_lines_to_image",
    "pixel_grid",
    "rotvec_to_rotation",
    "quaternion_to_rotation",
    "rotation_to_quaternion",
    "snippet_from_src_tgt",
    "src_tgt_from_snippet",
]

_EPS_Z = 1e-6  # as workbench.geometry: depths below this count as behind the camera


# --------------------------------------------------------------------------------------------
# Rotations and poses
# --------------------------------------------------------------------------------------------


def euler_to_rotation(angles: np.ndarray) -> np.ndarray:
    """Euler angles to rotation matrices, ``R = Rx(rx) @ Ry(ry) @ Rz(rz)``.

    angles: (..., 3) radians [rx, ry, rz]  ->  (..., 3, 3)
    """
    angles = np.asarray(angles, dtype=np.float64)
    rx, ry, rz = np.moveaxis(angles, -1, 0)
    one, zero = np.ones_like(rx), np.zeros_like(rx)
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    shape = angles.shape[:-1] + (3, 3)
    Rx = np.stack([one, zero, zero, zero, cx, -sx, zero, sx, cx], -1).reshape(shape)
    Ry = np.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], -1).reshape(shape)
    Rz = np.stack([cz, -sz, zero, sz, cz, zero, zero, zero, one], -1).reshape(shape)
    return Rx @ Ry @ Rz


def rotation_to_euler(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_to_rotation` (ry in [-pi/2, pi/2]). R: (..., 3, 3) -> (..., 3)."""
    R = np.asarray(R, dtype=np.float64)
    ry = np.arcsin(np.clip(R[..., 0, 2], -1.0, 1.0))
    rx = np.arctan2(-R[..., 1, 2], R[..., 2, 2])
    rz = np.arctan2(-R[..., 0, 1], R[..., 0, 0])
    return np.stack([rx, ry, rz], -1)


def pose_vec_to_mat(vec: np.ndarray) -> np.ndarray:
    """Pose vectors (..., 6) [tx, ty, tz, rx, ry, rz] -> T (..., 4, 4), ``X_s = R X_t + t``."""
    vec = np.asarray(vec, dtype=np.float64)
    T = np.zeros(vec.shape[:-1] + (4, 4))
    T[..., :3, :3] = euler_to_rotation(vec[..., 3:])
    T[..., :3, 3] = vec[..., :3]
    T[..., 3, 3] = 1.0
    return T


def mat_to_pose_vec(T: np.ndarray) -> np.ndarray:
    """Homogeneous matrices (..., 4, 4) or (..., 3, 4) -> pose vectors (..., 6)."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[..., :3, 3], rotation_to_euler(T[..., :3, :3])], -1)


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Exact inverse of rigid transforms, (R^T, -R^T t). T: (..., 4, 4) -> (..., 4, 4) float64."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3:])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def relative_pose(T_world_tgt: np.ndarray, T_world_src: np.ndarray) -> np.ndarray:
    """Target-to-source transform from two camera-to-world poses.

    T_world_tgt, T_world_src: (..., 4, 4) -> T_src_tgt (..., 4, 4) = inv(T_world_src) T_world_tgt
    """
    return invert_pose(T_world_src) @ np.asarray(T_world_tgt, dtype=np.float64)


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply one rigid transform to row-major points. T: (4, 4) or (3, 4), points: (..., 3) -> (..., 3)."""
    T = np.asarray(T, dtype=np.float64)
    return np.asarray(points) @ T[:3, :3].T + T[:3, 3]


# --------------------------------------------------------------------------------------------
# Cameras
# --------------------------------------------------------------------------------------------


def to_normalized(pixels: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel coordinates to homogeneous normalised camera coordinates ``p~ = K^-1 [u, v, 1]``.

    pixels: (..., 2) [u, v], K: (3, 3) -> (..., 3) float64 (z = 1 for a K with last row 0 0 1)
    """
    pixels = np.asarray(pixels, dtype=np.float64)
    homog = np.concatenate([pixels, np.ones(pixels.shape[:-1] + (1,))], -1)
    return homog @ np.linalg.inv(np.asarray(K, dtype=np.float64)).T


def backproject_pixels(u: np.ndarray, v: np.ndarray, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels with their depths to camera-frame points, ``X = D(p) K^-1 p``.

    u, v, depth: (N,) columns, rows and depths, K: (3, 3) -> points (N, 3) float64
    (for a dense map: ``v, u = np.nonzero(mask)``, ``depth[v, u]``)
    """
    rays = np.linalg.inv(K) @ np.stack([u, v, np.ones_like(u)], 0).astype(np.float64)  # (3, N)
    return (rays * depth).T


def project(points: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points to pixels. points: (..., 3), K: (3, 3) -> (pixels (..., 2) [u, v], z (...)).

    As :func:`workbench.geometry.project`: points at or behind the camera get z <= 0 and pixels
    computed with z clamped to a small positive value (finite; mask them out with z).
    """
    cam = np.asarray(points, dtype=np.float64) @ np.asarray(K, dtype=np.float64).T  # (..., 3)
    pixels = cam[..., :2] / np.maximum(cam[..., 2:3], _EPS_Z)
    return pixels, np.asarray(points)[..., 2]


# --------------------------------------------------------------------------------------------
# Epipolar geometry
# --------------------------------------------------------------------------------------------


def least_squares_scale(pred: np.ndarray, gt: np.ndarray, min_denominator: float = 0.0) -> float | None:
    """The s minimising ``|s pred - gt|^2``: ``sum(gt * pred) / sum(pred * pred)``, the scale of a
    monocular prediction against ground truth. pred, gt: same shape (e.g. (n, 3) translations)
    -> float, or None where ``sum(pred * pred)`` is not above `min_denominator` (or not finite):
    no motion to fit a scale to; each caller says what that means for it."""
    den = float(np.sum(pred * pred))
    if not np.isfinite(den) or den <= min_denominator:
        return None
    return float(np.sum(gt * pred)) / den


def skew(t: np.ndarray) -> np.ndarray:
    """Cross-product matrices, ``skew(t) @ x = t x x``. t: (..., 3) -> (..., 3, 3)."""
    t = np.asarray(t, dtype=np.float64)
    tx, ty, tz = np.moveaxis(t, -1, 0)
    zero = np.zeros_like(tx)
    return np.stack([zero, -tz, ty, tz, zero, -tx, -ty, tx, zero], -1).reshape(t.shape[:-1] + (3, 3))


def normalize_essential(E: np.ndarray) -> np.ndarray:
    """Scale essential matrices to Frobenius norm sqrt(2). E: (..., 3, 3) -> (..., 3, 3); zero stays zero."""
    E = np.asarray(E, dtype=np.float64)
    norm = np.linalg.norm(E, axis=(-2, -1), keepdims=True)
    return E * (2.0**0.5) / np.maximum(norm, np.finfo(np.float64).tiny)


def essential_from_pose(T_src_tgt: np.ndarray) -> np.ndarray:
    """``E = [t]x R`` of relative poses, ``p~_s^T E p~_t = 0``. T_src_tgt: (..., 4, 4) -> (..., 3, 3),
    Frobenius norm sqrt(2); zero where t = 0."""
    T = np.asarray(T_src_tgt, dtype=np.float64)
    return normalize_essential(skew(T[..., :3, 3]) @ T[..., :3, :3])


def fundamental_from_essential(E: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``F = K^-T E K^-1``: the epipolar constraint in pixels, ``p_s^T F p_t = 0`` with p = [u, v, 1].
    E: (..., 3, 3), K: (3, 3) -> (..., 3, 3)."""
    Kinv = np.linalg.inv(np.asarray(K, dtype=np.float64))
    return Kinv.T @ np.asarray(E, dtype=np.float64) @ Kinv


def sampson_error(M: np.ndarray, x_src: np.ndarray, x_tgt: np.ndarray, eps: float = 1e-30) -> np.ndarray:
    """Signed Sampson error (first-order geometric distance) of correspondences under the bilinear
    form ``x_src^T M x_tgt = 0``: ``x_s^T M x_t / sqrt((M x_t)_1^2 + (M x_t)_2^2 + (M^T x_s)_1^2 +
    (M^T x_s)_2^2)``, its absolute value the distance. M an essential matrix on normalised
    coordinates gives normalised units; a fundamental matrix on pixels, pixels.

    M: (..., 3, 3); x_src, x_tgt: (..., N, 3) homogeneous -> (..., N). `eps` keeps a zero M finite
    (0, not NaN). As :func:`workbench.geometry.sampson_error`, with points row-major.
    """
    M = np.asarray(M, dtype=np.float64)
    line_src = x_tgt @ np.swapaxes(M, -1, -2)  # (..., N, 3): the epipolar line of each target point
    line_tgt = x_src @ M  # (..., N, 3): the epipolar line of each source point in the target
    num = (x_src * line_src).sum(-1)
    den = line_src[..., 0] ** 2 + line_src[..., 1] ** 2 + line_tgt[..., 0] ** 2 + line_tgt[..., 1] ** 2
    return num / np.sqrt(den + eps)


_CLIP_TOL = 1e-6  # pixels: a crossing this far outside the image border still counts as on it


def clip_lines_to_image(lines: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Image lines ``a u + b v + c = 0`` clipped to the rectangle of pixel centres
    ``[0, W-1] x [0, H-1]``.

    lines: (N, 3) [a, b, c] -> (segments (N, 2, 2) float64 [[u0, v0], [u1, v1]], hit (N,) bool).
    The end points are the two crossings of the line with the rectangle's border that lie farthest
    apart (a line through a corner crosses two sides there). hit is False, and the segment NaN,
    where the line misses the rectangle, or is not finite, or is degenerate (a = b = 0); a line
    that only touches a corner gets a segment of length zero.
    """
    L = np.asarray(lines, dtype=np.float64).reshape(-1, 3)
    a, b, c = (L[:, k : k + 1] for k in range(3))  # (N, 1) each
    u_side = np.array([0.0, width - 1.0])  # the left and right sides
    v_side = np.array([0.0, height - 1.0])  # the top and bottom sides
    with np.errstate(divide="ignore", invalid="ignore"):
        v_at = -(a * u_side + c) / b  # (N, 2): where the line crosses u = 0 and u = W-1
        u_at = -(b * v_side + c) / a  # (N, 2): where it crosses v = 0 and v = H-1
    crossings = np.concatenate(
        [
            np.stack([np.broadcast_to(u_side, v_at.shape), v_at], -1),
            np.stack([u_at, np.broadcast_to(v_side, u_at.shape)], -1),
        ],
        1,
    )  # (N, 4, 2)
    on_border = np.concatenate(
        [
            (np.abs(b) > 1e-12) & (v_at >= -_CLIP_TOL) & (v_at <= height - 1.0 + _CLIP_TOL),
            (np.abs(a) > 1e-12) & (u_at >= -_CLIP_TOL) & (u_at <= width - 1.0 + _CLIP_TOL),
        ],
        1,
    )  # (N, 4); NaN compares False
    crossings = np.where(on_border[..., None], crossings, 0.0)  # no inf or NaN in the distances
    both = on_border[:, :, None] & on_border[:, None, :]  # (N, 4, 4)
    d = np.where(both, ((crossings[:, :, None] - crossings[:, None]) ** 2).sum(-1), -1.0)
    i, j = np.divmod(d.reshape(len(L), 16).argmax(1), 4)  # the pair farthest apart (first of ties)
    rows = np.arange(len(L))
    segments = np.stack([crossings[rows, i], crossings[rows, j]], 1)  # (N, 2, 2)
    hit = on_border.sum(1) >= 2
    segments[~hit] = np.nan
    return segments, hit


def pixel_grid(height: int, width: int) -> np.ndarray:
    """Homogeneous pixel coordinates [u, v, 1] of every pixel (centres at integers). -> (H, W, 3) float64."""
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    return np.stack([u, v, np.ones_like(u)], -1)


# --------------------------------------------------------------------------------------------
# Numpy only: rotation vectors, quaternions, snippet poses
# --------------------------------------------------------------------------------------------


def rotvec_to_rotation(w: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) (axis times angle, radians) -> (3, 3) by Rodrigues' formula."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3)
    k = skew(np.asarray(w, dtype=np.float64) / theta)
    return np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Quaternions [qx, qy, qz, qw] (..., 4) -> rotation matrices (..., 3, 3), normalised first.
    Raises ValueError on a zero quaternion."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("zero quaternion")
    x, y, z, w = np.moveaxis(q / n, -1, 0)
    R = np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ],
        -1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions [qx, qy, qz, qw] (..., 4), qw >= 0
    (Shepperd's method: the largest of trace, R00, R11, R22 picks the stable branch)."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for k, M in enumerate(flat):
        tr = np.trace(M)
        if tr > 0:
            s = 2.0 * np.sqrt(tr + 1.0)
            w, x, y, z = 0.25 * s, (M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s
        elif M[0, 0] > M[1, 1] and M[0, 0] > M[2, 2]:
            s = 2.0 * np.sqrt(1.0 + M[0, 0] - M[1, 1] - M[2, 2])
            w, x, y, z = (M[2, 1] - M[1, 2]) / s, 0.25 * s, (M[0, 1] + M[1, 0]) / s, (M[0, 2] + M[2, 0]) / s
        elif M[1, 1] > M[2, 2]:
            s = 2.0 * np.sqrt(1.0 + M[1, 1] - M[0, 0] - M[2, 2])
            w, x, y, z = (M[0, 2] - M[2, 0]) / s, (M[0, 1] + M[1, 0]) / s, 0.25 * s, (M[1, 2] + M[2, 1]) / s
        else:
            s = 2.0 * np.sqrt(1.0 + M[2, 2] - M[0, 0] - M[1, 1])
            w, x, y, z = (M[1, 0] - M[0, 1]) / s, (M[0, 2] + M[2, 0]) / s, (M[1, 2] + M[2, 1]) / s, 0.25 * s
        q = np.array([x, y, z, w])
        q /= np.linalg.norm(q)
        out[k] = -q if q[3] < 0 else q
    return out.reshape(R.shape[:-2] + (4,))


def snippet_from_src_tgt(T_src_tgt: np.ndarray, target_index: int | None = None) -> np.ndarray:
    """A pose net's per-source poses to the snippet's poses in its first frame (SfMLearner's
    snippet files: ``T_first_i`` maps camera-i points to first-camera points; row 0 is the identity).

    T_src_tgt: (n-1, 4, 4) for the sources in temporal order (target left out); target_index:
    the target's position in the snippet (None: the middle, ``(n-1) // 2``) -> (n, 4, 4)
    """
    T_src_tgt = np.asarray(T_src_tgt, dtype=np.float64)
    S = T_src_tgt.shape[0]
    target_index = S // 2 if target_index is None else target_index
    T_tgt_i = np.tile(np.eye(4), (S + 1, 1, 1))
    others = [i for i in range(S + 1) if i != target_index]
    T_tgt_i[others] = invert_pose(T_src_tgt)  # camera i to target camera
    return invert_pose(T_tgt_i[0])[None] @ T_tgt_i


def src_tgt_from_snippet(T_first_i: np.ndarray, target_index: int) -> np.ndarray:
    """Inverse of :func:`snippet_from_src_tgt`: T_first_i (n, 4, 4) -> T_src_tgt (n-1, 4, 4)."""
    T_first_i = np.asarray(T_first_i, dtype=np.float64)
    others = [i for i in range(len(T_first_i)) if i != target_index]
    return invert_pose(T_first_i[others]) @ T_first_i[target_index][None]
