"""sfmwb demo: the built-in synthetic world end to end (see workbench/demo.py)."""

from __future__ import annotations

import argparse

from workbench.cli_types import int_range, output_dir, text
from workbench.demo import DEMO_VARIANTS  # imports no torch: --help stays fast

NAME = "demo"
HELP = (
    "run the whole pipeline on the synthetic world: generate, five-point, train ours and "
    "sfmlearner-pytorch (--variants for others), evaluate"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--quick", action="store_true", help="a tiny schedule (under 3 minutes): what the tests run"
    )
    p.add_argument(
        "--out",
        type=output_dir,
        default="demo-out",
        help="folder for data, runs and reports (default demo-out)",
    )
    p.add_argument(
        "--recordings",
        type=output_dir,
        default="recordings",
        help="folder for the .rrd files (default recordings)",
    )
    p.add_argument(
        "--steps", type=int_range(1), default=None, help="training steps per variant (default: the preset's)"
    )
    p.add_argument(
        "--variants",
        type=text("comma-separated variant names"),
        default=",".join(DEMO_VARIANTS),
        help="comma-separated variants to train side by side and compare (default: %(default)s; e.g. "
        "add ours-flow: one training per core, so a third variant on 2 cores adds about half the "
        "training time)",
    )


def run(args: argparse.Namespace) -> int:
    import dataclasses
    from pathlib import Path

    from workbench.demo import SCHEDULES, run_demo
    from workbench.errors import WorkbenchError

    cfg = SCHEDULES["quick" if args.quick else "full"]
    if args.steps is not None:
        if args.steps < 1:
            raise WorkbenchError(f"--steps must be at least 1, got {args.steps}")
        cfg = dataclasses.replace(cfg, steps=args.steps)
    from workbench.training.config import VARIANT_NAMES

    variants = tuple(v for v in args.variants.split(",") if v)
    unknown = [v for v in variants if v not in VARIANT_NAMES]
    if not variants or unknown or len(set(variants)) != len(variants):
        raise WorkbenchError(
            f"--variants {args.variants!r}: give distinct names from {', '.join(VARIANT_NAMES)}"
        )
    tag = "demo-quick" if args.quick else "demo"
    run_demo(cfg, Path(args.out), Path(args.recordings), tag=tag, variants=variants)
    return 0
