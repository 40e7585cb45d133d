"""sfmwb demo: the built-in synthetic world end to end (see workbench/demo.py)."""

from __future__ import annotations

import argparse

NAME = "demo"
HELP = (
    "run the whole pipeline on the synthetic world: generate, five-point, train ours and sfmlearner, evaluate"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--quick", action="store_true", help="a tiny schedule (under 3 minutes): what the tests run"
    )
    p.add_argument("--out", default="demo-out", help="folder for data, runs and reports (default demo-out)")
    p.add_argument(
        "--recordings", default="recordings", help="folder for the .rrd files (default recordings)"
    )
    p.add_argument(
        "--steps", type=int, default=None, help="training steps per variant (default: the preset's)"
    )


def run(args: argparse.Namespace) -> int:
    import dataclasses
    from pathlib import Path

    from workbench.demo import PRESETS, run_demo
    from workbench.errors import WorkbenchError

    cfg = PRESETS["quick" if args.quick else "full"]
    if args.steps is not None:
        if args.steps < 1:
            raise WorkbenchError(f"--steps must be at least 1, got {args.steps}")
        cfg = dataclasses.replace(cfg, steps=args.steps)
    run_demo(cfg, Path(args.out), Path(args.recordings), tag="demo-quick" if args.quick else "demo")
    return 0
