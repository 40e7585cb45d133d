"""The OXTS camera poses of a KITTI raw drive against two independent estimates of each step.

    .venv/bin/python scripts/oxts_check.py DRIVE_FOLDER [--cam 2] [--no-icp] [--every N]

DRIVE_FOLDER is ``<date>/<date>_drive_<nnnn>_sync`` of a KITTI raw tree, with ``image_0X/data``,
``oxts/data`` and (for ICP) ``velodyne_points/data``; the calibration files are one level up.
For every pair of consecutive frames (target t, source t + N) the OXTS motion ``T_src_tgt`` of
camera X (workbench.data.oxts, what ``sfmwb prepare kitti-raw`` writes to poses.txt) is compared
with

- the five-point estimate from the two full-size images (workbench.fivepoint_kernels.estimate_essential,
  K of P_rect_0X): its rotation, and its translation direction (it has no scale),
- ICP between the two velodyne scans (open3d point-to-plane, from the identity, coarse to fine),
  moved into camera X's frame with the same calibration: rotation and translation direction,
- and the five-point estimate against ICP (the two share no OXTS value).

Printed: per method the pairs it gave a pose for and the median / max of the rotation
difference (the angle of ``R_est R_oxts^T``, degrees) and of the angle between the
translation directions (degrees), and the OXTS step's median length and rotation.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from workbench.data import kitti, oxts
from workbench.data.folders import read_image
from workbench.evaluation.pose import rotation_angle, translation_angle
from workbench.geometry_np import relative_pose


def oxts_steps(drive: Path, cam: int, frames: list[int], every: int) -> tuple[np.ndarray, dict]:
    """T_src_tgt (P, 4, 4) of camera `cam` from OXTS for the pairs (f, f + every), and the
    calibration the other methods need."""
    date_dir = drive.parent
    cal = kitti.read_cam_to_cam(date_dir / "calib_cam_to_cam.txt", cam)
    T_cam0_velo = kitti.read_velo_to_cam(date_dir / "calib_velo_to_cam.txt")
    T_velo_imu = kitti.read_imu_to_velo(date_dir / "calib_imu_to_velo.txt")
    T_world_imu = oxts.poses_from_oxts(oxts.read_oxts_drive(drive, frames))
    T_first_cam = oxts.camera_poses_from_oxts(T_world_imu, T_velo_imu, T_cam0_velo, cal.R_rect_00, cal.P_rect)
    steps = relative_pose(T_first_cam[:-every], T_first_cam[every:])  # T_src_tgt, tgt = f, src = f + every
    T_cam_velo = oxts.camera_from_imu(T_velo_imu, T_cam0_velo, cal.R_rect_00, cal.P_rect) @ np.linalg.inv(
        T_velo_imu
    )
    return steps, {"K": cal.K, "T_cam_velo": T_cam_velo}


def five_point_steps(drive: Path, cam: int, frames: list[int], every: int, K: np.ndarray) -> list:
    """The five-point T_src_tgt (4, 4, unit translation) of each pair, None where it failed."""
    from workbench.fivepoint_kernels import estimate_essential

    imgs = [read_image(kitti.resolve_raw_image(drive, cam, f)) for f in frames]
    out = []
    for k in range(len(frames) - every):
        est = estimate_essential(imgs[k], imgs[k + every], K)
        out.append(est.T_src_tgt if est.ok else None)
    return out


def icp_steps(drive: Path, frames: list[int], every: int, T_cam_velo: np.ndarray) -> list:
    """ICP T_src_tgt of each pair in the camera's frame (velodyne scan t registered onto t + every)."""
    import open3d as o3d

    reg = o3d.pipelines.registration

    def cloud(f):
        pts = kitti.read_velodyne(drive / "velodyne_points" / "data" / f"{f:010d}.bin")[:, :3].astype(
            np.float64
        )
        pts = pts[np.linalg.norm(pts, axis=1) > 3.0]  # the car itself and the nearest returns
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(0.15)
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.6, max_nn=30))
        return pc

    clouds = [cloud(f) for f in frames]
    out = []
    for k in range(len(frames) - every):
        T = np.eye(4)
        for dist in (2.0, 1.0, 0.4, 0.15):  # coarse to fine, from no motion
            T = reg.registration_icp(
                clouds[k], clouds[k + every], dist, T, reg.TransformationEstimationPointToPlane(),
                reg.ICPConvergenceCriteria(max_iteration=60),
            ).transformation  # fmt: skip
        # T maps scan t's points into scan t + every's frame: the velodyne's T_src_tgt
        out.append(T_cam_velo @ T @ np.linalg.inv(T_cam_velo))
    return out


