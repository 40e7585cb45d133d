"""Inference latency at batch 1: depth from one image, pose from one snippet, fp32 and bf16.

For `ours` (DispNet with batch norm + PoseNet) and `sfmlearner` (DispNet + PoseExpNet), in eval
mode under torch.inference_mode, at 128x416 by default. Two timings per network: the network
alone on a ready tensor, and the whole `sfmwb predict` path for one KITTI-sized frame
(1242x375 uint8 RGB: resize and scaling to [-1, 1] included, result back as a numpy array).
Weights are the networks' initialisation (latency does not depend on their values). Medians of
--runs calls after --warmup; max RSS of the process at the end.

    python benchmarks/inference_latency.py
    python benchmarks/inference_latency.py --height 64 --width 208 --runs 10
"""

from __future__ import annotations

import argparse
import os
import resource
import shlex
import statistics
import sys
import time


def median_ms(fn, warmup: int, runs: int) -> tuple[float, float]:
    """Median and minimum wall time of fn() in milliseconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), min(times)


def timed_calls(depth_net, pose_net, autocast, x, srcs, frame, snippet) -> list:
    """(name, call) pairs to time: each network alone on ready tensors, and from uint8 frames."""
    import torch

    from models.image_tensors import images_to_tensor

    def depth_only():
        with torch.inference_mode(), autocast:
            return depth_net(x)[0]

    def depth_predict():
        with torch.inference_mode(), autocast:
            t = images_to_tensor([frame], x.shape[-2], x.shape[-1])
            return (1.0 / depth_net(t)[0][0, 0].float()).numpy()

    def pose_only():
        with torch.inference_mode(), autocast:
            return pose_net(x, srcs)

    def pose_predict():
        with torch.inference_mode(), autocast:
            t = images_to_tensor(snippet, x.shape[-2], x.shape[-1])
            mid = len(snippet) // 2
            out = pose_net(t[mid : mid + 1], torch.cat([t[:mid], t[mid + 1 :]]).unsqueeze(0))
            pose = out[0] if isinstance(out, tuple) else out
            return pose.float().numpy()

    return [
        ("depth net", depth_only),
        ("depth, 1242x375 frame in", depth_predict),
        (f"pose net ({type(pose_net).__name__})", pose_only),
        (f"pose, {len(snippet)} 1242x375 frames in", pose_predict),
    ]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variants", default="ours,sfmlearner")
    p.add_argument("--precisions", default="fp32,bf16")
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--length", type=int, default=3, help="snippet length of the pose net")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    args = p.parse_args()

    import numpy as np
    import torch

    from models.arch import build_networks
    from workbench.training.config import TrainConfig

    if args.threads:
        torch.set_num_threads(args.threads)
    print("command:", shlex.join([sys.executable, *sys.argv]))
    from workbench.machine import machine_line

    print(machine_line(), flush=True)  # speed is machine-specific
    print(
        f"{args.height}x{args.width}, batch 1, pose snippet of {args.length}; {args.warmup} warm-up + "
        f"{args.runs} timed calls; {torch.get_num_threads()} torch threads; load average "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    H, W = args.height, args.width
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (375, 1242, 3), dtype=np.uint8)  # a KITTI-sized RGB frame
    snippet = [rng.integers(0, 256, (375, 1242, 3), dtype=np.uint8) for _ in range(args.length)]
    x = torch.rand(1, 3, H, W) * 2 - 1
    srcs = torch.rand(1, args.length - 1, 3, H, W) * 2 - 1
    for variant in args.variants.split(","):
        cfg = TrainConfig(variant=variant, height=H, width=W, length=args.length)
        torch.manual_seed(0)
        depth_net, pose_net = build_networks(cfg.arch())
        depth_net.eval()
        pose_net.eval()
        for precision in args.precisions.split(","):
            autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16")

            rows = timed_calls(depth_net, pose_net, autocast, x, srcs, frame, snippet)
            for name, fn in rows:
                med, best = median_ms(fn, args.warmup, args.runs)
                print(
                    f"{variant:10s} {precision:5s} {name:28s} median {med:7.1f} ms (min {best:6.1f}) "
                    f"= {1000 / med:6.1f} /s"
                )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(f"peak memory (max RSS of this process): {peak:.2f} GiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
