"""`sfmwb prepare kitti-odometry`: KITTI odometry sequences (workbench.data.kitti) into sequence
folders, one per sequence (one per run of consecutive frames in a trimmed copy), with the poses
of camera ``cam`` (camera 0's poses moved by the rectified baseline of P_cam). With a ``motion``
config each run is thinned of static and slow frames (workbench.data.static_frames)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.data import kitti
from workbench.data.folders import check_image_file, read_image
from workbench.data.prepare.common import (
    DEFAULT_CONFIG,
    PrepareConfig,
    PrepareReport,
    consecutive_runs,
    thin_frames,
)
from workbench.data.prepare.scene_writing import check_kept_scene, kept_existing, write_prepared_scene
from workbench.data.prepare.split_lists import existing_scenes, write_splits
from workbench.data.static_frames import MotionConfig

__all__ = ["prepare_kitti_odometry"]


def prepare_kitti_odometry(
    root: Path,
    out: Path,
    cfg: PrepareConfig = DEFAULT_CONFIG,
    sequences: Sequence[str] | None = None,
    cam: int = 2,
    val_sequences: Sequence[str] | None = None,
    motion: MotionConfig | None = None,
) -> PrepareReport:
    """KITTI odometry sequences (official layout, or one trimmed sequence folder) into scenes
    named by sequence (``NN``, ``NN_<k>`` for each run of consecutive frames of a trimmed copy);
    `motion`: thin static / slow frames (module docstring; off for a pose evaluation on the
    prepared folders that must keep the protocol's consecutive snippets)."""
    root, out = Path(root), Path(out)
    if (root / "sequences").is_dir():
        names = (
            list(sequences)
            if sequences
            else sorted(p.name for p in (root / "sequences").iterdir() if p.is_dir())
        )
        seqs = [kitti.find_odometry_sequence(root, s, cam) for s in names]
    else:
        seqs = [kitti.find_odometry_sequence(root, sequences[0] if sequences else None, cam)]
    report = PrepareReport(out=out)
    val_scenes = []
    for seq in seqs:
        report.notes.append(f"sequence {seq.name}: K from {seq.K_source}")
        poses = None
        if seq.poses is not None:
            # poses are camera 0's; camera `cam` sits at t_cam = K^-1 P[:, 3] in camera 0's frame
            calib = seq.image_dir.parent / "calib.txt"
            T_cam0_camk = np.eye(4)
            if calib.is_file():
                P = kitti.read_odometry_calib(calib).P[cam]
                T_cam0_camk[:3, 3] = -np.linalg.solve(P[:, :3], P[:, 3])
            poses = seq.poses @ T_cam0_camk
        by_frame = dict(zip(seq.frames, seq.image_paths, strict=True))
        runs = [r for r in consecutive_runs(seq.frames) if len(r) >= cfg.min_run]
        for k, run in enumerate(runs):
            name = seq.name + (f"_{k}" if len(runs) > 1 else "")
            if kept_existing(out, name, cfg, report):
                check_kept_scene(out / name, seq.K, check_image_file(by_frame[run[0]]), cfg)
                continue
            run = thin_frames(
                run, lambda fid, b=by_frame: read_image(b[fid]), seq.K, motion, name, cfg, report
            )
            if not run:
                continue

            def load(fid, by_frame=by_frame, poses=poses):
                return read_image(by_frame[fid]), (None if poses is None else poses[fid]), None

            write_prepared_scene(
                out,
                name,
                seq.K,
                run,
                load,
                cfg,
                report,
                sources=[f"{f:06d}" for f in run],
                originals=[by_frame[f] for f in run],
                frame_path=by_frame.__getitem__,
            )
            if val_sequences and seq.name in val_sequences:
                val_scenes.append(name)
        if not runs:
            report.notes.append(f"sequence {seq.name}: no run of {cfg.min_run} consecutive frames")
    write_splits(out, existing_scenes(out), cfg, val=val_scenes or None, report=report)
    return report