def _azimuth_elevation(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Degrees of camera-frame directions (P, 3) (x right, y down, z forward) to the right of and
    above the optical axis."""
    az = np.degrees(np.arctan2(t[:, 0], t[:, 2]))
    return az, np.degrees(np.arctan2(-t[:, 1], np.hypot(t[:, 0], t[:, 2])))


def compare(name: str, est: list, ref: np.ndarray) -> str:
    """One line: the pairs `est` has a pose for, and its rotation and translation-direction
    differences from `ref` (T_src_tgt (P, 4, 4)); the mean signed azimuth / elevation offset of
    the direction says whether a difference is a bias (a yaw or pitch offset) or noise."""
    ok = [k for k, T in enumerate(est) if T is not None]
    if not ok:
        return f"{name:>11}: no pair estimated"
    E = np.stack([est[k] for k in ok])
    R = ref[ok]
    rot = np.degrees(rotation_angle(E[:, :3, :3] @ np.swapaxes(R[:, :3, :3], 1, 2)))
    ang = np.degrees(translation_angle(E[:, :3, 3], R[:, :3, 3]))
    (az_e, el_e), (az_r, el_r) = _azimuth_elevation(E[:, :3, 3]), _azimuth_elevation(R[:, :3, 3])
    d_az = (az_e - az_r + 180.0) % 360.0 - 180.0  # a backward step sits at +-180 degrees
    return (
        f"{name:>11}: {len(ok):3d}/{len(est)} pairs  rotation difference median {np.median(rot):.3f} "
        f"max {np.max(rot):.3f} deg  translation direction median {np.nanmedian(ang):.3f} "
        f"max {np.nanmax(ang):.3f} deg (mean offset: azimuth {np.mean(d_az):+.3f}, "
        f"elevation {np.mean(el_e - el_r):+.3f} deg)"
    )


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("drive", type=Path, help="<date>/<date>_drive_<nnnn>_sync folder of a KITTI raw tree")
    ap.add_argument("--cam", type=int, default=2, help="rectified camera (default 2)")
    ap.add_argument("--every", type=int, default=1, help="frame step of a pair (default 1)")
    ap.add_argument("--no-icp", action="store_true", help="leave out the velodyne ICP")
    args = ap.parse_args(argv)
    from workbench.study.scripts import exit_status

    return exit_status(lambda: _check(args))


def _check(args: argparse.Namespace) -> None:
    from workbench.errors import WorkbenchError

    frames = kitti.raw_frame_ids(args.drive, args.cam)
    if len(frames) <= args.every:
        raise WorkbenchError(f"{args.drive}: {len(frames)} frames, too few for a step of {args.every}")
    ref, calib = oxts_steps(args.drive, args.cam, frames, args.every)
    print(f"{args.drive}: {len(frames)} frames of image_{args.cam:02d}, {len(ref)} pairs, step {args.every}")
    step_m = np.linalg.norm(ref[:, :3, 3], axis=1)
    step_deg = np.degrees(rotation_angle(ref[:, :3, :3]))
    print(
        f"       OXTS: step median {np.median(step_m):.3f} m (min {step_m.min():.3f}, max "
        f"{step_m.max():.3f}), rotation median {np.median(step_deg):.3f} deg (max {step_deg.max():.3f})"
    )
    fp = five_point_steps(args.drive, args.cam, frames, args.every, calib["K"])
    print(compare("five-point", fp, ref))
    if not args.no_icp:
        icp = icp_steps(args.drive, frames, args.every, calib["T_cam_velo"])
        print(compare("ICP", icp, ref))
        # the image and the scan estimates against each other: they share no OXTS value
        both = [k for k in range(len(ref)) if fp[k] is not None]
        print(compare("5pt vs ICP", [fp[k] for k in both], np.stack([icp[k] for k in both])))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
