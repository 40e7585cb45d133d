"""`sfmwb prepare 7scenes`: a Microsoft 7-Scenes sequence (workbench.data.sevenscenes) into
sequence folders, every ``stride``-th frame; ``poses.txt`` and ``depth/`` (metres,
nearest-neighbour resized; only for the kept frames that have a depth PNG: the samples have one
every fourth frame) kept; K from ``camera-intrinsics.txt``. Its depth is not registered to the
colour images. With a ``motion`` config each run is thinned of static and slow frames
(workbench.data.static_frames)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.data import sevenscenes
from workbench.data.folders import check_intrinsics, read_image, read_matrix
from workbench.data.prepare.common import (
    DEFAULT_CONFIG_4_3,
    PrepareConfig,
    PrepareReport,
    strided_runs,
    thin_frames,
)
from workbench.data.prepare.scene_writing import check_kept_scene, kept_existing, write_prepared_scene
from workbench.data.prepare.split_lists import existing_scenes, write_splits
from workbench.data.static_frames import MotionConfig
from workbench.errors import WorkbenchError

__all__ = ["prepare_sevenscenes"]


def _check_sevenscenes_frames(seq: sevenscenes.SevenScenesSequence, idx: Sequence[int]) -> tuple[int, int]:
    """Every file of the frames `idx` whole and consistent before anything is written: poses
    4x4 rigid, colour images whole and of one size, depth PNGs of that size. -> (H, W)."""
    from workbench.data.folders import check_image_file

    size = check_image_file(seq.color_paths[idx[0]])
    for i in idx:
        sevenscenes.read_pose(seq.pose_paths[i])
        got = check_image_file(seq.color_paths[i])
        if got != size:
            raise WorkbenchError(
                f"{seq.color_paths[i]}: colour frame is {got[1]}x{got[0]}, "
                f"the sequence's are {size[1]}x{size[0]}"
            )
        if seq.depth_paths[i] is not None:
            got = check_image_file(seq.depth_paths[i])
            if got != size:
                raise WorkbenchError(
                    f"{seq.depth_paths[i]}: depth is {got[1]}x{got[0]}, "
                    f"the colour frames are {size[1]}x{size[0]}"
                )
    return size


def prepare_sevenscenes(
    seq_dir: Path,
    out: Path,
    cfg: PrepareConfig = DEFAULT_CONFIG_4_3,
    stride: int = 8,
    K: np.ndarray | None = None,
    name: str | None = None,
    motion: MotionConfig | None = None,
    first: int | None = None,
    last: int | None = None,
    phases: bool = False,
) -> PrepareReport:
    """A 7-Scenes sequence folder into a sequence folder with poses.txt and depth/ (the kept
    frames that have a depth PNG). K: at the original size; None reads camera-intrinsics.txt
    (in the sequence folder or one level up). The scene is named ``<scene>_<seq>`` (e.g.
    ``kitchen_seq-01``) unless `name` is given. Every kept frame's files are checked before
    anything is written (WorkbenchError naming the first damaged one).

    first, last: the frame numbers (original numbering, both kept) of the part to prepare (None:
    the sequence's first / last). phases: one scene per phase of the stride (``NAME_p0`` from
    frame `first`, ``NAME_p1`` from `first` + 1, ...), so that every frame of the part is in
    exactly one scene and each scene still steps `stride` frames (at stride 5 a 600-frame part
    gives 5 scenes of 120 frames; without it 480 of the 600 frames are left out)."""
    seq_dir, out = Path(seq_dir), Path(out)
    if stride < 1:
        raise WorkbenchError(f"prepare 7scenes --stride: must be at least 1, got {stride}")
    seq = sevenscenes.load_sevenscenes(seq_dir)
    lo = seq.frames[0] if first is None else first
    hi = seq.frames[-1] if last is None else last
    if lo > hi:
        raise WorkbenchError(f"prepare 7scenes --first {lo} --last {hi}: the first frame is after the last")
    frames = [f for f in seq.frames if lo <= f <= hi]
    if not frames:
        raise WorkbenchError(
            f"{seq_dir}: no frame numbered {lo}..{hi} (the sequence has {seq.frames[0]}..{seq.frames[-1]})"
        )
    if K is None:
        path = sevenscenes.find_intrinsics(seq_dir)
        K = check_intrinsics(read_matrix(path, (3, 3)), path)
    at = {f: i for i, f in enumerate(seq.frames)}
    base = name or f"{seq_dir.resolve().parent.name}_{seq_dir.name}"
    # every `stride`-th frame of the original numbering (from `lo`, or from each phase's start);
    # a gap in the numbering ends a run
    named_runs = []
    for phase in range(stride if phases else 1):
        stem = f"{base}_p{phase}" if phases else base
        named_runs += strided_runs(frames, lo + phase, stride, cfg.min_run, stem)
    if not named_runs:
        raise WorkbenchError(f"{seq_dir}: fewer than {cfg.min_run} frames at stride {stride} in {lo}..{hi}")
    size = _check_sevenscenes_frames(seq, [at[f] for _, r in named_runs for f in r])
    report = PrepareReport(out=out)
    for scene, run in named_runs:
        if kept_existing(out, scene, cfg, report):
            check_kept_scene(out / scene, K, size, cfg)
            continue
        run = thin_frames(run, lambda f: read_image(seq.color_paths[at[f]]), K, motion, scene, cfg, report)
        if not run:
            continue

        def load(f):
            i = at[f]
            d = seq.depth_paths[i]
            depth = None if d is None else sevenscenes.read_depth_png(d, size)
            return read_image(seq.color_paths[i]), sevenscenes.read_pose(seq.pose_paths[i]), depth

        originals = [seq.color_paths[at[f]] for f in run]
        if write_prepared_scene(
            out,
            scene,
            K,
            run,
            load,
            cfg,
            report,
            sources=[f"frame-{f:06d}" for f in run],
            originals=originals,
            frame_path=lambda f: seq.color_paths[at[f]],
        ):
            n_depth = sum(seq.depth_paths[at[f]] is not None for f in run)
            report.notes.append(
                f"{scene}: depth for {n_depth} of {len(run)} frames (the frames with a depth PNG; "
                "not registered to the colour images)"
            )
    write_splits(out, existing_scenes(out), cfg, report=report)
    return report
