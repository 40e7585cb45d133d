"""torchrun / DistributedDataParallel support: gloo on CPU, nccl on GPU.

Under ``torchrun`` the environment holds RANK, WORLD_SIZE and LOCAL_RANK; :func:`setup` joins
the process group and picks the device. Without them it is a single process (world size 1).
"""

from __future__ import annotations

import dataclasses
import os

import torch
import torch.distributed as dist

__all__ = ["DistContext", "check_device", "setup", "teardown", "all_true", "barrier"]


@dataclasses.dataclass(frozen=True)
class DistContext:
    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    backend: str | None

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def check_device(device: str | torch.device | None, what: str = "--device") -> None:
    """WorkbenchError when `device` asks for CUDA that this torch build or machine lacks, or is
    no device name at all (a one-line message instead of torch's AssertionError / RuntimeError)."""
    from workbench.errors import WorkbenchError

    if device is None or device == "auto":
        return
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise WorkbenchError(f"{what} {device}: not a torch device (use auto, cpu or cuda)") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            build = "a CPU-only build" if torch.version.cuda is None else "no CUDA device visible"
            raise WorkbenchError(
                f"{what} {device}: CUDA is not available (torch {torch.__version__}, {build}); "
                "use --device cpu or auto"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise WorkbenchError(f"{what} {device}: only {torch.cuda.device_count()} CUDA device(s) visible")
    elif dev.type != "cpu":
        raise WorkbenchError(f"{what} {device}: unsupported device (use auto, cpu or cuda)")


def setup(device: str = "auto") -> DistContext:
    """Join the torchrun process group if there is one; pick the device."""
    check_device(device)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = torch.cuda.is_available() if device == "auto" else device == "cuda"
    if use_cuda:
        dev = torch.device("cuda", local if world > 1 else torch.cuda.current_device())
        torch.cuda.set_device(dev)
    else:
        dev = torch.device("cpu")
    backend = None
    if world > 1:
        backend = "nccl" if use_cuda else "gloo"
        if not dist.is_initialized():
            dist.init_process_group(backend=backend, rank=rank, world_size=world)
    return DistContext(rank, world, local, dev, backend)


def teardown(ctx: DistContext) -> None:
    if ctx.distributed and dist.is_initialized():
        dist.destroy_process_group()


def all_true(flag: bool, ctx: DistContext) -> bool:
    """True only if `flag` is True on every process (so every rank skips a step together)."""
    if not ctx.distributed:
        return flag
    t = torch.tensor([1 if flag else 0], dtype=torch.int32, device=ctx.device)
    dist.all_reduce(t, op=dist.ReduceOp.MIN)
    return bool(t.item())


def barrier(ctx: DistContext) -> None:
    if ctx.distributed:
        dist.barrier()
