"""`sfmwb train DATA --out RUN`: train the depth and pose nets (options from TrainConfig's fields).

Under `torchrun --nproc_per_node N -m workbench train ...` it trains with DistributedDataParallel.

A run from a file: ``sfmwb train DATA --out RUN --config RUN.toml`` (or a run's config.json)
takes the file's values (``workbench.training.config.config_file_values``); the options typed
on the command line replace them, the objective's too (the variant's preset, then the file's
``[objective_config]``, then ``--objective KEY=VALUE``, then the named objective options such as
``--residual``); DATA and ``--out`` are the command line's. ``--print-config`` writes the
resolved config as TOML to stdout and trains nothing; given back to ``--config`` it makes the
same config. A file that does not load is refused before anything is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing

# neither imports torch: parsing (and --help) answers at once
from losses.config import ObjectiveConfig
from workbench.cli_types import OptionType, existing_dir, existing_file, output_dir, text
from workbench.config_files import Append, BooleanOptional, Store, StoreTrue, given_options
from workbench.training.config import TrainConfig, config_file_values, parse_override

NAME = "train"
HELP = "train the depth and pose networks on a sequence-folder dataset (resumable, DDP under torchrun)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "data",
        metavar="DATA",
        type=existing_dir,
        help="sequence-folder dataset root (train.txt, val.txt, scenes)",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="RUN",
        type=output_dir,
        help="run folder: last.pt, best.pt, config.json",
    )
    p.add_argument(
        "--resume", action="store_true", help="continue RUN/last.pt exactly (same variant and data settings)"
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        type=existing_file,
        default=None,
        help="the run's settings from a TOML (.toml) or JSON (.json) file, as --print-config prints them, "
        "or a run's config.json; the options given here replace its values",
    )
    p.add_argument(
        "--print-config",
        action=StoreTrue,
        help="write the resolved config (--config's file, then the options) as TOML to stdout and exit "
        "without training",
    )
    p.add_argument(
        "--objective",
        action=Append,
        type=text("KEY=VALUE"),
        default=[],
        metavar="KEY=VALUE",
        help="override a field of the variant's objective (losses.config.ObjectiveConfig), e.g. "
        "--objective residual=sampson_px --objective smooth_weight=0.05 (repeatable)",
    )
    for f, hint in _fields(TrainConfig):
        _add_option(p, f, hint, f.default, f"{f.metadata.get('help', '')} (default: {f.default})")
    group = p.add_argument_group(
        "objective (losses.config.ObjectiveConfig; each option replaces the --variant preset's value, "
        "like --objective KEY=VALUE)"
    )
    for f, hint in _fields(ObjectiveConfig):
        _add_option(group, f, hint, None, f"{f.metadata['help']} (default: the variant's)")


def _fields(cls):
    """(field, type hint) of the dataclass fields that are options."""
    hints = typing.get_type_hints(cls)
    return [(f, hints[f.name]) for f in dataclasses.fields(cls) if f.init and f.metadata.get("cli", True)]


def _add_option(p, f, hint, default, help_text: str) -> None:
    """The option of dataclass field `f`: a switch for a bool, the choices of a Literal (or of
    ``metadata["choices"]``), else the validator of ``metadata["type"]`` (workbench.cli_types),
    which the config's own check uses too. A field with none of them is a mistake here, not an
    option that takes any text."""
    flag = "--" + f.name.replace("_", "-")
    if hint is bool or hint == (bool | None):  # None: unset (the config decides)
        p.add_argument(flag, action=BooleanOptional, default=default, help=help_text)
    elif typing.get_origin(hint) is typing.Literal:
        p.add_argument(flag, action=Store, choices=typing.get_args(hint), default=default, help=help_text)
    elif "choices" in f.metadata:
        p.add_argument(flag, action=Store, choices=f.metadata["choices"], default=default, help=help_text)
    elif isinstance(f.metadata.get("type"), OptionType):
        p.add_argument(flag, action=Store, type=f.metadata["type"], default=default, help=help_text)
    else:
        raise TypeError(
            f"field {f.name}: give it metadata type= (a workbench.cli_types validator) or choices="
        )


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The typed config of the parsed options: the --variant preset with the settings (--config's
    file, where given, then the options typed on the command line), and its objective with the
    overrides, typed here once (the file's ``objective_config`` fields, then --objective
    KEY=VALUE items by their field's type, then the named options such as --residual, which win).
    Raises WorkbenchError ``FILE: field NAME: ...`` for a config file that does not load."""
    # only what was typed: an option left at its default must not override the preset's value
    # (the presets set batch_norm; "auto" resolves to it, but the stored config says which)
    typed = given_options(args)
    values = {f.name: getattr(args, f.name) for f, _ in _fields(TrainConfig) if f.name in typed}
    overrides: dict = {}
    if getattr(args, "config", None):
        from_file, overrides = config_file_values(args.config)
        values.update({k: v for k, v in from_file.items() if k not in typed})
    values["data"], values["out"] = str(args.data), str(args.out)
    overrides.update(parse_override(item) for item in getattr(args, "objective", ()))
    for f, _ in _fields(ObjectiveConfig):
        if (v := getattr(args, f.name, None)) is not None:
            overrides[f.name] = v
    cfg = TrainConfig.preset(values.pop("variant", TrainConfig.variant), objective=overrides, **values)
    return cfg.with_absolute_init()


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    if getattr(args, "print_config", False):
        print(cfg.to_toml(), end="")
        return 0
    from workbench.training.trainer import train

    observers = []
    if cfg.record:  # checked now, opened when training starts (after the run folder is locked)
        from workbench.recording.training import RecordingObserver

        observers.append(RecordingObserver.for_config(cfg))
    result = train(cfg, resume=args.resume, observers=observers)
    if result.rank != 0:
        return 0
    from workbench.errors import WorkbenchError

    best = "none" if result.best_val_loss is None else f"{result.best_val_loss:.5f}"
    written = [name for name in ("last.pt", "best.pt") if (result.out / name).is_file()]
    if "last.pt" not in written:  # every save was refused (non-finite weights) or failed
        raise WorkbenchError(
            f"{result.out / 'last.pt'}: no checkpoint was written (the log above says why); "
            f"trained to step {result.step}"
        )
    print(
        f"trained to step {result.step}; last loss {result.last_loss:.5f}; best validation loss {best}; "
        f"checkpoints in {result.out}: {', '.join(written)}"
    )
    return 0
