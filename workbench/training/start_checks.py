"""Everything that can refuse a training run, checked before anything is written: settings that
cannot train, a run folder holding another run's outputs, and a checkpoint a resume does not fit
(other settings, architecture or dataset, already past --steps, no optimiser state).

A fresh run refuses a folder that holds any of :data:`RUN_FILES` unless they are this same run's,
killed before its first checkpoint (then they hold no weights and are removed). A resume must
share :data:`RESUME_MUST_MATCH` with its checkpoint: they define the data order and the networks.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from workbench.errors import WorkbenchError
from workbench.training.config import TrainConfig

__all__ = ["RUN_FILES", "RESUME_MUST_MATCH", "check_settings", "check_start", "check_resume"]

RUN_FILES = ("last.pt", "best.pt", "config.json", "metrics.jsonl")
"""What a run writes into its folder: a fresh run refuses a folder that already holds any of them."""

RESUME_MUST_MATCH = (
    "variant",
    "height",
    "width",
    "length",
    "stride",
    "batch_size",
    "seed",
    "augment",
    "scale_max",
    "scale_per_axis",
    "flip",
    "objective_config",
)
"""Config fields a resumed run must share with its checkpoint (they define the data order and the nets)."""


def check_settings(cfg: TrainConfig) -> None:
    """Settings that cannot train, refused before anything else: no dataset or run folder, batch
    norm left one value per channel at the deepest layer, --out naming a file."""
    if not cfg.data or not cfg.out:
        raise WorkbenchError("train: a dataset (DATA) and a run folder (--out) are needed")
    coarsest = (-(-cfg.height // 128)) * (-(-cfg.width // 128))  # pixels after 7 stride-2 convolutions
    if cfg.use_batch_norm and cfg.batch_size * coarsest < 2:
        raise WorkbenchError(
            f"--batch-size {cfg.batch_size} at {cfg.height}x{cfg.width} leaves one value per channel at the "
            "deepest layer, which batch norm cannot normalise; use --batch-size 2 or more"
        )
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise WorkbenchError(f"{out}: exists and is not a folder (--out names the run folder)")


def check_start(cfg: TrainConfig, out: Path, arch: dict, resume: bool) -> dict | None:
    """The checkpoint to resume from (None for a fresh run), after every check that can refuse
    the run: nothing is written before they pass."""
    from workbench.training.checkpoint import load_checkpoint

    last_path = out / "last.pt"
    if resume:
        if not last_path.is_file():
            raise WorkbenchError(f"{last_path}: nothing to resume (no checkpoint in {out})")
        ckpt = load_checkpoint(last_path)
        check_resume(last_path, ckpt, cfg, arch)
        return ckpt
    if last_path.exists():
        raise WorkbenchError(
            f"{last_path}: exists; pass --resume to continue that run, or choose another --out"
        )
    found = [name for name in RUN_FILES if (out / name).exists()]
    if found and _stopped_before_first_checkpoint(out, cfg):
        # this same run, killed before it saved a checkpoint: its log holds no weights to keep
        for name in found:
            (out / name).unlink()
        print(
            f"note: {out}: {', '.join(found)} of this same run stopped before its first checkpoint "
            "removed; starting afresh",
            file=sys.stderr,
        )
    elif found:  # another run's outputs: a fresh run would overwrite them
        raise WorkbenchError(
            f"{out}: holds {', '.join(found)} of another run but no last.pt to resume; choose another "
            "--out (or remove them to start afresh); nothing was written"
        )
    return None


def _stopped_before_first_checkpoint(out: Path, cfg: TrainConfig) -> bool:
    """True when OUT holds no checkpoint and its config.json is this very run's config: what a
    fresh `sfmwb train` killed before its first save leaves (config.json, metrics.jsonl)."""
    if (out / "last.pt").exists() or (out / "best.pt").exists() or not (out / "config.json").is_file():
        return False
    try:
        path = out / "config.json"
        stored = TrainConfig.from_stored(json.loads(path.read_text(encoding="utf-8")), path)
    except (OSError, UnicodeDecodeError, ValueError, WorkbenchError):
        return False
    return stored.to_dict() == cfg.to_dict()


def check_resume(path: Path, ckpt: dict, cfg: TrainConfig, arch: dict) -> None:
    """Refuse resuming the run `cfg` (networks `arch`) from `ckpt`, read from `path`, when they do
    not fit: another variant, architecture, setting of RESUME_MUST_MATCH or dataset, a step beyond
    --steps, or no optimiser state or data order to continue from."""
    if ckpt["variant"] != cfg.variant:
        raise WorkbenchError(
            f"{path}: a checkpoint of variant {ckpt['variant']!r}, but --variant is {cfg.variant!r}; "
            "nothing was written (resume with the same variant, or train into another --out)"
        )
    if ckpt["arch"] != arch:
        diff = {
            k: (ckpt["arch"].get(k), arch.get(k))
            for k in set(arch) | set(ckpt["arch"])
            if ckpt["arch"].get(k) != arch.get(k)
        }
        raise WorkbenchError(
            f"{path}: architecture differs from this run (checkpoint, now): {diff}; nothing was written"
        )
    old = ckpt["config"]
    try:  # a config of an older version too (TrainConfig.from_dict knows their forms)
        stored = TrainConfig.from_stored(old, f"{path} (its stored config)")
    except WorkbenchError as e:
        raise WorkbenchError(f"{e}; nothing was written") from None
    diff = [
        _difference(k, getattr(stored, k), getattr(cfg, k))
        for k in RESUME_MUST_MATCH
        if getattr(stored, k) != getattr(cfg, k)
    ]
    if diff:
        raise WorkbenchError(
            f"{path}: cannot resume with other settings ({'; '.join(diff)}); nothing was written"
        )
    old_data = old.get("data")
    if old_data and Path(old_data).resolve() != Path(cfg.data).resolve():
        raise WorkbenchError(
            f"{path}: trained on {old_data}, not {cfg.data}; resume with the same DATA (or train "
            "into another --out); nothing was written"
        )
    if cfg.steps < int(ckpt["step"]):
        raise WorkbenchError(
            f"{path}: already at step {ckpt['step']}, beyond --steps {cfg.steps}; give --steps "
            f"{ckpt['step']} or more to continue; nothing was written"
        )
    if ckpt.get("optimizer") is None or ckpt.get("data_order") is None:
        raise WorkbenchError(
            f"{path}: holds no optimiser state or data order (an imported checkpoint?); cannot resume"
        )


def _difference(name: str, old: Any, new: Any) -> str:
    """'height 32 -> 40'; for the objective, each field that differs: 'objective smooth_weight 0.3 -> 0.1'."""
    if dataclasses.is_dataclass(old) and dataclasses.is_dataclass(new):
        a, b = dataclasses.asdict(old), dataclasses.asdict(new)
        return "; ".join(f"objective {k} {a[k]!r} -> {b[k]!r}" for k in a if a[k] != b.get(k))
    return f"{name} {old!r} -> {new!r}"
