"""The typed training configuration (saved as config.json beside every checkpoint).

One frozen dataclass; every field carries its help text in ``metadata["help"]``, from which
``sfmwb train``'s options are generated (``batch_size`` -> ``--batch-size``), so the CLI, the
saved config and the code never drift apart. Nested in it, typed: ``objective_config`` (the
variant's ``losses.config.ObjectiveConfig`` with the run's overrides, whose fields are options
too: ``--residual sampson_px``), ``variant_spec`` (what the variant needs of the networks and the
data) and ``arch()`` (``models.arch.ArchConfig``). A run is defined by ``variant`` and the
``objective`` overrides; ``objective_config`` is derived from them, saved for readers.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

from losses.config import ObjectiveConfig
from losses.variants import variant_config, variant_names
from workbench.errors import WorkbenchError

__all__ = [
    "TrainConfig",
    "VariantSpec",
    "variant_spec",
    "Precision",
    "bf16_is_native",
    "BatchNormChoice",
    "VARIANT_NAMES",
    "parse_override",
]

VARIANT_NAMES = tuple(variant_names())  # losses.variants has no torch: the CLI parses without it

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


# Variants whose networks have batch norm by default: only the paper's exact form. Batch norm at
# batch 4 is what held `ours` back (docs/results.md section 1: held-out abs rel 0.316 with it,
# about 0.21 without, at 1000 steps); every other preset uses SfMLearner's nets without it.
_BATCH_NORM_VARIANTS = ("ours-paper",)


def _f(default: Any, help: str, **kw: Any) -> Any:
    return field(default=default, metadata={"help": help, **kw})


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run."""

    data: str = _f("", "sequence-folder dataset root (train.txt, val.txt, scene folders)", cli=False)
    out: str = _f("", "run folder: checkpoints last.pt / best.pt and config.json", cli=False)
    variant: str = _f("ours", "objective preset (losses.variants): " + ", ".join(VARIANT_NAMES))
    objective: tuple[str, ...] = _f(
        (),
        "override one field of the variant's ObjectiveConfig, KEY=VALUE (repeatable), e.g. "
        "residual=sampson_px or smooth_weight=0.05",
        cli=False,
    )
    steps: int = _f(100_000, "number of optimiser steps")
    batch_size: int = _f(4, "snippets per step (per process under torchrun)")
    lr: float = _f(2e-4, "Adam learning rate")
    beta1: float = _f(0.9, "Adam beta1")
    beta2: float = _f(0.999, "Adam beta2")
    height: int = _f(128, "network input height (divisible by 8); images are resized to it")
    width: int = _f(416, "network input width (divisible by 8); images are resized to it")
    length: int = _f(3, "snippet length (odd); the middle frame is the target")
    stride: int = _f(1, "frame stride inside a snippet")
    augment: bool = _f(True, "random scale 1..scale_max and crop back, K updated")
    scale_max: float = _f(1.15, "largest random scale factor of the augmentation")
    flip: bool = _f(
        True,
        "with --augment, mirror half the snippets left-right (K, poses and E mirrored with them), "
        "as SfmLearner-Pytorch does",
    )
    batch_norm: BatchNormChoice = _f(
        "auto",
        "batch norm in both nets: auto = on for ours-paper (the paper's networks), off for every other "
        "variant (SfMLearner's networks; batch norm at batch 4 slows learning, docs/results.md)",
    )
    checkpoint_every: int = _f(1000, "write last.pt every N steps (and at the end)")
    val_every: int = _f(1000, "validation loss every N steps (and at the end); best.pt follows it")
    val_batches: int = _f(20, "validation batches per evaluation (0 = the whole val split)")
    val_depth_frames: int = _f(
        200,
        "with validation: score median-scaled depth (abs rel ...) on up to this many frames of the val "
        "scenes that have ground-truth depth/ (0 = off); written to metrics.jsonl",
    )
    seed: int = _f(0, "seed of weights, data order and augmentation")
    precision: Precision = _f(
        "fp32",
        "fp32; bf16 autocast for the networks (the objective stays fp32); or auto: bf16 where the device "
        "runs it natively (a CPU with AMX or AVX512-BF16, a CUDA GPU with bf16), else fp32. bf16 runs "
        "the step about 1.7x faster on an AMX CPU (benchmarks/train_step.py), but a 6000-step bf16 run "
        "ended 6 percent behind fp32 in held-out abs rel (docs/results.md section 1d), so fp32 stays "
        "the default",
    )
    channels_last: bool | None = _f(
        None,
        "the networks' layers at 1/8 of the input resolution and finer in channels-last memory order, "
        "the deep ones contiguous (models.layout); unset: whichever of the two layouts runs the "
        "networks faster on this device, measured at the first run of a configuration and cached "
        "(workbench.training.layout_choice); --no-channels-last for contiguous networks throughout",
    )
    max_nonfinite: int = _f(10, "stop after this many non-finite losses in a row (each one skips its step)")
    workers: int = _f(2, "DataLoader worker processes")
    device: str = _f("auto", "auto (cuda if available), cpu or cuda")
    record: str | None = _f(None, "write a Rerun recording of training to this .rrd file")
    log_images_every: int = _f(100, "with --record: log images, depth and warps every N steps")
    progress: bool = _f(True, "show a progress bar")
    objective_config: ObjectiveConfig = field(init=False, repr=False, metadata={"cli": False})
    """The variant's objective with the ``objective`` overrides applied (derived, not an input)."""

    def __post_init__(self) -> None:
        from workbench.data.sizes import check_image_size

        check_image_size(self.height, self.width, "sfmwb train --height/--width")
        for name in (
            "steps",
            "batch_size",
            "checkpoint_every",
            "val_every",
            "max_nonfinite",
            "log_images_every",
        ):
            if getattr(self, name) < 1:
                raise WorkbenchError(
                    f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}"
                )
        if self.workers < 0 or self.val_batches < 0 or self.val_depth_frames < 0:
            raise WorkbenchError("--workers, --val-batches and --val-depth-frames must be >= 0")
        for name in ("lr", "beta1", "beta2", "scale_max"):  # nan and inf pass every comparison below
            if not math.isfinite(getattr(self, name)):
                raise WorkbenchError(
                    f"--{name.replace('_', '-')} must be a finite number, got {getattr(self, name)}"
                )
        if not self.lr > 0:
            raise WorkbenchError(f"--lr must be > 0, got {self.lr}")
        for name in ("beta1", "beta2"):
            if not 0 <= getattr(self, name) < 1:
                raise WorkbenchError(f"--{name} must be in [0, 1), got {getattr(self, name)}")
        if not self.scale_max >= 1.0:
            raise WorkbenchError(f"--scale-max must be >= 1, got {self.scale_max}")
        if self.precision not in typing.get_args(Precision):
            raise WorkbenchError(
                f"--precision must be one of {typing.get_args(Precision)}, got {self.precision!r}"
            )
        if self.batch_norm not in typing.get_args(BatchNormChoice):
            raise WorkbenchError(f"--batch-norm must be one of {typing.get_args(BatchNormChoice)}")
        for item in self.objective:
            if not isinstance(item, str) or "=" not in item:
                raise WorkbenchError(f"--objective takes KEY=VALUE, got {item!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise WorkbenchError(f"--device must be auto, cpu or cuda, got {self.device!r}")
        # frozen: the derived field is set once here (dataclasses.replace re-derives it)
        object.__setattr__(
            self, "objective_config", variant_spec(self.variant, self.objective_overrides()).objective
        )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        names = {f.name for f in dataclasses.fields(cls) if f.init}  # objective_config is re-derived
        values = {k: v for k, v in d.items() if k in names}
        if "objective" in values:  # JSON turns the tuple into a list
            values["objective"] = tuple(values["objective"])
        return cls(**values)

    def resolved_precision(self, device: Any) -> Literal["fp32", "bf16"]:
        """The precision a run on `device` (a torch.device) uses: --precision, with auto resolved."""
        if self.precision != "auto":
            return self.precision
        return "bf16" if bf16_is_native(device) else "fp32"

    def objective_overrides(self) -> dict[str, Any]:
        """The --objective items as typed values ('0.05' -> 0.05, 'true' -> True, else the string)."""
        return dict(parse_override(item) for item in self.objective)

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    @property
    def use_batch_norm(self) -> bool:
        if self.batch_norm == "auto":
            return self.variant in _BATCH_NORM_VARIANTS
        return self.batch_norm == "on"

    @property
    def variant_spec(self) -> VariantSpec:
        return variant_spec(self.variant, self.objective_overrides())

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
    """What a variant (with overrides) is: its objective, and what it needs of nets and data."""

    objective: ObjectiveConfig
    explainability: bool
    """The pose net predicts SfMLearner's explainability masks (PoseExpNet)."""
    normalize_output: bool
    """The depth net normalises its inverse depth to a fixed mean (ObjectiveConfig.normalize_disp)."""
    needs_essential: bool
    """The loss uses the five-point E (the training data must have its cache)."""
    needs_flow: bool
    """The loss uses the DIS flow's epipolar residual (the training data must have its flow cache)."""


def variant_spec(variant: str, overrides: dict[str, Any] | None = None) -> VariantSpec:
    """The VariantSpec of a preset with `overrides` (TrainConfig.objective_overrides()) applied."""
    try:
        ocfg = variant_config(variant, **(overrides or {}))
    except (TypeError, ValueError) as e:
        raise WorkbenchError(f"--objective: {e}") from None
    needs_flow = ocfg.moving_evidence in ("flow", "flow+automask")
    return VariantSpec(
        ocfg,
        ocfg.weighting == "explainability",
        bool(ocfg.normalize_disp),
        ocfg.weighting == "epipolar" or needs_flow,  # the flow residual is measured against E's lines
        needs_flow,
    )


def parse_override(item: str) -> tuple[str, Any]:
    """'KEY=VALUE' -> (key, value), the value as int, float or bool where it reads as one."""
    key, _, raw = item.partition("=")
    key = key.strip().replace("-", "_")
    low = raw.strip().lower()
    if low in ("true", "false"):
        return key, low == "true"
    for kind in (int, float):
        try:
            return key, kind(raw)
        except ValueError:
            pass
    return key, raw.strip()
