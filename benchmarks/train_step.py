"""Training step time and peak memory of every variant, fp32 and bf16 (and, with --layouts,
contiguous and channels-last networks), measured in one process.

One step = the trainer's own step (workbench.training.step.TrainStep: both networks forward
under autocast for bf16, the objective in fp32, backward, Adam from the trainer's
make_optimizer, the non-finite guard) on a random batch of the given size with a valid E per
source (data loading is not timed). Every configuration is built once; then `--rounds` rounds
each time one step of every configuration, in an order that rotates from round to round, so that
a change in the machine's load falls on all of them alike. Reported: the median step time of each
and the median over rounds of its ratio to the first configuration.

With `--reference DIR` (a checkout of ClementPinard/SfmLearner-Pytorch; its modules are imported
from there, nothing of it is copied here) its own step joins the rotation as
`sfmlearner-pytorch-ref`: DispNetS, PoseExpNet with the mask, its photometric, explainability
and smoothness losses with its README weights (1, 0.2, 0.1), its Adam as its train.py builds it,
in fp32, and every variant's ratio to it is printed against the targets (0.6 fp32, 0.35 bf16).

oneDNN keeps the kernels it builds for each convolution shape and layout in a cache of 1024 by
default (ONEDNN_PRIMITIVE_CACHE_CAPACITY). Rotating several configurations through one process
needs more than that (each holds some 150-300), and a thrashing cache rebuilds kernels inside
the timed steps: before this was raised (commit dcf21f8, 2026-12-15), the reference's step measured 1.1 s here
against 0.8 s with it, and bf16 `ours` 0.55 s against 0.40 s. A training run holds one
configuration and stays well inside the default. `--primitive-cache` sets the capacity (default
8192; 0 leaves oneDNN's default).

`--networks-only` adds, for each variant, precision and layout, the networks' share of the step:
the trainer's forward (workbench.training.step.forward) and a backward from the mean of its
outputs, no objective and no optimiser. With `--reference` this says what the networks alone
cost against the reference's whole step (both use SfmLearner-Pytorch's DispNetS layout).

Peak memory: on CPU the max RSS is one number per process, so each configuration also runs
alone for `--memory-steps` steps in a child process (skip with --memory-steps 0).

    python benchmarks/train_step.py                              # 128x416, every variant, fp32 + bf16
    python benchmarks/train_step.py --height 64 --width 208 --rounds 5 --variants ours,sfmlearner-pytorch
    python benchmarks/train_step.py --reference /path/to/SfmLearner-Pytorch --variants ours
    python benchmarks/train_step.py --reference /path/to/SfmLearner-Pytorch --variants ours --networks-only
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = "sfmlearner-pytorch-ref"
NETWORKS = "networks:"  # prefix of a networks-only configuration


def make_batch(B: int, S: int, H: int, W: int, dev):
    import torch

    from workbench.geometry import essential_from_pose, pose_vec_to_mat

    gen = torch.Generator().manual_seed(0)
    f = 0.58 * W
    K = torch.tensor([[f, 0, (W - 1) / 2], [0, 1.9 * f * H / W, (H - 1) / 2], [0, 0, 1]]).expand(B, 3, 3)
    T = pose_vec_to_mat(torch.tensor([0.0, 0.0, 0.3, 0.0, 0.01, 0.0]).expand(B, S, 6))
    batch = {
        "tgt_img": torch.rand(B, 3, H, W, generator=gen) * 2 - 1,
        "src_imgs": torch.rand(B, S, 3, H, W, generator=gen) * 2 - 1,
        "K": K.contiguous(),
        "E_ts": essential_from_pose(T),
        "E_valid": torch.ones(B, S, dtype=torch.bool),
    }
    return {k: v.to(dev) for k, v in batch.items()}


def ours_step(variant: str, precision: str, layout: str, args, dev, networks_only: bool = False):
    """A zero-argument callable doing one trainer step of `variant` -> loss (networks_only: the
    networks' forward and backward alone)."""
    import torch

    from workbench.training.config import TrainConfig
    from workbench.training.step import TrainStep
    from workbench.training.trainer import make_networks, make_optimizer

    cfg = TrainConfig(
        variant=variant,
        height=args.height,
        width=args.width,
        length=args.length,
        batch_size=args.batch_size,
        channels_last=layout == "channels_last",
    )
    channels_last = cfg.channels_last
    if layout == "auto":  # what the trainer runs by default: the layout measured (or cached) here
        from workbench.training.layout_choice import choose_channels_last

        choice = choose_channels_last(
            cfg.replace(channels_last=None),
            dev,
            precision,
            lambda cl: make_networks(cfg.arch(), cfg, dev, channels_last=cl),
        )
        channels_last = choice.channels_last
        print(f"{variant} {precision} auto: channels_last={channels_last} ({choice.how})")
    torch.manual_seed(0)
    nets = make_networks(cfg.arch(), cfg, dev, channels_last=channels_last).train()
    opt = make_optimizer(nets.parameters(), cfg)
    # "compiled": the contiguous networks under torch.compile (inductor), objective and Adam eager
    model = torch.compile(nets) if layout == "compiled" else nets
    batch = make_batch(args.batch_size, args.length - 1, args.height, args.width, dev)

    def autocast():
        return torch.autocast(dev.type, dtype=torch.bfloat16, enabled=precision == "bf16")

    if networks_only:  # the trainer's forward and a backward from its outputs' mean
        from workbench.training.step import forward

        def nets_step() -> float:
            out = forward(model, batch, autocast)
            loss = sum(d.mean() for d in out.disps) + out.pose_vec.mean()
            if out.exp_masks is not None:
                loss = loss + sum(m.mean() for m in out.exp_masks)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            return float(loss.detach())

        return nets_step
    step = TrainStep(model, nets, opt, cfg.objective_config, autocast)  # the trainer's own step
    return lambda: step(batch).loss


def _import_from(directory: Path, name: str, alias: str):
    """Import `directory`/`name` (a package or module) under `alias`, so that the reference's
    `models` package does not shadow this project's."""
    path = directory / name
    if path.is_dir():
        spec = importlib.util.spec_from_file_location(
            alias, path / "__init__.py", submodule_search_locations=[str(path)]
        )
    else:
        spec = importlib.util.spec_from_file_location(alias, path.with_suffix(".py"))
    if spec is None or spec.loader is None:
        raise SystemExit(f"{path}: not importable (is --reference a SfmLearner-Pytorch checkout?)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[alias] = module
    spec.loader.exec_module(module)
    return module


def reference_step(directory: Path, args, dev):
    """One step of SfmLearner-Pytorch's train.py recipe, through its own modules."""
    import torch

    if not (directory / "loss_functions.py").is_file():
        raise SystemExit(f"{directory}: no loss_functions.py (is --reference a SfmLearner-Pytorch checkout?)")
    _import_from(directory, "inverse_warp", "inverse_warp")  # its loss_functions imports it by this name
    ref_models = _import_from(directory, "models", "sfmlearner_pytorch_models")
    losses = _import_from(directory, "loss_functions", "sfmlearner_pytorch_losses")
    torch.manual_seed(0)
    disp_net = ref_models.DispNetS().to(dev)
    pose_net = ref_models.PoseExpNet(nb_ref_imgs=args.length - 1, output_exp=True).to(dev)
    disp_net.init_weights()
    pose_net.init_weights()
    disp_net.train()
    pose_net.train()
    params = [{"params": disp_net.parameters(), "lr": 2e-4}, {"params": pose_net.parameters(), "lr": 2e-4}]
    opt = torch.optim.Adam(params, betas=(0.9, 0.999), weight_decay=0)  # as its train.py builds it
    b = make_batch(args.batch_size, args.length - 1, args.height, args.width, dev)
    tgt, refs, K = b["tgt_img"], list(b["src_imgs"].unbind(1)), b["K"]

    def step() -> float:
        disparities = disp_net(tgt)
        depth = [1 / d for d in disparities]
        mask, pose = pose_net(tgt, refs)
        photo, _, _ = losses.photometric_reconstruction_loss(
            tgt, refs, K, depth, mask, pose, "euler", "zeros"
        )
        loss = photo + 0.2 * losses.explainability_loss(mask) + 0.1 * losses.smooth_loss(depth)
        opt.zero_grad()
        loss.backward()
        opt.step()
        return float(loss.detach())

    return step


def peak_memory(variant: str, precision: str, layout: str, args) -> float | None:
    """Max RSS (GiB) of a child process doing `--memory-steps` steps of one configuration."""
    cmd = [sys.executable, __file__, "--memory-child", "--variants", variant, "--precisions", precision]
    cmd += ["--layouts", layout]
    cmd += ["--height", str(args.height), "--width", str(args.width), "--batch-size", str(args.batch_size)]
    cmd += ["--length", str(args.length), "--memory-steps", str(args.memory_steps), "--device", args.device]
    cmd += ["--threads", str(args.threads), "--primitive-cache", str(args.primitive_cache)]
    if args.reference:
        cmd += ["--reference", args.reference]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if res.returncode != 0:
        print(f"{variant} {precision} {layout}: memory run failed\n{res.stderr[-1500:]}", file=sys.stderr)
        return None
    return float(res.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variants", default="all", help="comma-separated, or all (every preset)")
    p.add_argument("--precisions", default="fp32,bf16")
    p.add_argument(
        "--layouts",
        default="auto",
        help="comma-separated: auto (the trainer's default: the layout measured for this device, "
        "workbench.training.layout_choice), contiguous, channels_last, compiled (the "
        "contiguous networks under torch.compile; its first step, the compilation, is printed)",
    )
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--length", type=int, default=3)
    p.add_argument("--warmup", type=int, default=2, help="untimed steps of each configuration first")
    p.add_argument(
        "--rounds", type=int, default=5, help="timed rounds (one step of every configuration each)"
    )
    p.add_argument("--memory-steps", type=int, default=3, help="steps of the per-configuration memory run")
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    p.add_argument("--device", default="auto")
    p.add_argument("--reference", default=None, help="a SfmLearner-Pytorch checkout to time beside ours")
    p.add_argument(
        "--networks-only",
        action="store_true",
        help="also time each configuration's networks alone (forward + backward, no objective, no Adam)",
    )
    p.add_argument(
        "--primitive-cache",
        type=int,
        default=8192,
        help="oneDNN primitive cache capacity for this process (0: oneDNN's default of 1024)",
    )
    p.add_argument("--json", default=None, help="also write the results to this JSON file")
    p.add_argument("--memory-child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()

    import resource

    if args.primitive_cache > 0:  # read by oneDNN when it builds its first kernel
        os.environ["ONEDNN_PRIMITIVE_CACHE_CAPACITY"] = str(args.primitive_cache)
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    dev = torch.device(
        args.device if args.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu")
    )
    if args.variants == "all":
        from workbench.training.config import VARIANT_NAMES

        variants = list(VARIANT_NAMES)
    else:
        variants = [v for v in args.variants.split(",") if v]
    layouts = [x for x in args.layouts.split(",") if x]
    if not layouts or set(layouts) - {"auto", "contiguous", "channels_last", "compiled"}:
        raise SystemExit(f"--layouts: auto, contiguous, channels_last and/or compiled, got {args.layouts!r}")
    precisions = [pr for pr in args.precisions.split(",") if pr]
    configs = [(v, pr, lay) for v in variants for pr in precisions for lay in layouts]
    if args.networks_only:
        configs += [(NETWORKS + v, pr, lay) for v, pr, lay in configs]
    if args.reference:
        configs.append((REFERENCE, "fp32", "contiguous"))

    def build(variant: str, precision: str, layout: str):
        if variant == REFERENCE:
            return reference_step(Path(args.reference), args, dev)
        if variant.startswith(NETWORKS):
            return ours_step(variant[len(NETWORKS) :], precision, layout, args, dev, networks_only=True)
        return ours_step(variant, precision, layout, args, dev)

    if args.memory_child:  # one configuration alone: its peak memory
        fn = build(*configs[0])
        for _ in range(args.memory_steps):
            fn()
        print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)  # KiB -> GiB
        return 0

    print("command:", shlex.join([sys.executable, *sys.argv]))
    from workbench.machine import machine_line

    print(machine_line(), flush=True)  # speed is machine-specific
    load_before = os.getloadavg()[0]
    print(
        f"{args.height}x{args.width}, batch {args.batch_size}, {args.length} frames; {args.warmup} warm-up "
        f"steps, then {args.rounds} rotating rounds of one step each; {torch.get_num_threads()} torch "
        f"threads on {dev}; load average {load_before:.1f} on {os.cpu_count()} CPUs before; oneDNN "
        f"primitive cache {os.environ.get('ONEDNN_PRIMITIVE_CACHE_CAPACITY', 'default (1024)')}"
    )
    # before this process grows: a child's max RSS counts the pages of the parent it forked from
    memory = {cfg: peak_memory(*cfg, args) if args.memory_steps > 0 else None for cfg in configs}
    steps, first_step_s = {}, {}
    for cfg in configs:
        steps[cfg] = build(*cfg)
        for k in range(args.warmup):
            t0 = time.perf_counter()
            steps[cfg]()
            if k == 0:
                first_step_s[cfg] = time.perf_counter() - t0  # torch.compile's start-up is here

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize()

    times = {cfg: [] for cfg in configs}
    losses = {cfg: [] for cfg in configs}
    for r in range(args.rounds):
        order = configs[r % len(configs) :] + configs[: r % len(configs)]
        for cfg in order:
            sync()
            t0 = time.perf_counter()
            losses[cfg].append(float(steps[cfg]()))
            sync()
            times[cfg].append(time.perf_counter() - t0)
    load_after = os.getloadavg()[0]

    base = (REFERENCE, "fp32", "contiguous") if args.reference else configs[0]
    rows = []
    for cfg in configs:
        ratios = [a / b for a, b in zip(times[cfg], times[base], strict=True)]
        mem = memory[cfg]
        rows.append(
            {
                "variant": cfg[0],
                "precision": cfg[1],
                "layout": cfg[2],
                "median_s": statistics.median(times[cfg]),
                "min_s": min(times[cfg]),
                "max_s": max(times[cfg]),
                "ratio_to": " ".join(base),
                "median_ratio": statistics.median(ratios),
                "peak_gib": mem,
                "first_step_s": first_step_s.get(cfg),
                "losses": losses[cfg],
            }
        )
        r = rows[-1]
        mem_txt = f"{mem:.2f} GiB max RSS alone" if mem is not None else "memory not measured"
        if cfg[2] == "compiled" and cfg in first_step_s:
            mem_txt += f"; first step (compilation) {first_step_s[cfg]:.1f} s"
        print(
            f"{cfg[0]:22s} {cfg[1]:5s} {cfg[2]:13s} median {r['median_s']:.3f} s/step "
            f"(min {r['min_s']:.3f}, max {r['max_s']:.3f}); "
            f"x{r['median_ratio']:.2f} of {r['ratio_to']}; {mem_txt}"
        )
    print(f"load average {load_after:.1f} after ({load_before:.1f} before)")
    if args.reference:
        for r in rows:
            if r["variant"] == REFERENCE or r["variant"].startswith(NETWORKS):
                continue
            target = 0.6 if r["precision"] == "fp32" else 0.35
            verdict = "meets" if r["median_ratio"] <= target else "misses"
            print(
                f"target {r['variant']} {r['precision']} {r['layout']} <= {target} x SfmLearner-Pytorch's "
                f"step: {verdict} (x{r['median_ratio']:.2f}, median of {args.rounds} rounds)"
            )
    if args.json:
        from workbench.machine import describe_machine

        Path(args.json).write_text(json.dumps({"machine": describe_machine(), "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
