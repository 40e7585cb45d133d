"""Training step time and peak memory: `ours` and `sfmlearner`, fp32 and bf16.

One step = the trainer's own step (workbench.training.step.TrainStep: both networks forward
under autocast for bf16, the objective in fp32, backward, Adam from the trainer's
make_optimizer, the non-finite guard). Inputs are a random batch of the given size with a valid
five-point E per source (data loading is not timed). Each configuration runs in its own
process so that its peak memory (max RSS on CPU, max allocated on CUDA) is its own.

    python benchmarks/train_step.py                     # 128x416, batch 4, 3 frames, 2 warm-up + 5 timed
    python benchmarks/train_step.py --height 64 --width 208 --steps 3
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def one(args: argparse.Namespace) -> dict:
    import resource

    import torch

    sys.path.insert(0, str(ROOT))
    from models.arch import build_networks
    from workbench.geometry import essential_from_pose, pose_vec_to_mat
    from workbench.training.config import TrainConfig
    from workbench.training.step import TrainStep
    from workbench.training.trainer import Networks, make_optimizer

    if args.threads:
        torch.set_num_threads(args.threads)
    dev = torch.device(
        args.device if args.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu")
    )
    cfg = TrainConfig(
        variant=args.variant,
        height=args.height,
        width=args.width,
        length=args.length,
        batch_size=args.batch_size,
        precision=args.precision,
    )
    ocfg = cfg.objective_config
    torch.manual_seed(0)
    nets = Networks(*build_networks(cfg.arch())).to(dev).train()
    opt = make_optimizer(nets.parameters(), cfg)
    B, S, H, W = args.batch_size, args.length - 1, args.height, args.width
    gen = torch.Generator().manual_seed(0)
    tgt = (torch.rand(B, 3, H, W, generator=gen) * 2 - 1).to(dev)
    srcs = (torch.rand(B, S, 3, H, W, generator=gen) * 2 - 1).to(dev)
    f = 0.58 * W
    K = (
        torch.tensor([[f, 0, (W - 1) / 2], [0, 1.9 * f * H / W, (H - 1) / 2], [0, 0, 1]])
        .expand(B, 3, 3)
        .to(dev)
    )
    T = pose_vec_to_mat(torch.tensor([0.0, 0.0, 0.3, 0.0, 0.01, 0.0]).expand(B, S, 6))
    E = essential_from_pose(T).to(dev)
    E_valid = torch.ones(B, S, dtype=torch.bool, device=dev)
    batch = {"tgt_img": tgt, "src_imgs": srcs, "K": K, "E_ts": E, "E_valid": E_valid}

    def autocast():
        return torch.autocast(dev.type, dtype=torch.bfloat16, enabled=args.precision == "bf16")

    train_step = TrainStep(nets, nets, opt, ocfg, autocast)  # the trainer's own step

    def step() -> float:
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        result = train_step(batch)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        return time.perf_counter() - t0, result.loss

    for _ in range(args.warmup):
        step()
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    times, losses = [], []
    for _ in range(args.steps):
        t, loss = step()
        times.append(t)
        losses.append(loss)
    times.sort()
    if dev.type == "cuda":
        peak = torch.cuda.max_memory_allocated() / 2**30
        peak_kind = "cuda max allocated"
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB
        peak_kind = "max RSS"
    return {
        "variant": args.variant,
        "precision": args.precision,
        "median_s": times[len(times) // 2],
        "min_s": times[0],
        "max_s": times[-1],
        "peak_gib": peak,
        "peak_kind": peak_kind,
        "device": str(dev),
        "threads": torch.get_num_threads(),
        "losses": losses,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--variants", default="ours,sfmlearner")
    p.add_argument("--precisions", default="fp32,bf16")
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--length", type=int, default=3)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    p.add_argument("--device", default="auto")
    p.add_argument("--json", default=None, help="also write the results to this JSON file")
    p.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--variant", default="ours", help=argparse.SUPPRESS)
    p.add_argument("--precision", default="fp32", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        print(json.dumps(one(args)))
        return 0

    print("command:", shlex.join([sys.executable, *sys.argv]))
    print(
        f"{args.height}x{args.width}, batch {args.batch_size}, {args.length} frames; "
        f"{args.warmup} warm-up + {args.steps} timed steps; load average {os.getloadavg()[0]:.1f} "
        f"on {os.cpu_count()} CPUs"
    )
    rows = []
    for variant in args.variants.split(","):
        for precision in args.precisions.split(","):
            cmd = [
                sys.executable,
                __file__,
                "--one",
                "--variant",
                variant,
                "--precision",
                precision,
                "--height",
                str(args.height),
                "--width",
                str(args.width),
                "--batch-size",
                str(args.batch_size),
                "--length",
                str(args.length),
                "--warmup",
                str(args.warmup),
                "--steps",
                str(args.steps),
                "--threads",
                str(args.threads),
                "--device",
                args.device,
            ]
            res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
            if res.returncode != 0:
                print(f"{variant} {precision}: failed\n{res.stderr[-2000:]}")
                continue
            r = json.loads(res.stdout.strip().splitlines()[-1])
            rows.append(r)
            print(
                f"{variant:12s} {precision:5s} median {r['median_s']:.3f} s/step (min {r['min_s']:.3f}, "
                f"max {r['max_s']:.3f}); peak {r['peak_gib']:.2f} GiB ({r['peak_kind']}); {r['device']}, "
                f"{r['threads']} threads; losses {', '.join(f'{x:.4f}' for x in r['losses'])}"
            )
    ours = [r for r in rows if r["variant"] == "ours" and r["precision"] == "fp32"]
    if ours:
        verdict = "meets" if ours[0]["median_s"] <= 0.9 else "misses"
        print(
            f"target: ours fp32 <= 0.9 s/step (0.6 x SfmLearner-Pytorch's 1.5 s): {verdict} "
            f"({ours[0]['median_s']:.3f} s)"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
