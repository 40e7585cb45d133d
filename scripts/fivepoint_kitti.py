"""Five-point accuracy on the real KITTI triplet (../shared/data/kitti_odom_06, frames 12-14).

    .venv/bin/python scripts/fivepoint_kitti.py [--size 128x416]

For pairs 12->13, 13->14 and 12->14 (target -> source): rotation error (degrees) and
translation-direction error (degrees) of SIFT + five-point RANSAC against poses/06.txt, at full
resolution (1226x370) and at the training size.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import cv2
import numpy as np
import torch

from workbench.data.folders import read_image, read_poses_file
from workbench.fivepoint_kernels import estimate_essential
from workbench.geometry import relative_pose, scale_intrinsics

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_odom_06"
K_FULL = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])
PAIRS = [(12, 13), (13, 14), (12, 14)]


def errors(T_est: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    dR = T_est[:3, :3] @ T_gt[:3, :3].T
    rot = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    a, b = T_est[:3, 3], T_gt[:3, 3]
    ang = np.degrees(np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1)))
    return float(rot), float(ang)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default="128x416", help="the second resolution, HxW")
    args = ap.parse_args(argv)
    print("command: " + " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]))
    if not DATA.is_dir():
        print(f"error: {DATA} missing", file=sys.stderr)
        return 2
    h, w = (int(v) for v in args.size.split("x"))
    poses = read_poses_file(DATA / "poses" / "06.txt")
    print("| pair | size | status | inliers | rotation error (deg) | translation direction error (deg) |")
    print("|---|---|---|---|---|---|")
    for t, s in PAIRS:
        T_gt = relative_pose(torch.from_numpy(poses[t]), torch.from_numpy(poses[s])).numpy()
        img_t, img_s = (
            read_image(DATA / "image_2" / f"{t:06d}.png"),
            read_image(DATA / "image_2" / f"{s:06d}.png"),
        )
        H, W = img_t.shape[:2]
        for label, (it, is_, K) in {
            f"{W}x{H}": (img_t, img_s, K_FULL),
            f"{w}x{h}": (
                cv2.resize(img_t, (w, h), interpolation=cv2.INTER_AREA),
                cv2.resize(img_s, (w, h), interpolation=cv2.INTER_AREA),
                scale_intrinsics(torch.from_numpy(K_FULL), w / W, h / H).numpy(),
            ),
        }.items():
            est = estimate_essential(it, is_, K)
            if not est.ok:
                print(f"| {t}->{s} | {label} | {est.status_name} | {est.inliers} | - | - |")
                continue
            rot, ang = errors(est.T_src_tgt, T_gt)
            print(f"| {t}->{s} | {label} | ok | {est.inliers} | {rot:.3f} | {ang:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
