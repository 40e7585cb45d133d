"""Checkpoints: one plain dict, loadable with ``torch.load(path, weights_only=True)``.

Keys: ``format`` ("sfmwb-checkpoint"), ``version``, ``step``, ``variant``, ``config`` (the typed
config as a plain dict), ``arch`` (models.arch record), ``depth_net``, ``pose_net`` (state dicts),
``optimizer`` (state dict or None), ``rng`` (torch / numpy / python / cuda RNG states as tensors,
ints and lists, never numpy objects, or None), ``data_order`` (sampler position or None),
``best_val_loss`` (float or None), and optionally ``imported_from``.

Writes go through :func:`workbench.atomic.atomic_save_torch`: a kill mid-write leaves the
previous file. A checkpoint with a NaN or inf in a weight or buffer is neither written nor loaded.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from workbench.atomic import atomic_save_torch, load_torch_file
from workbench.errors import WorkbenchError

__all__ = [
    "FORMAT",
    "VERSION",
    "make_checkpoint",
    "save_checkpoint",
    "load_checkpoint",
    "nonfinite_tensors",
    "capture_rng",
    "restore_rng",
]

FORMAT = "sfmwb-checkpoint"
VERSION = 1
REQUIRED = ("format", "version", "step", "variant", "config", "arch", "depth_net", "pose_net")


def _cpu_state(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().to("cpu").clone() for k, v in sd.items()}


def make_checkpoint(
    *,
    step: int,
    variant: str,
    config: dict[str, Any],
    arch: dict[str, Any],
    depth_net: dict[str, torch.Tensor],
    pose_net: dict[str, torch.Tensor],
    optimizer: dict[str, Any] | None = None,
    rng: dict[str, Any] | None = None,
    data_order: dict[str, int] | None = None,
    best_val_loss: float | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """The checkpoint dict (state dicts copied to CPU)."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "step": int(step),
        "variant": str(variant),
        "config": dict(config),
        "arch": dict(arch),
        "depth_net": _cpu_state(depth_net),
        "pose_net": _cpu_state(pose_net),
        "optimizer": optimizer,
        "rng": rng,
        "data_order": data_order,
        "best_val_loss": None if best_val_loss is None else float(best_val_loss),
        **extra,
    }


def nonfinite_tensors(ckpt: dict[str, Any]) -> list[str]:
    """Names ("depth_net.conv1.0.weight", "pose_net.bn.running_var", ...) of the network
    tensors (parameters and buffers) of `ckpt` that hold NaN or inf."""
    bad = []
    for net in ("depth_net", "pose_net"):
        sd = ckpt.get(net)
        if not isinstance(sd, dict):
            continue
        for k, v in sd.items():
            if isinstance(v, torch.Tensor) and v.is_floating_point() and not bool(torch.isfinite(v).all()):
                bad.append(f"{net}.{k}")
    return bad


def _describe(bad: list[str]) -> str:
    more = f" and {len(bad) - 3} more" if len(bad) > 3 else ""
    return ", ".join(bad[:3]) + more


def save_checkpoint(path: str | Path, ckpt: dict[str, Any]) -> Path:
    """Write atomically (temporary file, fsync, rename). A checkpoint whose weights or buffers
    hold NaN or inf is never written: WorkbenchError, and the file on disk stays as it was."""
    bad = nonfinite_tensors(ckpt)
    if bad:
        raise WorkbenchError(
            f"{path}: not written: the networks hold non-finite values ({_describe(bad)}); "
            "the file on disk is unchanged"
        )
    return atomic_save_torch(path, ckpt)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a checkpoint written by this project (or by `sfmwb import-checkpoint`)."""
    path = Path(path)
    ckpt = load_torch_file(path, "checkpoint")
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        hint = ""
        if isinstance(ckpt, dict) and "state_dict" in ckpt:
            hint = " (an SfmLearner-Pytorch file? convert it with `sfmwb import-checkpoint`)"
        raise WorkbenchError(f"{path}: not an sfmwb checkpoint{hint}")
    missing = [k for k in REQUIRED if k not in ckpt]
    if missing:
        raise WorkbenchError(f"{path}: checkpoint lacks {missing}")
    if ckpt["version"] > VERSION:
        raise WorkbenchError(
            f"{path}: checkpoint version {ckpt['version']} is newer than this program ({VERSION})"
        )
    bad = nonfinite_tensors(ckpt)
    if bad:
        raise WorkbenchError(
            f"{path}: the networks hold non-finite values ({_describe(bad)}); this checkpoint "
            "cannot predict anything (train again, e.g. with a lower --lr)"
        )
    return ckpt


# --------------------------------------------------------------------------------------------
# RNG states as weights_only-safe values
# --------------------------------------------------------------------------------------------


def capture_rng() -> dict[str, Any]:
    """Torch (CPU and CUDA), numpy and python RNG states as tensors, ints, floats and lists."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, py_state, py_gauss = random.getstate()
    state: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy_keys": torch.from_numpy(np.asarray(keys, dtype=np.int64).copy()),
        "numpy_pos": int(pos),
        "numpy_has_gauss": int(has_gauss),
        "numpy_gauss": float(gauss),
        "python_version": int(version),
        "python_state": [int(x) for x in py_state],
        "python_gauss": None if py_gauss is None else float(py_gauss),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = [s for s in torch.cuda.get_rng_state_all()]
    return state


def restore_rng(state: dict[str, Any]) -> None:
    """Inverse of :func:`capture_rng`."""
    torch.set_rng_state(state["torch"])
    keys = state["numpy_keys"].numpy().astype(np.uint32)
    np.random.set_state(("MT19937", keys, state["numpy_pos"], state["numpy_has_gauss"], state["numpy_gauss"]))
    random.setstate((state["python_version"], tuple(state["python_state"]), state["python_gauss"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
