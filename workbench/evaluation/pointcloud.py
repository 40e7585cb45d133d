"""Point-cloud comparison of predicted and ground-truth depth (open3d), and PLY export.

Per frame: the predicted depth (median-scaled to the ground truth, as the depth metrics are) and
the ground truth are back-projected with the same K into the camera frame, then

- ``pred_to_gt`` / ``gt_to_pred``: mean nearest-neighbour distance (metres) from each cloud to
  the other; ``chamfer`` is their average, ``(pred_to_gt + gt_to_pred) / 2``;
- ``icp_fitness`` / ``icp_rmse``: point-to-point ICP of the prediction onto the ground truth
  from the identity, with correspondences within ``icp_threshold`` metres: the fraction of
  predicted points with a correspondence, and the RMSE over those correspondences.

Clouds are voxel-downsampled (``voxel`` metres) before comparison so that dense predictions and
sparse LiDAR weigh alike and the cost stays bounded.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from workbench.geometry_np import backproject_pixels

__all__ = ["PointCloudConfig", "backproject_depth", "compare_clouds", "write_ply", "read_ply_points"]


@dataclasses.dataclass(frozen=True)
class PointCloudConfig:
    voxel: float = 0.1
    """voxel size (metres) of the downsampling before comparison; 0 = none."""
    icp_threshold: float = 0.5
    """maximum correspondence distance of ICP (metres)."""
    icp_iterations: int = 30
    max_points: int = 50000
    """at most this many points per cloud after downsampling (regular subsampling beyond)."""


def backproject_depth(
    depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None, rgb: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """depth (H, W) metres, K (3, 3), mask (H, W) bool (default depth > 0), rgb (H, W, 3) uint8
    -> (points (N, 3) float64 camera frame, colours (N, 3) uint8 or None)."""
    depth = np.asarray(depth, dtype=np.float64)
    H, W = depth.shape
    m = (depth > 0) & np.isfinite(depth)
    if mask is not None:
        m &= mask
    v, u = np.nonzero(m)
    pts = backproject_pixels(u, v, depth[v, u], K)  # (N, 3)
    cols = None if rgb is None else np.asarray(rgb)[v, u].astype(np.uint8)
    return pts, cols


def _o3d_cloud(points: np.ndarray, cfg: PointCloudConfig):
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if cfg.voxel > 0:
        pc = pc.voxel_down_sample(cfg.voxel)
    n = len(pc.points)
    if n > cfg.max_points:
        pc = pc.select_by_index(np.linspace(0, n - 1, cfg.max_points).astype(int).tolist())
    return pc


def compare_clouds(
    pred: np.ndarray, gt: np.ndarray, cfg: PointCloudConfig = PointCloudConfig()
) -> dict[str, float]:
    """pred (N, 3), gt (M, 3) -> chamfer, pred_to_gt, gt_to_pred, icp_fitness, icp_rmse, n_pred, n_gt."""
    import open3d as o3d

    if len(pred) == 0 or len(gt) == 0:
        nan = float("nan")
        return {
            "chamfer": nan,
            "pred_to_gt": nan,
            "gt_to_pred": nan,
            "icp_fitness": nan,
            "icp_rmse": nan,
            "n_pred": len(pred),
            "n_gt": len(gt),
        }
    p, g = _o3d_cloud(pred, cfg), _o3d_cloud(gt, cfg)
    d_pg = np.asarray(p.compute_point_cloud_distance(g))
    d_gp = np.asarray(g.compute_point_cloud_distance(p))
    reg = o3d.pipelines.registration.registration_icp(
        p,
        g,
        cfg.icp_threshold,
        np.eye(4),
        o3d.pipelines.registration.TransformationEstimationPointToPoint(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=cfg.icp_iterations),
    )
    return {
        "chamfer": float((d_pg.mean() + d_gp.mean()) / 2),
        "pred_to_gt": float(d_pg.mean()),
        "gt_to_pred": float(d_gp.mean()),
        "icp_fitness": float(reg.fitness),
        "icp_rmse": float(reg.inlier_rmse) if reg.fitness > 0 else float("nan"),
        "n_pred": len(p.points),
        "n_gt": len(g.points),
    }


def write_ply(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> Path:
    """Binary little-endian PLY (float32 x y z, optional uint8 red green blue), written atomically."""
    from workbench.atomic import atomic_write_bytes

    pts = np.asarray(points, dtype="<f4").reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(len(pts), dtype=fields)
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    if colors is not None:
        c = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
        rec["red"], rec["green"], rec["blue"] = c[:, 0], c[:, 1], c[:, 2]
    header = [
        "ply",
        "format binary_little_endian 1.0",
        f"element vertex {len(pts)}",
        "property float x",
        "property float y",
        "property float z",
    ]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header.append("end_header")
    return atomic_write_bytes(path, ("\n".join(header) + "\n").encode("ascii") + rec.tobytes())


def read_ply_points(path: str | Path) -> np.ndarray:
    """(N, 3) points of a PLY file (via open3d)."""
    import open3d as o3d

    return np.asarray(o3d.io.read_point_cloud(str(path)).points)
