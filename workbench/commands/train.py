"""`sfmwb train DATA --out RUN`: train the depth and pose nets (options from TrainConfig's fields).

Under `torchrun --nproc_per_node N -m workbench train ...` it trains with DistributedDataParallel.
"""

from __future__ import annotations

import argparse

NAME = "train"
HELP = "train the depth and pose networks on a sequence-folder dataset (resumable, DDP under torchrun)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    import dataclasses
    import typing

    from workbench.training.config import TrainConfig

    p.add_argument("data", metavar="DATA", help="sequence-folder dataset root (train.txt, val.txt, scenes)")
    p.add_argument("--out", required=True, metavar="RUN", help="run folder: last.pt, best.pt, config.json")
    p.add_argument(
        "--resume", action="store_true", help="continue RUN/last.pt exactly (same variant and data settings)"
    )
    p.add_argument(
        "--objective",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field of the variant's objective (losses.objective.ObjectiveConfig), e.g. "
        "--objective residual=sampson_px --objective smooth_weight=0.05 (repeatable)",
    )
    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        if f.metadata.get("cli", True) is False:
            continue
        flag = "--" + f.name.replace("_", "-")
        hint = hints[f.name]
        help_text = f"{f.metadata.get('help', '')} (default: {f.default})"
        if hint is bool:
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default, help=help_text)
        elif typing.get_origin(hint) is typing.Literal:
            p.add_argument(flag, choices=typing.get_args(hint), default=f.default, help=help_text)
        elif f.name == "variant":
            from workbench.training.config import VARIANT_NAMES  # no torch import at parse time

            p.add_argument(flag, choices=VARIANT_NAMES, default=f.default, help=help_text)
        else:
            kind = {int: int, float: float}.get(hint, str)
            p.add_argument(flag, type=kind, default=f.default, help=help_text)


def config_from_args(args: argparse.Namespace):
    import dataclasses

    from workbench.training.config import TrainConfig

    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if hasattr(args, f.name)}
    values["data"], values["out"] = str(args.data), str(args.out)
    values["objective"] = tuple(args.objective)
    return TrainConfig(**values)


def run(args: argparse.Namespace) -> int:
    from workbench.training.trainer import train

    result = train(config_from_args(args), resume=args.resume)
    if result.rank != 0:
        return 0
    best = "none" if result.best_val_loss is None else f"{result.best_val_loss:.5f}"
    print(
        f"trained to step {result.step}; last loss {result.last_loss:.5f}; best validation loss {best}; "
        f"checkpoints in {result.out}"
    )
    return 0
