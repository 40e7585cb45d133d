"""Five-point pairs per second with 2 worker processes (`sfmwb essential`, end to end), on the
frames at the training size (128x416, `--size prepared`) and on their full-size originals (the
default `--size original`), measured in one run.

    .venv/bin/python benchmarks/fivepoint_pairs.py                       # defaults below
    .venv/bin/python benchmarks/fivepoint_pairs.py --workers 2 --scenes 4 --frames 40 --repeats 3

Target at 128x416: at least 40 pairs/s, i.e. the KITTI Eigen training split (about 80 thousand
pairs of 3-frame snippets) in under 35 minutes on 2 cores. The originals (1226x370) cost more;
the script prints the ratio. Images: the real KITTI frames of
../shared/data/kitti_odom_06 resized to 128x416 (the training size), cycled to make long scenes
(their SIFT load is that of real street images), each scene's originals.json naming the
full-size frames; the synthetic world where that folder is absent (`--source synth` forces it;
it has no originals, so both sizes are its own 128x416). Every repeat recomputes every scene
(`--force`), including the worker start-up, SIFT, matching, RANSAC, polishing and the atomic
cache writes. Prints the medians.
"""

from __future__ import annotations

import argparse
import os
import resource
import shlex
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KITTI = ROOT.parent / "shared" / "data" / "kitti_odom_06"
H, W = 128, 416


def _cpu_seconds() -> float:
    """User + system CPU time of this process and its finished children (the pool's workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def kitti_dataset(root: Path, scenes: int, frames: int) -> None:
    import cv2
    import numpy as np

    from workbench.data.folders import read_image
    from workbench.data.originals import ORIGINALS_FILE, originals_payload
    from workbench.geometry import scale_intrinsics

    src = [read_image(KITTI / "image_2" / f"{i:06d}.png") for i in (12, 13, 14, 17)]
    sx, sy = W / src[0].shape[1], H / src[0].shape[0]
    small = [
        cv2.cvtColor(cv2.resize(im, (W, H), interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2BGR) for im in src
    ]
    K = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])
    import torch

    K_small = scale_intrinsics(torch.tensor(K), sx, sy).numpy()
    order = [0, 1, 2, 3, 2, 1]  # 12 13 14 17 14 13 12 ...: real motions of 1 and 3 frames
    full = [KITTI / "image_2" / f"{i:06d}.png" for i in (12, 13, 14, 17)]
    names = []
    for s in range(scenes):
        d = root / f"scene_{s:02d}"
        d.mkdir(parents=True)
        np.savetxt(d / "cam.txt", K_small)
        for k in range(frames):
            cv2.imwrite(str(d / f"{k:06d}.png"), small[order[(k + s) % len(order)]])
        originals = [full[order[(k + s) % len(order)]] for k in range(frames)]
        (d / ORIGINALS_FILE).write_text(originals_payload(K, src[0].shape[:2], originals))
        names.append(d.name)
    (root / "train.txt").write_text("".join(n + "\n" for n in names))


def synth_dataset(root: Path, scenes: int, frames: int) -> None:
    from workbench.data.synth import SynthConfig, generate

    generate(root, SynthConfig(scenes=scenes, frames=frames, height=H, width=W, moving=3, seed=0))


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--scenes", type=int, default=4)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--source", choices=("auto", "kitti", "synth"), default="auto")
    args = p.parse_args(argv)
    print("command: " + " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]), flush=True)
    from workbench.machine import machine_line

    print(machine_line(), flush=True)  # speed is machine-specific

    from workbench.cli import main as sfmwb
    from workbench.data.snippets import snippet_pairs

    source = args.source if args.source != "auto" else ("kitti" if KITTI.is_dir() else "synth")
    with tempfile.TemporaryDirectory(prefix="bench_fivepoint_") as tmp:
        root = Path(tmp) / "data"
        (kitti_dataset if source == "kitti" else synth_dataset)(root, args.scenes, args.frames)
        n_pairs = args.scenes * len(snippet_pairs(args.frames, 3, 1))
        medians = {}
        for size in ("prepared", "original"):  # interleaved repeats would share one cache: in turn
            rates, cpu_per_pair = [], []
            for r in range(args.repeats):
                c0 = _cpu_seconds()
                t0 = time.perf_counter()
                argv = ["essential", str(root), "--size", size, "--workers", str(args.workers), "--force"]
                rc = sfmwb([*argv, "--no-progress"])
                dt = time.perf_counter() - t0
                if rc != 0:
                    print(f"sfmwb essential --size {size} failed with status {rc}")
                    return 1
                rates.append(n_pairs / dt)
                cpu_per_pair.append((_cpu_seconds() - c0) / n_pairs)
                print(
                    f"--size {size}, repeat {r}: {n_pairs} pairs in {dt:.2f} s = {rates[-1]:.1f} pairs/s "
                    f"({1000 * cpu_per_pair[-1]:.1f} CPU ms per pair)",
                    flush=True,
                )
            medians[size] = statistics.median(rates), statistics.median(cpu_per_pair)
    sizes = {
        "prepared": f"{H}x{W}",
        "original": "1226x370" if source == "kitti" else f"{H}x{W} (no originals)",
    }
    for size, (med, cpu) in medians.items():
        target = (
            f"target >= 40; {'met' if med >= 40 else 'NOT met'} on this machine, "
            if size == "prepared"
            else ""
        )
        print(
            f"five-point pairs/s, --size {size} ({sizes[size]}), {args.workers} workers, {source} images: "
            f"median {med:.1f} wall-clock ({target}load average {os.getloadavg()[0]:.1f} on "
            f"{os.cpu_count()} cores); CPU time median {1000 * cpu:.1f} ms per pair (all processes), "
            f"i.e. {args.workers / cpu:.1f} pairs/s on {args.workers} otherwise idle cores"
        )
    ratio = medians["prepared"][0] / medians["original"][0]
    print(f"the originals cost {ratio:.1f}x the time of the prepared frames (median pairs/s ratio)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
