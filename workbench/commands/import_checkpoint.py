"""`sfmwb import-checkpoint`: SfmLearner-Pytorch weights -> an sfmwb checkpoint."""

from __future__ import annotations

import argparse

from workbench.cli_types import existing_file, int_range, output_file
from workbench.data.sizes import MIN_SIZE, MULTIPLE

NAME = "import-checkpoint"
HELP = "convert SfmLearner-Pytorch's dispnet/exp_pose .pth.tar files into an sfmwb checkpoint"


def add_arguments(p: argparse.ArgumentParser) -> None:
    side = int_range(MIN_SIZE, multiple_of=MULTIPLE)
    p.add_argument(
        "--dispnet",
        required=True,
        type=existing_file,
        help="dispnet_model_best.pth.tar ({'epoch', 'state_dict'})",
    )
    p.add_argument(
        "--posenet",
        required=True,
        type=existing_file,
        help="exp_pose_model_best.pth.tar (with or without the mask)",
    )
    p.add_argument(
        "--out", required=True, type=output_file(), help="the checkpoint to write (e.g. sfmlearner.pt)"
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --out")
    p.add_argument(
        "--height",
        type=side,
        default=128,
        help="image height it was trained at (default 128, its train.py's)",
    )
    p.add_argument("--width", type=side, default=416, help="image width it was trained at (default 416)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from workbench.atomic import check_file_target
    from workbench.errors import WorkbenchError
    from workbench.training.checkpoint import save_checkpoint
    from workbench.training.imported import import_sfmlearner

    out = Path(args.out)
    check_file_target(out)
    if out.exists() and not args.force:
        raise WorkbenchError(f"{out}: exists (pass --force to overwrite)")
    from workbench.data.sizes import check_image_size

    check_image_size(args.height, args.width, "import-checkpoint --height/--width")
    ckpt = import_sfmlearner(args.dispnet, args.posenet, height=args.height, width=args.width)
    save_checkpoint(out, ckpt)
    print(
        f"wrote {out}: variant {ckpt['variant']}, pose net {ckpt['arch']['pose_net']} "
        f"with {ckpt['arch']['num_views']} views"
    )
    return 0
