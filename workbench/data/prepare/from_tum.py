"""`sfmwb prepare tum`: a TUM RGB-D sequence (workbench.data.tum) into sequence folders: the
frames with an associated ground-truth pose (and depth, when depth.txt exists), every
``stride``-th, cut where a frame lacks them; ``depth/`` (nearest-neighbour resized, metres) and
``poses.txt`` kept."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.data import tum
from workbench.data.folders import read_image
from workbench.data.prepare.common import DEFAULT_CONFIG_4_3, PrepareConfig, PrepareReport, strided_runs
from workbench.data.prepare.scene_writing import write_prepared_scene
from workbench.data.prepare.split_lists import existing_scenes, write_splits
from workbench.errors import WorkbenchError

__all__ = ["prepare_tum"]


def prepare_tum(
    root: Path,
    out: Path,
    cfg: PrepareConfig = DEFAULT_CONFIG_4_3,
    stride: int = 1,
    K: np.ndarray | None = None,
    name: str | None = None,
) -> PrepareReport:
    """A TUM RGB-D sequence into a sequence folder with depth/ and poses.txt ground truth."""
    root, out = Path(root), Path(out)
    if stride < 1:
        raise WorkbenchError(f"prepare tum --stride: must be at least 1, got {stride}")
    seq = tum.load_tum(root)
    if K is None:
        K = tum.intrinsics_for(root)
        if K is None:
            raise WorkbenchError(
                f"{root}: the folder name does not say which TUM camera (fr1/fr2/fr3); "
                "give --fx --fy --cx --cy or --intrinsics"
            )
    has_depth_list = (root / "depth.txt").is_file()
    usable = [
        i
        for i in range(len(seq))
        if seq.has_pose[i] and (seq.depth_paths[i] is not None or not has_depth_list)
    ]
    if not usable:
        raise WorkbenchError(f"{root}: no frame has an associated ground-truth pose (groundtruth.txt)")
    # every `stride`-th frame of the original numbering, cut where a frame lacks ground truth
    named_runs = strided_runs(usable, usable[0], stride, cfg.min_run, name or root.name)
    if not named_runs:
        raise WorkbenchError(f"{root}: fewer than {cfg.min_run} usable frames at stride {stride}")
    report = PrepareReport(out=out)
    report.notes.append(f"{len(seq) - len(usable)} of {len(seq)} frames lack ground truth and were left out")
    for scene, run in named_runs:

        def load(i):
            d = tum.read_depth_png(seq.depth_paths[i]) if seq.depth_paths[i] is not None else None
            return read_image(seq.rgb_paths[i]), seq.poses[i], d

        write_prepared_scene(
            out,
            scene,
            K,
            run,
            load,
            cfg,
            report,
            sources=[seq.rgb_paths[i].stem for i in run],
            originals=[seq.rgb_paths[i] for i in run],
            frame_path=seq.rgb_paths.__getitem__,
        )
    write_splits(out, existing_scenes(out), cfg)
    return report
