"""Which memory layout a run's networks use, chosen per device from a measurement.

Channels-last for the fine layers (models.layout) ran the step faster than contiguous networks on
one Intel CPU with AMX and slower-or-equal on an AMD EPYC (docs/results.md, section Speed), so no
single default holds everywhere. With `--channels-last` / `--no-channels-last` unset, the first
run of a configuration on a machine times both layouts' networks (forward and backward, at the
run's size, batch, snippet length and precision, alternating, medians) and keeps the faster; the
answer is cached per machine in ``$SFMWB_CACHE_DIR/layout.json`` (default ``~/.cache/sfmwb``),
keyed by CPU model, torch version, device, threads and the configuration, so later runs start at
once and a resumed run keeps the layout it had. A measurement taken while other jobs load the
cores (load average above the core count) is used but not cached. On an AMD EPYC (Zen, AVX2)
the two layouts ran within 1-3% of each other (docs/results.md section 4b), so which one wins
there is close to noise; on the AMX machine channels-last was 14% faster at 128x416.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["LayoutChoice", "choose_channels_last", "layout_cache_path"]

ROUNDS = 3  # timed alternations of the two layouts after one warm-up step each


@dataclass(frozen=True)
class LayoutChoice:
    channels_last: bool
    how: str
    """'set by --channels-last', 'measured: ...', or 'cached: ...' (for the run's log)."""


def layout_cache_path() -> Path:
    root = os.environ.get("SFMWB_CACHE_DIR") or str(Path.home() / ".cache" / "sfmwb")
    return Path(root) / "layout.json"


def _key(cfg: Any, device: Any, precision: str) -> str:
    import torch

    from workbench.machine import cpu_model

    name = cpu_model() if device.type == "cpu" else torch.cuda.get_device_name(device)
    return (
        f"{name}|torch {torch.__version__}|{device.type}|{torch.get_num_threads()} threads|"
        f"{cfg.height}x{cfg.width}|batch {cfg.batch_size}|{cfg.length} frames|{precision}|"
        f"exp {cfg.variant_spec.explainability}|bn {cfg.use_batch_norm}"
    )


def _read_cache(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}  # absent or damaged: measured again and rewritten whole


def _write_cache(path: Path, data: dict) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        tmp.replace(path)  # atomic: two runs measuring at once each write a whole file
    except OSError:
        pass  # a read-only home: the run measures again next time, nothing else changes


def _time_networks(
    make_nets: Callable[[bool], Any], cfg: Any, device: Any, precision: str
) -> dict[bool, float]:
    """Median seconds of one forward + backward of the networks (training.step.forward, the
    trainer's own), per layout (True: channels-last)."""
    import torch

    from workbench.training.step import forward

    B, S, H, W = cfg.batch_size, cfg.length - 1, cfg.height, cfg.width
    gen = torch.Generator().manual_seed(0)
    batch = {
        "tgt_img": (torch.rand(B, 3, H, W, generator=gen) * 2 - 1).to(device),
        "src_imgs": (torch.rand(B, S, 3, H, W, generator=gen) * 2 - 1).to(device),
    }
    nets = {cl: make_nets(cl).train() for cl in (False, True)}

    def autocast():
        return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")

    def step(cl: bool) -> float:
        t0 = time.perf_counter()
        out = forward(nets[cl], batch, autocast)
        loss = sum(d.mean() for d in out.disps) + out.pose_vec.mean()
        loss.backward()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter() - t0

    times: dict[bool, list[float]] = {False: [], True: []}
    for cl in (False, True):
        step(cl)  # warm-up: kernel selection and caches
    for _ in range(ROUNDS):
        for cl in (False, True):
            times[cl].append(step(cl))
    return {cl: statistics.median(t) for cl, t in times.items()}


def choose_channels_last(
    cfg: Any, device: Any, precision: str, make_nets: Callable[[bool], Any]
) -> LayoutChoice:
    """The layout for a run of `cfg` (TrainConfig) on `device`: cfg.channels_last where it is set,
    else the faster of the two as measured (or cached) on this machine. `make_nets(channels_last)`
    builds the run's networks in a layout (trainer.make_networks). Leaves torch's random state as
    it found it."""
    import torch

    if cfg.channels_last is not None:
        return LayoutChoice(bool(cfg.channels_last), "set by --channels-last / --no-channels-last")
    path, key = layout_cache_path(), _key(cfg, device, precision)
    cached = _read_cache(path).get(key)
    if isinstance(cached, dict) and isinstance(cached.get("channels_last"), bool):
        return LayoutChoice(cached["channels_last"], f"cached in {path}: {cached.get('how', '')}")
    with torch.random.fork_rng(devices=[]):
        seconds = _time_networks(make_nets, cfg, device, precision)
    faster = seconds[True] < seconds[False]
    how = (
        f"measured {seconds[True]:.3f} s channels-last against {seconds[False]:.3f} s contiguous "
        f"(networks' forward + backward, median of {ROUNDS})"
    )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    if device.type == "cpu" and load > (os.cpu_count() or 1):
        # other jobs share the cores: the timing says little, so the next run measures again
        return LayoutChoice(faster, f"{how}; not cached: load average {load:.1f} on {os.cpu_count()} cores")
    data = _read_cache(path)
    seconds_by_name = {"channels_last": seconds[True], "contiguous": seconds[False]}
    data[key] = {"channels_last": faster, "how": how, "seconds": seconds_by_name}
    _write_cache(path, data)
    return LayoutChoice(faster, how)
