"""Does training learn? `ours` on the synthetic world: before/after numbers on held-out scenes.

Generates the synthetic world (default generator, 64x208) into WORK/data, computes its five-point
cache, scores the untrained network, trains (WORK/run; a second call resumes it), and scores
the trained one. Printed: validation photometric loss (sum over the 4 scales, mean over the
held-out snippets) and median-scaled depth abs rel over every frame of the held-out scenes
(ground-truth depth, 0 < gt < 80 m, no crop), untrained against trained.

    python benchmarks/learning.py --work /tmp/learn --steps 6000     # the ~1 hour schedule (2 cores)
    python benchmarks/learning.py --work /tmp/learn --steps 150      # a few minutes
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def score(nets, ocfg, val_ds, device, batch_size: int = 4) -> dict[str, float]:
    """Validation photometric loss and median-scaled abs rel of `nets` on `val_ds` (no augmentation)."""
    import numpy as np
    import torch

    from losses.objective import compute_objective
    from workbench.evaluation.depth import DepthEvalConfig, evaluate_image, mean_metrics
    from workbench.geometry import pose_vec_to_mat

    nets.eval()
    photo, n = 0.0, 0
    loader = torch.utils.data.DataLoader(val_ds, batch_size=batch_size, shuffle=False)
    with torch.no_grad():
        for b in loader:
            b = {k: v.to(device) for k, v in b.items()}
            disps, pose_vec, masks = nets(b["tgt_img"], b["src_imgs"])
            obj = compute_objective(
                ocfg,
                b["tgt_img"],
                b["src_imgs"],
                disps,
                pose_vec_to_mat(pose_vec),
                b["K"],
                b["E_ts"],
                b["E_valid"],
                masks,
            )
            photo += sum(float(v) for k, v in obj.terms.items() if k.startswith("photometric/")) * len(
                b["tgt_img"]
            )
            n += len(b["tgt_img"])
        results = []
        cfg = DepthEvalConfig(crop="none", max_depth=80.0)
        from workbench.inference import images_to_tensor

        for sc in val_ds.scenes:
            for i in range(len(sc)):
                x = images_to_tensor([sc.read_image(i)], val_ds.height, val_ds.width).to(device)
                disp = nets.depth_net(x)[0][0, 0].float().cpu().numpy()
                r = evaluate_image(sc.read_depth(i), 1.0 / np.maximum(disp, 1e-6), cfg)
                if r is not None:
                    results.append(r)
    nets.train()
    m = mean_metrics(results)
    return {"photometric": photo / max(n, 1), "abs_rel": m["abs_rel"], "a1": m["a1"], "images": len(results)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--precision", default="fp32")
    args = p.parse_args()
    print("command:", shlex.join([sys.executable, *sys.argv]), flush=True)

    import torch

    from models.arch import build_networks
    from workbench.cli import main as cli
    from workbench.data.dataset import SnippetDataset
    from workbench.data.synth import SynthConfig, generate
    from workbench.training.checkpoint import load_checkpoint
    from workbench.training.config import TrainConfig, arch_for
    from workbench.training.trainer import Networks, train, variant_flags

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
    )
    ocfg, explain, normalize, needs_E = variant_flags(args.variant)
    if needs_E:
        if cli(["essential", str(data)]) != 0:
            return 2
    val_ds = SnippetDataset(data, "val", args.height, args.width, essential=needs_E, ground_truth=True)
    device = torch.device("cpu")

    torch.manual_seed(args.seed)  # the trainer's initialisation
    untrained = Networks(*build_networks(arch_for(cfg, explain, normalize)))
    before = score(untrained, ocfg, val_ds, device)
    print(
        f"untrained: val photometric {before['photometric']:.4f}, abs rel {before['abs_rel']:.4f}, "
        f"d<1.25 {before['a1']:.3f} ({before['images']} held-out frames)",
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
    after = score(trained, ocfg, val_ds, device)
    print(
        f"trained ({ckpt['step']} steps, {elapsed / 60:.1f} min this call): val photometric "
        f"{after['photometric']:.4f}, abs rel {after['abs_rel']:.4f}, d<1.25 {after['a1']:.3f}"
    )
    print(
        f"photometric {before['photometric']:.4f} -> {after['photometric']:.4f} "
        f"({100 * (after['photometric'] / before['photometric'] - 1):+.1f}%); "
        f"abs rel {before['abs_rel']:.4f} -> {after['abs_rel']:.4f} "
        f"({100 * (after['abs_rel'] / before['abs_rel'] - 1):+.1f}%)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
