"""Frames per second of the synthetic world (`sfmwb synth`), at 128x416 by default.

Prints the median over several runs of: the whole pipeline (scene build, render, flow both
ways, writing every file of the folders layout) and the rendering alone, and its own command
line. Run: .venv/bin/python benchmarks/synth_fps.py [--frames 60] [--runs 3]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--moving", type=int, default=3)
    p.add_argument("--layout", default="folders", choices=["folders", "kitti-raw", "kitti-odometry"])
    args = p.parse_args(argv)

    from workbench.data.synth import SynthConfig, generate, render_scene

    cfg = SynthConfig(
        scenes=1,
        frames=args.frames,
        height=args.height,
        width=args.width,
        moving=args.moving,
        layout=args.layout,
    )
    total, render_only, build, cpu_total, cpu_render = [], [], [], [], []
    for run in range(args.runs):
        cfg_run = SynthConfig(**{**cfg.__dict__, "seed": run})
        out = Path(tempfile.mkdtemp(prefix="synth_fps."))
        try:
            t, c = time.perf_counter(), time.process_time()
            generate(out / "data", cfg_run)
            total.append(args.frames / (time.perf_counter() - t))
            cpu_total.append((time.process_time() - c) / args.frames)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        t = time.perf_counter()
        scene = render_scene(cfg_run, 0)
        build.append(time.perf_counter() - t)
        t, c = time.perf_counter(), time.process_time()
        for i in range(args.frames):
            scene.renderer.render(i)
        render_only.append(args.frames / (time.perf_counter() - t))
        cpu_render.append((time.process_time() - c) / args.frames)
    print(f"command: {' '.join([sys.executable] + sys.argv)}")
    from workbench.machine import machine_line

    print(machine_line(), flush=True)  # speed is machine-specific
    print(
        f"size {args.width}x{args.height}, {args.frames} frames, {args.moving} moving, "
        f"layout {args.layout}, {args.runs} runs"
    )
    print(
        f"whole pipeline (build + render + flow + write): median {statistics.median(total):.1f} frames/s "
        f"(runs: {', '.join(f'{x:.1f}' for x in total)})"
    )
    print(f"render only: median {statistics.median(render_only):.1f} frames/s")
    # CPU seconds the process used per frame (all its threads): on a machine shared with other
    # work, wall-clock frames/s understate what the code does; 1 / this is frames/s on one free core
    print(
        f"CPU time per frame: whole pipeline {statistics.median(cpu_total) * 1000:.1f} ms, "
        f"render only {statistics.median(cpu_render) * 1000:.1f} ms "
        f"(= {1 / statistics.median(cpu_total):.1f} and {1 / statistics.median(cpu_render):.1f} "
        "frames per CPU-second)"
    )
    print(
        f"load average at the end: {' '.join(f'{x:.1f}' for x in __import__('os').getloadavg())} "
        f"on {__import__('os').cpu_count()} CPUs"
    )
    print(f"scene build: median {statistics.median(build) * 1000:.0f} ms per scene")
    return 0


if __name__ == "__main__":
    sys.exit(main())
