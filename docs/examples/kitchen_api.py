"""Train, evaluate and diagnose on the 7-Scenes kitchen from Python, through ``workbench.api``.

    .venv/bin/python docs/examples/kitchen_api.py SHARED WORK [--steps 200] [--variant ours]
    .venv/bin/python docs/examples/kitchen_api.py SHARED WORK --steps 2 --height 48 --width 64 \\
        --train 0-59 --heldout 600-639 --no-phases             # a quick check (about 10 s of CPU time)

SHARED is the shared folder holding ``data/sevenscenes_kitchen/`` (``camera-intrinsics.txt``,
``seq-01/``), as ``sfmwb study run docs/results/kitchen --shared SHARED`` takes it. WORK gets the
prepared data (``WORK/kitchen``, unless ``--data`` names a prepared folder), the run
(``WORK/run``) and the depth report (``WORK/depth.json``). A second call keeps the prepared
scenes and refuses to train over the run (``--resume`` continues it instead).

The data is made as the kitchen study makes it (docs/results/kitchen/study.json): frames 0-599
of seq-01 to train on, 600-799 held out (val.txt: validation during training, and the depth
evaluation), every 5th frame, one scene per phase of the stride, no static-frame thinning; the
five-point cache (``sfmwb essential``) and the flow cache (``sfmwb flow``) where the variant's
objective needs them. The size (96x128), the ranges and the steps are options, so that a test
runs it in seconds.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from workbench import api
from workbench.data.folders import read_split
from workbench.errors import WorkbenchError

KITCHEN = Path("data") / "sevenscenes_kitchen" / "seq-01"  # under SHARED


def frame_range(text: str) -> tuple[int, int]:
    """'FIRST-LAST' (both kept) -> (first, last)."""
    first, sep, last = text.partition("-")
    try:
        lo, hi = int(first), int(last)
    except ValueError:
        lo = hi = -1
    if not sep or lo < 0 or hi < lo:
        raise argparse.ArgumentTypeError(f"must be FIRST-LAST frame numbers, e.g. 0-599, got {text!r}")
    return lo, hi


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("shared", type=Path, metavar="SHARED", help="the shared folder (data/sevenscenes_kitchen)")
    p.add_argument("work", type=Path, metavar="WORK", help="folder for the data, the run and the report")
    p.add_argument("--data", type=Path, default=None, help="a prepared kitchen (train.txt, val.txt) to use")
    p.add_argument("--variant", default="ours", choices=api.PRESETS, help="the run's preset (default ours)")
    p.add_argument("--steps", type=int, default=200, help="training steps (default 200)")
    p.add_argument("--batch-size", type=int, default=4, help="snippets a step (default 4)")
    p.add_argument("--height", type=int, default=96, help="image height, prepared and trained (default 96)")
    p.add_argument("--width", type=int, default=128, help="image width (default 128)")
    p.add_argument("--train", type=frame_range, default=(0, 599), help="frames to train on (default 0-599)")
    p.add_argument("--heldout", type=frame_range, default=(600, 799), help="held-out frames (600-799)")
    p.add_argument("--stride", type=int, default=5, help="keep every N-th frame (default 5)")
    p.add_argument(
        "--phases",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="one scene per phase of the stride, every frame used once (default on)",
    )
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto", help="default: cuda if any")
    p.add_argument("--resume", action="store_true", help="continue WORK/run/last.pt")
    return p.parse_args(argv)


def prepare_kitchen(seq: Path, data: Path, args: argparse.Namespace) -> None:
    """The train and held-out parts of `seq` as scenes of `data`, listed in train.txt / val.txt."""
    from workbench.data.folders import write_split
    from workbench.data.prepare import PrepareConfig, prepare_sevenscenes

    cfg = PrepareConfig(height=args.height, width=args.width)
    scenes = {}
    for split, name, (first, last) in (("train", "train", args.train), ("val", "heldout", args.heldout)):
        report = prepare_sevenscenes(
            seq, data, cfg, stride=args.stride, name=name, first=first, last=last, phases=args.phases
        )
        print(report.summary())
        scenes[split] = sorted(report.scenes + report.skipped_existing)
    for split, names in scenes.items():  # after both parts: prepare lists every scene it wrote
        write_split(data, split, names)


def make_caches(data: Path, cfg: api.TrainConfig) -> None:
    """The five-point and flow caches where the run's objective needs them (``sfmwb essential``,
    ``sfmwb flow``: commands of their own, with no call in workbench.api)."""
    from workbench.cli import main as sfmwb

    spec = cfg.variant_spec
    stages = [["essential", str(data), "--workers", "1"]] if spec.needs_essential else []
    stages += [["flow", str(data), "--no-progress"]] if spec.needs_flow else []
    for argv in stages:
        if sfmwb(argv) != 0:
            raise WorkbenchError(f"{data}: sfmwb {argv[0]} failed (its message is above)")


def summary(values: np.ndarray) -> str:
    """p50 / p99 of the finite values, or 'none'."""
    values = values[np.isfinite(values)]
    if values.size == 0:
        return "none"
    p50, p99 = np.percentile(values, [50, 99])
    return f"p50 {p50:.4g} / p99 {p99:.4g}"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    data = args.data or args.work / "kitchen"
    if args.data is None:
        prepare_kitchen(args.shared / KITCHEN, data, args)

    cfg = api.TrainConfig.preset(
        args.variant,
        data=str(data),
        out=str(args.work / "run"),
        steps=args.steps,
        batch_size=args.batch_size,
        height=args.height,
        width=args.width,
        val_every=min(100, args.steps),
        checkpoint_every=min(100, args.steps),
        device=args.device,
        workers=0,
    )
    make_caches(data, cfg)
    result = api.train(cfg, resume=args.resume)
    best = "none" if result.best_val_loss is None else f"{result.best_val_loss:.5f}"
    print(f"trained to step {result.step}: last loss {result.last_loss:.5f}, best validation loss {best}")
    checkpoint = result.out / "best.pt"
    if not checkpoint.is_file():
        checkpoint = result.out / "last.pt"

    depth = api.evaluate_depth(
        api.EvalDepthConfig(
            data=str(data),
            split="val",
            checkpoint=str(checkpoint),
            json=str(args.work / "depth.json"),
            device=None if args.device == "auto" else args.device,
            progress=False,
        )
    )
    metrics = ", ".join(f"{k} {depth[k]:.4f}" for k in ("abs_rel", "sq_rel", "rmse", "a1"))
    print(f"held-out depth ({depth['n_images']} images, median-scaled): {metrics}")

    model = api.load_model(checkpoint, None if args.device == "auto" else args.device)
    scene = api.load_scene(data / read_split(data, "val")[0])  # the first held-out scene
    t = len(scene) // 2
    ev = api.diagnose_scene_snippet(scene, t, model=model)
    print(
        f"snippet {scene.path.name} frame {t}, sources {list(ev.sources)}: E from {ev.e_source} "
        f"({int(ev.E_valid.sum())} of {len(ev.sources)} sources), flow from {ev.flow_source}"
    )
    for name, (score, ok) in sorted(ev.evidence().items()):
        print(f"  {name}: {summary(np.where(ok, score, np.nan))}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except WorkbenchError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
