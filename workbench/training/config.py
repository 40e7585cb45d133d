"""The typed training configuration (saved as config.json beside every checkpoint).

One frozen dataclass tree, as nerfstudio's method configs: ``TrainConfig`` holds the run's
settings and, nested and complete, its objective (``objective_config``, a
``losses.config.ObjectiveConfig``). Every field carries its help text in ``metadata["help"]``,
from which ``sfmwb train``'s options are generated (``batch_size`` -> ``--batch-size``; the
objective's fields too: ``--residual sampson_px``), so the CLI, the saved config and the code
never drift apart.

- A preset (``PRESETS``) is a whole typed config: ``TrainConfig.preset("ours-paper")`` is the
  variant's objective and the training settings in which it differs (``ours-paper``: batch
  norm). ``variant`` names the preset a config was made from; ``--batch-norm auto`` means
  the preset's choice.
- Overrides are typed once, where they enter: ``TrainConfig(variant=..., objective={...})``
  (or ``preset(name, objective=...)``) replaces fields of the preset's objective; the
  ``--objective KEY=VALUE`` items are read by the field's type (:func:`parse_override`). The
  objective of a run is built in one place (``TrainConfig.__post_init__``).
- config.json and a checkpoint's ``config`` are ``to_dict()``, a plain dump; ``from_dict``
  loads it back to an equal config, and also loads the dumps of older versions (the objective
  as ``KEY=VALUE`` overrides beside or without ``objective_config``; no ``flip``).
  ``from_stored(d, source)`` is that load with each field checked first: a stored config that
  does not fit raises WorkbenchError naming `source` (the checkpoint, the config.json) and the
  field, never falls back to the preset.
- A config file (``sfmwb train --config RUN.toml``, :mod:`workbench.config_files`): TOML or
  JSON, the fields of ``to_dict()`` (any subset; ``[objective_config]`` a subset of the
  objective's fields, which replace the variant's preset's), checked strictly (an unknown key,
  a value of the wrong type or range is refused naming the file and the field).
  ``config_file_values`` reads one; ``from_file`` makes its config; ``to_toml()`` writes the
  whole config in that form (what ``--print-config`` prints), which reads back equal.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping, Sequence
from dataclasses import InitVar, dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

from losses.config import ObjectiveConfig
from losses.variants import OBJECTIVE_PRESETS
from workbench.cli_types import Number, existing_file, finite_float, int_range, recording_target
from workbench.data.sizes import MIN_SIZE, MULTIPLE
from workbench.errors import WorkbenchError

__all__ = [
    "TrainConfig",
    "PRESETS",
    "VariantSpec",
    "Precision",
    "bf16_is_native",
    "BatchNormChoice",
    "VARIANT_NAMES",
    "parse_override",
    "config_file_values",
]

VARIANT_NAMES = tuple(OBJECTIVE_PRESETS)  # losses.variants has no torch: the CLI parses without it

Precision = Literal["auto", "fp32", "bf16"]
BatchNormChoice = Literal["auto", "on", "off"]


def bf16_is_native(device: Any) -> bool:
    """Whether `device` (a torch.device) computes bf16 in hardware: AMX or AVX512-BF16 on a CPU,
    bf16 support on a CUDA GPU. Elsewhere bf16 autocast is emulated and slower than fp32."""
    import torch

    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    if device.type == "cpu":
        cpu = getattr(torch, "cpu", None)
        checks = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
        return any(bool(getattr(cpu, name, lambda: False)()) for name in checks)
    return False


def _f(default: Any, help: str, **kw: Any) -> Any:
    """A field with its help; ``type=`` a workbench.cli_types validator (its option's argparse
    type and the range ``__post_init__`` checks), ``choices=``, ``cli=False`` (not an option)."""
    return field(default=default, metadata={"help": help, **kw})


_POSITIVE = int_range(1)
_COUNT = int_range(0)
_SIDE = int_range(MIN_SIZE, multiple_of=MULTIPLE)
DEVICES = ("auto", "cpu", "cuda")


Overrides = Mapping[str, Any] | Sequence[str]
"""Fields of an ObjectiveConfig to replace: {name: typed value}, or ``KEY=VALUE`` items as
``--objective`` takes them (each read by its field's type, :func:`parse_override`)."""

# A config stored before an option existed was trained as the code then did (the key is missing).
_BEFORE_OPTION = {"flip": False}


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run, its objective included (a typed tree)."""

    data: str = _f("", "sequence-folder dataset root (train.txt, val.txt, scene folders)", cli=False)
    out: str = _f("", "run folder: checkpoints last.pt / best.pt and config.json", cli=False)
    variant: str = _f(
        "ours",
        "the preset (workbench.training.config.PRESETS): the variant's objective (losses.variants) and "
        "the settings in which it differs; one of " + ", ".join(VARIANT_NAMES),
        choices=VARIANT_NAMES,
    )
    objective: InitVar[Overrides] = ()
    """Construction only: fields of the preset's objective to replace (typed, or KEY=VALUE items);
    the result is ``objective_config``. Not stored: ``replace`` keeps ``objective_config``."""
    steps: int = _f(100_000, "number of optimiser steps", type=_POSITIVE)
    batch_size: int = _f(4, "snippets per step (per process under torchrun)", type=_POSITIVE)
    lr: float = _f(2e-4, "Adam learning rate", type=finite_float(0.0, min_inclusive=False))
    beta1: float = _f(0.9, "Adam beta1", type=finite_float(0.0, 1.0, max_inclusive=False))
    beta2: float = _f(0.999, "Adam beta2", type=finite_float(0.0, 1.0, max_inclusive=False))
    height: int = _f(128, "network input height (divisible by 8); images are resized to it", type=_SIDE)
    width: int = _f(416, "network input width (divisible by 8); images are resized to it", type=_SIDE)
    length: int = _f(3, "snippet length (odd); the middle frame is the target", type=int_range(3))
    stride: int = _f(1, "frame stride inside a snippet", type=_POSITIVE)
    augment: bool = _f(True, "random scale 1..scale_max and crop back, K updated")
    scale_max: float = _f(1.15, "largest random scale factor of the augmentation", type=finite_float(1.0))
    scale_per_axis: bool = _f(
        False,
        "draw the augmentation's scale for x and for y apart (the aspect ratio changes, K with it), "
        "as SfmLearner-Pytorch's RandomScaleCrop does",
    )
    flip: bool = _f(
        True,
        "with --augment, mirror half the snippets left-right (K, poses and E mirrored with them), "
        "as SfmLearner-Pytorch does",
    )
    batch_norm: BatchNormChoice = _f(
        "auto",
        "batch norm in both nets: auto = the variant's preset, on for ours-paper (the paper's networks) "
        "and off for every other variant (SfMLearner's networks, which learn faster at batch 4: "
        "docs/results.md section 1a)",
    )
    checkpoint_every: int = _f(1000, "write last.pt every N steps (and at the end)", type=_POSITIVE)
    val_every: int = _f(
        1000, "validation loss every N steps (and at the end); best.pt follows it", type=_POSITIVE
    )
    val_batches: int = _f(20, "validation batches per evaluation (0 = the whole val split)", type=_COUNT)
    val_depth_frames: int = _f(
        200,
        "with validation: score median-scaled depth (abs rel ...) on up to this many frames of the val "
        "scenes that have ground-truth depth/ (0 = off); written to metrics.jsonl",
        type=_COUNT,
    )
    seed: int = _f(0, "seed of weights, data order and augmentation", type=_COUNT)
    precision: Precision = _f(
        "fp32",
        "fp32; bf16 autocast for the networks (the objective stays fp32); or auto: bf16 where the device "
        "runs it natively (a CPU with AMX or AVX512-BF16, a CUDA GPU with bf16), else fp32. fp32 stays "
        "the default: bf16 steps are faster on such a CPU but learned less well (measurements: "
        "docs/results.md sections 1d and 4)",
    )
    channels_last: bool | None = _f(
        None,
        "the networks' layers at 1/8 of the input resolution and finer in channels-last memory order, "
        "the deep ones contiguous (models.layout); unset: whichever of the two layouts runs the "
        "networks faster on this device, measured at the first run of a configuration and cached "
        "(workbench.training.layout_choice); --no-channels-last for contiguous networks throughout",
    )
    max_nonfinite: int = _f(
        10, "stop after this many non-finite losses in a row (each one skips its step)", type=_POSITIVE
    )
    workers: int = _f(2, "DataLoader worker processes", type=_COUNT)
    device: str = _f("auto", "auto (cuda if available), cpu or cuda", choices=DEVICES)
    init: str | None = _f(
        None,
        "start from the networks of this checkpoint (a fine-tune: its depth and pose weights, a new "
        "optimiser, step 0, this run's data and schedule); its networks must be the variant's",
        type=existing_file,
    )
    record: str | None = _f(
        None,
        "write a Rerun recording of training to this .rrd file (or stream it to a live viewer's "
        "grpc:// address)",
        type=recording_target,
    )
    log_images_every: int = _f(
        100, "with --record: log images, depth and warps every N steps", type=_POSITIVE
    )
    progress: bool = _f(True, "show a progress bar")
    objective_config: ObjectiveConfig | None = _f(
        None,
        "the run's complete objective; unset: the variant's preset (with `objective` applied)",
        cli=False,
    )

    def __post_init__(self, objective: Overrides) -> None:
        from workbench.data.sizes import check_image_size

        check_image_size(self.height, self.width, "sfmwb train --height/--width")
        # the ranges of the numeric fields: the same validators that type their options
        for f in dataclasses.fields(self):
            check = f.metadata.get("type")
            if isinstance(check, Number) and (problem := check.problem(getattr(self, f.name))):
                raise WorkbenchError(f"--{f.name.replace('_', '-')} {problem}")
        if self.precision not in typing.get_args(Precision):
            raise WorkbenchError(
                f"--precision must be one of {typing.get_args(Precision)}, got {self.precision!r}"
            )
        if self.batch_norm not in typing.get_args(BatchNormChoice):
            raise WorkbenchError(f"--batch-norm must be one of {typing.get_args(BatchNormChoice)}")
        if self.device not in DEVICES:
            raise WorkbenchError(f"--device must be auto, cpu or cuda, got {self.device!r}")
        if self.variant not in OBJECTIVE_PRESETS:
            raise WorkbenchError(
                f"unknown variant {self.variant!r}; choose one of {', '.join(OBJECTIVE_PRESETS)}"
            )
        # THE place a run's objective is made: the preset's (or the given one) with the overrides.
        # Frozen: set once here; `replace` passes it on (and applies a new `objective` to it).
        base = self.objective_config if self.objective_config is not None else OBJECTIVE_PRESETS[self.variant]
        if not isinstance(base, ObjectiveConfig):
            raise WorkbenchError(f"objective_config must be an ObjectiveConfig, got {type(base).__name__}")
        object.__setattr__(self, "objective_config", _with_overrides(base, objective))

    @classmethod
    def preset(cls, name: str, **changes: Any) -> TrainConfig:
        """The complete config of variant `name` (``PRESETS[name]``) with `changes`: fields of
        TrainConfig, and ``objective=`` overrides of its objective."""
        if name not in PRESETS:
            raise WorkbenchError(f"unknown variant {name!r}; choose one of {', '.join(PRESETS)}")
        return PRESETS[name].replace(**changes)

    def to_dict(self) -> dict[str, Any]:
        """The plain dump (config.json, a checkpoint's ``config``): every field, the objective nested."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrainConfig:
        """A stored config (config.json, a checkpoint's ``config``) as the typed config: ``to_dict()``
        of this version loads back equal; older dumps load too: the objective as ``objective``
        KEY=VALUE items (or a dict of overrides) on the variant's preset where ``objective_config``
        is absent, and the options a dump predates as the code then ran (``flip``: off). Missing
        keys take the variant's preset values. Raises WorkbenchError naming what does not fit (an unknown
        variant, an objective field of another version)."""
        if not isinstance(d, Mapping):
            raise WorkbenchError(f"a stored training config is a dict, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)} - {"objective_config"}
        values = {**_BEFORE_OPTION, **{k: v for k, v in d.items() if k in names}}
        saved, legacy = d.get("objective_config"), d.get("objective")
        if isinstance(saved, Mapping):  # complete: every field of the run's objective
            overrides: Overrides = dict(saved)
        elif isinstance(legacy, Mapping):
            overrides = dict(legacy)
        elif isinstance(legacy, (list, tuple)):
            overrides = tuple(str(item) for item in legacy)
        else:
            overrides = ()
        return cls._on_preset(values, overrides)

    @classmethod
    def from_stored(cls, d: Any, source: str | Path) -> TrainConfig:
        """``from_dict`` of a stored config (a checkpoint's ``config``, a run's config.json) with
        each field checked first (type and range; keys of other versions are left aside, an
        objective field this version does not have is not). Raises WorkbenchError
        ``SOURCE: field NAME: ...`` where it does not load."""
        from workbench.config_files import check_fields

        if not isinstance(d, Mapping):
            raise WorkbenchError(f"{source}: its stored config is a dict, got {type(d).__name__}")
        check_fields(cls, d, source, unknown="ignore", check_paths=False)
        try:
            return cls.from_dict(d)
        except (WorkbenchError, TypeError, ValueError) as e:  # the legacy ``objective`` items
            raise WorkbenchError(f"{source}: field objective: {e}") from None

    @classmethod
    def from_file(cls, path: str | Path) -> TrainConfig:
        """The config of a config file alone (as ``sfmwb train DATA --out RUN --config FILE`` with
        no other option, but ``data`` and ``out`` as the file has them): the fields it leaves out
        take the variant's preset values, the objective is the variant's preset with the file's
        ``[objective_config]`` fields. Raises WorkbenchError ``FILE: field NAME: ...``."""
        values, objective = config_file_values(path)
        return cls._on_preset(values, objective)

    @classmethod
    def _on_preset(cls, values: Mapping[str, Any], objective: Overrides) -> TrainConfig:
        """`values` over their variant's preset (a field left out is the preset's, as on the
        command line); an unknown variant goes to the constructor, which names it."""
        variant = values.get("variant", cls.variant)
        if variant in PRESETS:
            return PRESETS[variant].replace(**values, objective=objective)
        return cls(**values, objective=objective)

    def to_toml(self) -> str:
        """The whole config as a TOML config file (``[objective_config]`` complete; the fields
        that are None left out, as TOML has no null): ``from_file`` reads it back equal."""
        from workbench.config_files import to_toml

        return to_toml(
            self.to_dict(),
            header=f"sfmwb train config (workbench.training.config.TrainConfig), variant {self.variant}",
        )

    def resolved_precision(self, device: Any) -> Literal["fp32", "bf16"]:
        """The precision a run on `device` (a torch.device) uses: --precision, with auto resolved."""
        if self.precision != "auto":
            return self.precision
        return "bf16" if bf16_is_native(device) else "fp32"

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def with_absolute_init(self) -> TrainConfig:
        """`init` made absolute, as ``sfmwb train`` stores it: a resume from another working
        folder finds the same checkpoint."""
        return self.replace(init=str(Path(self.init).resolve())) if self.init else self

    @property
    def use_batch_norm(self) -> bool:
        if self.batch_norm == "auto":
            return PRESETS[self.variant].batch_norm == "on"
        return self.batch_norm == "on"

    @property
    def variant_spec(self) -> VariantSpec:
        """What this run's objective needs of the networks and the data."""
        return VariantSpec.of(self.objective_config)

    def arch(self) -> Any:
        """The networks of this run: models.arch.ArchConfig (imports torch)."""
        from models.arch import ArchConfig

        spec = self.variant_spec
        return ArchConfig(
            depth_batch_norm=self.use_batch_norm,
            normalize_output=spec.normalize_output,
            pose_net="PoseExpNet" if spec.explainability else "PoseNet",
            pose_batch_norm=self.use_batch_norm,
            num_views=self.length,
            disp_mean=spec.objective.normalized_disp_mean,
        )


class VariantSpec(NamedTuple):
    """What an objective needs of the networks and the data (``TrainConfig.variant_spec``)."""

    objective: ObjectiveConfig
    explainability: bool
    """The pose net predicts SfMLearner's explainability masks (PoseExpNet)."""
    normalize_output: bool
    """The depth net normalises its inverse depth to a fixed mean (ObjectiveConfig.normalize_disp)."""
    needs_essential: bool
    """The loss uses the five-point E (the training data must have its cache)."""
    needs_flow: bool
    """The loss uses the DIS flow's epipolar residual (the training data must have its flow cache)."""

    @classmethod
    def of(cls, ocfg: ObjectiveConfig) -> VariantSpec:
        needs_flow = ocfg.moving_evidence in ("flow", "flow+automask")
        return cls(
            ocfg,
            ocfg.weighting == "explainability",
            bool(ocfg.normalize_disp),
            ocfg.weighting == "epipolar" or needs_flow,  # the flow residual is measured against E's lines
            needs_flow,
        )


def config_file_values(path: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """A TrainConfig config file (TOML or JSON, :mod:`workbench.config_files`) -> (its fields
    but the objective, its ``objective_config`` fields), each typed and checked. Raises
    WorkbenchError ``FILE: ...`` where the file cannot be read, and ``FILE: field NAME: ...``
    for an unknown field, a value of the wrong type or out of its range."""
    from workbench.config_files import check_fields, read_config_file

    values = check_fields(TrainConfig, read_config_file(path), path)
    objective = values.pop("objective_config", None) or {}
    return values, objective


def _with_overrides(base: ObjectiveConfig, overrides: Overrides) -> ObjectiveConfig:
    """`base` with the fields of `overrides` replaced; WorkbenchError naming a wrong name or value."""
    if isinstance(overrides, str):  # a single item is not a sequence of items
        overrides = (overrides,)
    items = dict(overrides) if isinstance(overrides, Mapping) else dict(map(parse_override, overrides))
    if not items:
        return base
    known = {f.name for f in dataclasses.fields(ObjectiveConfig)}
    unknown = sorted(set(items) - known)
    if unknown:
        raise WorkbenchError(f"unknown objective option(s) {unknown}; known: {sorted(known)}")
    try:
        return dataclasses.replace(base, **items)
    except (TypeError, ValueError) as e:
        raise WorkbenchError(f"--objective: {e}") from None


_HINTS = typing.get_type_hints(ObjectiveConfig)


def parse_override(item: str) -> tuple[str, Any]:
    """'KEY=VALUE' -> (field, value) with the value read as the ObjectiveConfig field's type:
    a number for a float field, an integer for an int field, true/false for a bool, else the
    string (a Literal's choice is checked by ObjectiveConfig). ``-`` in KEY reads as ``_``.
    Raises WorkbenchError naming the item where it is not KEY=VALUE or VALUE is not of the type."""
    if not isinstance(item, str) or "=" not in item:
        raise WorkbenchError(f"--objective takes KEY=VALUE, got {item!r}")
    key, _, raw = item.partition("=")
    key, raw = key.strip().replace("-", "_"), raw.strip()
    hint = _HINTS.get(key)
    if hint is bool:
        if raw.lower() not in ("true", "false"):
            raise WorkbenchError(f"--objective: {key}={_as_read(raw)!r}: must be true or false")
        return key, raw.lower() == "true"
    if hint is float:
        try:
            return key, float(raw)
        except ValueError:
            raise WorkbenchError(f"--objective: {key}={raw!r}: must be a number") from None
    if hint is int:
        try:
            return key, int(raw)
        except ValueError:
            raise WorkbenchError(f"--objective: {key}={_as_read(raw)!r}: must be an integer") from None
    return key, raw


def _as_read(raw: str) -> Any:
    """How an item's value reads, for a message: 2.5 rather than '2.5', 'abc' as a string."""
    for kind in (int, float):
        try:
            return kind(raw)
        except ValueError:
            pass
    return raw


def _preset(variant: str, **fields: Any) -> TrainConfig:
    return TrainConfig(
        variant=variant, objective_config=OBJECTIVE_PRESETS[variant], **{"batch_norm": "off", **fields}
    )


PRESETS: dict[str, TrainConfig] = {
    "ours": _preset("ours"),
    # The paper as written: batch norm on every non-output layer of both nets. At batch 4 it is what
    # held the paper's form back (docs/results.md section 1a), so `ours` is the same objective without.
    "ours-paper": _preset("ours-paper", batch_norm="on"),
    "epi-only": _preset("epi-only"),
    "norm-only": _preset("norm-only"),
    "sfmlearner-noexp": _preset("sfmlearner-noexp"),
    "sfmlearner": _preset("sfmlearner"),
    "sfmlearner-pytorch": _preset("sfmlearner-pytorch"),
    "ours-flow": _preset("ours-flow"),
}
"""Variant name -> its complete typed config: the objective (``losses.variants.OBJECTIVE_PRESETS``) and
the TrainConfig fields in which the variant differs from the defaults (``batch_norm``, the value
``--batch-norm auto`` takes)."""
assert tuple(PRESETS) == VARIANT_NAMES, "every objective preset is a variant, in the same order"
