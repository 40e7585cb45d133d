"""`sfmwb essential DATA`: the five-point step for every (target, source) pair of every snippet.

Writes ``<scene>/essential_L{length}_s{stride}.npz`` per scene (see workbench.fivepoint), in
parallel over processes, with a progress bar. Scenes whose cache is valid (it matches the frames,
image size and K on disk and the settings) are skipped unless ``--force``. ``--json OUT`` also
writes one record per pair: scene, target, source, status, inliers, E, R, t.
"""

from __future__ import annotations

import argparse

from workbench.cli_types import finite_float, int_range, output_file, parsed
from workbench.commands._cache_commands import (
    add_snippet_arguments,
    checked_scenes,
    pair_progress,
    run_on_dataset,
)

NAME = "essential"
HELP = "Five-point essential matrices (SIFT + RANSAC) for every snippet pair, cached per scene."

_CHUNK_TARGETS = 48  # targets per work unit: big enough to share SIFT between pairs, small for balance


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_snippet_arguments(p)
    p.add_argument(
        "--workers", type=int_range(1), default=2, help="worker processes (default 2; 1 = in this process)"
    )
    p.add_argument("--force", action="store_true", help="recompute scenes whose cache is valid")
    p.add_argument(
        "--json",
        metavar="OUT",
        type=output_file(),
        default=None,
        help="also write a per-pair JSON report to OUT",
    )
    p.add_argument(
        "--ratio",
        type=finite_float(0.0, 1.0, min_inclusive=False),
        default=0.8,
        help="SIFT ratio test: a match is kept when its distance is below RATIO times the second best's "
        "(default 0.8)",
    )
    p.add_argument(
        "--threshold",
        type=finite_float(0.0, min_inclusive=False),
        default=1.0,
        help="RANSAC threshold in pixels (default 1.0)",
    )
    p.add_argument(
        "--size",
        type=parsed(_frame_size, "original, prepared or HxW"),
        default="original",
        metavar="original|prepared|HxW",
        help="the frames E is computed from: 'original' (default: the full-size frames `sfmwb prepare` "
        "made the scene from, recorded in its originals.json; a scene without one is its own "
        "original), 'prepared' (the frames as stored), or HxW (the originals resized, e.g. 128x416). "
        "E in normalised coordinates holds for the prepared frames whatever the size; the RANSAC "
        "threshold is in pixels of these frames",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _frame_size(text: str):
    """argparse type of --size (workbench.data.originals.parse_size)."""
    from workbench.data.originals import parse_size

    try:
        return parse_size(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _work(scene, pairs, config, frames):
    """Worker: five-point estimates of some pairs of one scene (picklable in, picklable out)."""
    import cv2

    from workbench.fivepoint import compute_pairs

    cv2.setNumThreads(1)
    return compute_pairs(scene, pairs, config, frames)


def _cache_reason(scene, length, stride, config, frames) -> str | None:
    """Why the scene's cache must be (re)computed for these frames, or None when it is valid."""
    from workbench.errors import WorkbenchError
    from workbench.fivepoint import load_essential_cache

    try:
        have = load_essential_cache(scene, length, stride, config).meta.get("e_frames")
    except WorkbenchError as e:
        return str(e)
    if have != frames.fingerprint():
        return f"computed from other frames ({have}), --size asks for {frames.fingerprint()}"
    return None


def _records(scene, cache):
    return [
        {
            "scene": scene.name,
            "target": int(t),
            "source": int(s),
            "status": int(st),
            "status_name": _status_name(int(st)),
            "inliers": int(n),
            "E": E.tolist(),
            "R": R.tolist(),
            "t": tv.tolist(),
        }
        for t, s, st, n, E, R, tv in zip(
            cache.targets, cache.sources, cache.status, cache.inliers, cache.E, cache.R, cache.t, strict=True
        )
    ]


def _status_name(code: int) -> str:
    from workbench.fivepoint_kernels import STATUS_NAMES

    return STATUS_NAMES.get(code, "unknown")


def run(args) -> int:
    return run_on_dataset(args, NAME, _run)


def _run(args) -> int:
    import multiprocessing as mp
    import sys
    from collections import Counter
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from pathlib import Path

    from tqdm import tqdm

    from workbench.atomic import atomic_write_json
    from workbench.data.originals import frame_source
    from workbench.data.snippets import snippet_pairs
    from workbench.errors import WorkbenchError
    from workbench.fivepoint import load_essential_cache, write_essential_cache
    from workbench.fivepoint_kernels import STATUS_NAMES, FivePointConfig

    if args.workers < 1:
        raise WorkbenchError(f"--workers must be at least 1, got {args.workers}")
    if args.json:
        from workbench.atomic import check_file_target

        check_file_target(args.json)  # before the work, not after it
    config = FivePointConfig(ratio=args.ratio, ransac_threshold_px=args.threshold)
    scenes = checked_scenes(args.data)
    # where each scene's frames are read (originals by default), checked before any work
    frames = {scene.path: frame_source(scene, args.size) for scene in scenes}
    todo, skipped = [], []
    for scene in scenes:
        if args.force or _cache_reason(scene, args.length, args.stride, config, frames[scene.path]):
            todo.append(scene)
        else:
            skipped.append(scene)

    # Work units: chunks of consecutive targets of one scene (SIFT runs once per frame per chunk).
    units, results = [], {}
    for si, scene in enumerate(todo):
        pairs = snippet_pairs(len(scene), args.length, args.stride)
        results[si] = {}
        if not pairs:
            print(
                f"warning: {scene.path}: {len(scene)} frames, no complete snippet of length {args.length} "
                f"and stride {args.stride}; its cache holds no pairs",
                file=sys.stderr,
            )
        per_target = args.length - 1
        step = _CHUNK_TARGETS * per_target
        for k, start in enumerate(range(0, len(pairs), step)):
            units.append((si, k, pairs[start : start + step]))
        results[si]["n_chunks"] = -(-len(pairs) // step) if pairs else 0

    counts: Counter = Counter()
    done_chunks: dict[int, dict[int, list]] = {si: {} for si in results}

    def finish(si):
        scene = todo[si]
        chunks = done_chunks[si]
        pairs, estimates = [], []
        for k in sorted(chunks):
            pairs += chunks[k][0]
            estimates += chunks[k][1]
        write_essential_cache(scene, args.length, args.stride, pairs, estimates, config, frames[scene.path])
        counts.update(e.status for e in estimates)

    for si in results:
        if results[si]["n_chunks"] == 0:
            finish(si)

    total = sum(len(u[2]) for u in units)
    bar = pair_progress(total, "five-point", args.no_progress)

    def accept(si, k, pairs, out):
        estimates, warnings = out
        for w in warnings:
            tqdm.write(f"warning: {w}", file=sys.stderr)
        done_chunks[si][k] = (pairs, estimates)
        bar.update(len(pairs))
        if len(done_chunks[si]) == results[si]["n_chunks"]:
            finish(si)

    try:
        if args.workers == 1 or len(units) <= 1:
            for si, k, pairs in units:
                accept(si, k, pairs, _work(todo[si], pairs, config, frames[todo[si].path]))
        else:
            ctx = mp.get_context("spawn")  # no fork of a process that may hold OpenCV or torch threads
            from workbench.children import die_with_parent

            with ProcessPoolExecutor(
                max_workers=min(args.workers, len(units)), mp_context=ctx, initializer=die_with_parent
            ) as pool:  # a killed essential leaves no worker running
                futures = {
                    pool.submit(_work, todo[si], pairs, config, frames[todo[si].path]): (si, k, pairs)
                    for si, k, pairs in units
                }
                try:
                    for fut in as_completed(futures):
                        si, k, pairs = futures[fut]
                        accept(si, k, pairs, fut.result())
                except BaseException:  # Ctrl-C, SIGTERM, a failed chunk: drop the queued work
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
    finally:
        bar.close()

    if args.json:
        records = []
        for scene in scenes:
            records += _records(scene, load_essential_cache(scene, args.length, args.stride, config))
        atomic_write_json(
            Path(args.json),
            {
                "data": str(Path(args.data).resolve()),
                "length": args.length,
                "stride": args.stride,
                "status_names": {str(k): v for k, v in STATUS_NAMES.items()},
                "pairs": records,
            },
        )

    summary = ", ".join(f"{STATUS_NAMES[s]} {counts.get(s, 0)}" for s in sorted(STATUS_NAMES))
    print(
        f"{len(todo)} scene(s) computed, {len(skipped)} skipped (cache valid); "
        f"{sum(counts.values())} pairs computed: {summary}"
    )
    return 0
