"""Does training learn? A variant on the synthetic world: held-out abs rel against steps.

Generates the synthetic world (default generator, 64x208) into WORK/data, computes its five-point
cache, scores the untrained network, trains (WORK/run; a second call resumes it) with a
validation every --val-every steps, and prints and plots (WORK/learning.png) the trainer's own
held-out score at each (workbench.training.heldout: median-scaled abs rel over every frame of
the held-out scenes, 0 < gt < 80 m, no crop) beside the constant-depth reference.

    python benchmarks/learning.py --work WORK/learn --steps 6000     # the ~1 hour schedule (2 cores)
    python benchmarks/learning.py --work WORK/learn --steps 150      # a few minutes
    python benchmarks/learning.py --work WORK/spt --variant sfmlearner-pytorch --steps 6000
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

from workbench.evaluation.curves import curve_from_metrics


def heldout(nets, val_ds, device) -> dict[str, float]:
    """The trainer's own held-out score (workbench.training.heldout) of `nets`."""
    from workbench.training.heldout import heldout_depth_score

    return heldout_depth_score(nets.depth_net, val_ds.scenes, val_ds.height, val_ds.width, device)


def plot_curve(
    curve, before: float, constant: float, path: Path, title: str, label: str = "held-out abs rel", others=()
) -> None:
    """The curve (and `others`: (label, curve) of other runs on the same data, e.g. --overlay)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for k, (name, points) in enumerate(((label, curve), *others)):
        # step 0 is this call's untrained network: the other runs' curves start at their first validation
        steps = [0] * (k == 0) + [c[0] for c in points]
        values = [before] * (k == 0) + [c[1] for c in points]
        final = f" ({points[-1][1]:.3f} at {points[-1][0]})" if points else ""
        ax.plot(steps, values, "o-", markersize=2, label=name + final)
    ax.axhline(constant, color="grey", linestyle="--", label=f"constant depth ({constant:.3f})")
    ax.set_xlabel("step")
    ax.set_ylabel("median-scaled abs rel")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", required=True, help="folder for the data and the run (reused by later calls)")
    p.add_argument(
        "--steps", type=int, default=6000, help="training steps (6000: about an hour on 2 free cores)"
    )
    p.add_argument("--variant", default="ours")
    p.add_argument("--scenes", type=int, default=8)
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--val-scenes", type=int, default=2)
    p.add_argument("--height", type=int, default=64)
    p.add_argument("--width", type=int, default=208)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--lr", type=float, default=2e-4)
    p.add_argument("--val-every", type=int, default=100, help="validation (and a point of the curve) every N")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--precision", default="fp32")
    p.add_argument("--objective", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--plot", default=None, help="curve PNG (default WORK/learning.png)")
    p.add_argument(
        "--overlay",
        action="append",
        default=[],
        metavar="WORK2",
        help="also draw the curve of another call's run (WORK2/run, same data) on the plot",
    )
    args = p.parse_args()
    print("command:", shlex.join([sys.executable, *sys.argv]), flush=True)
    from workbench.machine import machine_line

    print(machine_line(), flush=True)  # speed is machine-specific

    import torch

    from models.arch import build_networks
    from workbench.cli import main as cli
    from workbench.data.dataset import SnippetDataset
    from workbench.data.synth import SynthConfig, generate
    from workbench.training.checkpoint import load_checkpoint
    from workbench.training.config import TrainConfig
    from workbench.training.trainer import Networks, train

    work = Path(args.work)
    data, run = work / "data", work / "run"
    if not (data / "train.txt").is_file():
        t0 = time.perf_counter()
        generate(
            data,
            SynthConfig(
                scenes=args.scenes,
                frames=args.frames,
                height=args.height,
                width=args.width,
                val_scenes=args.val_scenes,
                seed=args.seed,
            ),
        )
        print(
            f"generated {args.scenes} scenes x {args.frames} frames in {time.perf_counter() - t0:.0f} s",
            flush=True,
        )
    cfg = TrainConfig(
        data=str(data),
        out=str(run),
        variant=args.variant,
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        height=args.height,
        width=args.width,
        val_every=min(args.val_every, args.steps),
        checkpoint_every=min(args.val_every, args.steps),
        workers=args.workers,
        seed=args.seed,
        precision=args.precision,
        progress=False,
        val_depth_frames=100_000,
        objective=tuple(args.objective),
    )
    needs_E = cfg.variant_spec.needs_essential
    if needs_E:
        if cli(["essential", str(data)]) != 0:
            return 2
    val_ds = SnippetDataset(data, "val", args.height, args.width, essential=needs_E, ground_truth=True)
    device = torch.device("cpu")

    torch.manual_seed(args.seed)  # the trainer's initialisation
    untrained = Networks(*build_networks(cfg.arch()))
    before = heldout(untrained, val_ds, device)
    from workbench.training.heldout import constant_depth_score

    constant = constant_depth_score(val_ds.scenes)
    print(
        f"untrained: abs rel {before['abs_rel']:.4f}, d<1.25 {before['a1']:.3f} "
        f"({before['images']} held-out frames; a constant depth scores {constant:.4f})",
        flush=True,
    )

    resume = (run / "last.pt").is_file()
    t0 = time.perf_counter()
    start = load_checkpoint(run / "last.pt")["step"] if resume else 0
    if start < args.steps:
        train(cfg, resume=resume)
    elapsed = time.perf_counter() - t0
    ckpt = load_checkpoint(run / "last.pt")
    trained = Networks(*build_networks(ckpt["arch"]))
    trained.depth_net.load_state_dict(ckpt["depth_net"])
    trained.pose_net.load_state_dict(ckpt["pose_net"])
    after = heldout(trained, val_ds, device)
    curve = curve_from_metrics(run / "metrics.jsonl")
    print("step  abs rel  val loss")
    for step, abs_rel, val_loss in curve:
        print(f"{step:5d}  {abs_rel:.4f}  {val_loss:.4f}")
    print(
        f"trained ({ckpt['step']} steps, {elapsed / 60:.1f} min this call): "
        f"abs rel {before['abs_rel']:.4f} -> "
        f"{after['abs_rel']:.4f} ({100 * (after['abs_rel'] / before['abs_rel'] - 1):+.1f}%), d<1.25 "
        f"{after['a1']:.3f}; constant depth {constant:.4f}"
    )
    plot = Path(args.plot) if args.plot else work / "learning.png"
    name = " ".join([args.variant, *args.objective, *([args.precision] if args.precision != "fp32" else [])])
    title = f"{name}, {args.height}x{args.width}, seed {args.seed}"
    others = []
    for other in args.overlay:
        metrics = Path(other) / "run" / "metrics.jsonl"
        if not metrics.is_file():
            print(f"error: --overlay {other}: no {metrics}", file=sys.stderr)
            return 2
        other_cfg = json.loads((Path(other) / "run" / "config.json").read_text())
        others.append((other_cfg.get("variant", other), curve_from_metrics(metrics)))
    if others:
        title = f"{args.height}x{args.width}, seed {args.seed}, same data"
    plot_curve(curve, before["abs_rel"], constant, plot, title, label=name, others=others)
    print(f"curve: {plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
