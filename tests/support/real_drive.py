"""The real KITTI drive of ../shared/data/kitti_raw_0926, cut to its first frames and prepared
small, for the tests of the app, the figure script and the screenshots on real data."""

from __future__ import annotations

from pathlib import Path

import pytest

DRIVE = "2011_09_26/2011_09_26_drive_0000_sync"


def small_drive(shared: Path, out: Path, frames: int) -> Path:
    """A KITTI raw tree of the drive's first `frames` frames (links into `shared`, which is only
    read) -> its root; skips the test where the drive is absent."""
    src = shared / "kitti_raw_0926" / DRIVE
    if not src.is_dir():
        pytest.skip(f"{src} is absent")
    day = out / DRIVE.split("/")[0]
    for sub, ext in (("image_02/data", "png"), ("velodyne_points/data", "bin")):
        (out / DRIVE / sub).mkdir(parents=True)
        for i in range(frames):
            f = src / sub / f"{i:010d}.{ext}"
            if f.is_file():
                (out / DRIVE / sub / f.name).symlink_to(f)
    for calib in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
        (day / calib).symlink_to(src.parent / calib)
    return out


def prepared_drive(shared: Path, base: Path, frames: int = 5) -> tuple[Path, Path]:
    """The first `frames` frames prepared at 128x416 (every frame kept: --min-parallax 0; the
    Velodyne depth of every third), with the five-point and flow caches, and an untrained `ours`
    checkpoint at 32x96 -> (dataset root, checkpoint)."""
    from losses.variants import variant_config
    from support.checkpoints import random_checkpoint
    from workbench.cli import main

    raw = small_drive(shared, base / "raw", frames)
    data = base / "data"
    argv = ["prepare", "kitti-raw", str(raw), "--out", str(data), "--cams", "2", "--min-parallax", "0"]
    assert main([*argv, "--height", "128", "--width", "416"]) == 0
    assert main(["essential", str(data), "--workers", "1", "--no-progress"]) == 0
    assert main(["flow", str(data), "--no-progress"]) == 0
    arch = {
        "depth_net": "DispNet",
        "depth_batch_norm": False,
        "normalize_output": bool(variant_config("ours").normalize_disp),
        "pose_net": "PoseNet",
        "pose_batch_norm": False,
        "num_views": 3,
    }
    ckpt = random_checkpoint(base / "run" / "best.pt", 32, 96, variant="ours", step=1, arch=arch)
    return data, ckpt
