"""`sfmwb flow DATA`: DIS optical flow for every (target, source) pair of every snippet.

Writes ``<scene>/flow_dis_L{length}_s{stride}.npz`` per scene (see workbench.dense_flow), the
dense correspondences of the flow-epipolar residual. Scenes whose cache is valid (it matches the
frames on disk and the settings) are skipped unless ``--force``; the scenes are found as by
``sfmwb essential``.
"""

from __future__ import annotations

import argparse

from workbench.cli_types import int_range
from workbench.commands._cache_commands import (
    add_snippet_arguments,
    checked_scenes,
    pair_progress,
    run_on_dataset,
)

NAME = "flow"
HELP = "Dense DIS optical flow (OpenCV) for every snippet pair, cached per scene beside the five-point cache."


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_snippet_arguments(p)
    p.add_argument(
        "--preset",
        choices=["ultrafast", "fast", "medium"],
        default="medium",
        help="DIS preset (default medium)",
    )
    p.add_argument(
        "--finest-scale",
        type=int_range(-1, 10),
        default=0,
        help="finest pyramid level computed, 0 = full resolution (default 0); -1: the preset's own",
    )
    p.add_argument(
        "--refine-iterations",
        type=int_range(0),
        default=None,
        help="variational refinement iterations per level (default: the preset's)",
    )
    p.add_argument("--force", action="store_true", help="recompute scenes whose cache is valid")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    return run_on_dataset(args, NAME, _run)


def _run(args) -> int:
    from workbench.data.snippets import snippet_pairs
    from workbench.dense_flow import check_flow_cache, compute_flows, write_flow_cache
    from workbench.flow_kernels import FlowConfig

    config = FlowConfig(
        preset=args.preset,
        finest_scale=None if args.finest_scale == -1 else args.finest_scale,
        variational_iterations=args.refine_iterations,
    )
    config.validate("sfmwb flow")
    scenes = checked_scenes(args.data)
    todo = [
        s for s in scenes if args.force or check_flow_cache(s, args.length, args.stride, config) is not None
    ]
    total = sum(len(snippet_pairs(len(s), args.length, args.stride)) for s in todo)
    bar = pair_progress(total, "DIS flow", args.no_progress)
    try:
        for scene in todo:
            pairs = snippet_pairs(len(scene), args.length, args.stride)
            flows = compute_flows(scene, pairs, config)
            write_flow_cache(scene, args.length, args.stride, pairs, flows, config)
            bar.update(len(pairs))
    finally:
        bar.close()
    print(
        f"{len(todo)} scene(s) computed, {len(scenes) - len(todo)} skipped (cache valid); "
        f"{total} pairs of DIS flow ({config.preset}, finest scale {config.finest_scale})"
    )
    return 0
