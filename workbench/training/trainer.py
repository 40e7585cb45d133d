"""The training loop: dataset -> batch -> networks -> objective -> Adam, with observer hooks.

    result = train(TrainConfig(data="DATA", out="RUN", variant="ours", steps=1000))
    result = train(cfg, resume=True)      # continue RUN/last.pt exactly

Exact resume: a checkpoint holds the weights, Adam's state, the step, every RNG state and the
data order (epoch and batch within it; the sampler's permutation and the augmentation are
functions of the seed, the epoch and the item, see workbench.data.dataset), so stopping after
any checkpoint and resuming gives the same weights as an uninterrupted run (CPU).

Under torchrun every process trains on its DistributedSampler share through
DistributedDataParallel; rank 0 alone validates, writes checkpoints and runs observers.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn

from workbench.errors import WorkbenchError
from workbench.training.config import TrainConfig
from workbench.training.observers import ModelOutputs, RunInfo, StepInfo
from workbench.training.run_data import make_run_data, to_device
from workbench.training.start_checks import RESUME_MUST_MATCH, RUN_FILES, check_settings, check_start
from workbench.training.step import TrainStep
from workbench.training.validation import validation_scores

__all__ = ["Networks", "TrainResult", "train", "make_networks", "make_optimizer", "RESUME_MUST_MATCH"]


class Networks(nn.Module):
    """The depth and pose nets as one module (one DDP wrapper, one forward).

    forward(tgt (B,3,H,W), srcs (B,S,3,H,W)) -> (disps: 4 x (B,1,H/2^l,W/2^l), pose_vec (B,S,6),
    exp_masks: 4 x (B,S,H/2^l,W/2^l) or None)
    """

    def __init__(self, depth_net: nn.Module, pose_net: nn.Module):
        super().__init__()
        self.depth_net = depth_net
        self.pose_net = pose_net

    def forward(self, tgt: torch.Tensor, srcs: torch.Tensor):
        disps = self.depth_net(tgt)
        out = self.pose_net(tgt, srcs)
        if isinstance(out, tuple):
            return disps, out[0], out[1]
        return disps, out, None


@dataclasses.dataclass(frozen=True)
class TrainResult:
    step: int
    last_loss: float
    best_val_loss: float | None
    out: Path
    rank: int = 0


def make_optimizer(params, cfg: TrainConfig) -> torch.optim.Optimizer:
    """Adam(lr, betas). The fused kernel (CPU and CUDA) is about 6x faster than the default
    per-parameter loop on this project's 33 M parameters on CPU (0.1 s against 0.65 s a step)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=cfg.lr, betas=(cfg.beta1, cfg.beta2), fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=cfg.lr, betas=(cfg.beta1, cfg.beta2))


def train(
    cfg: TrainConfig,
    resume: bool = False,
    observers: Sequence[Any] = (),
    objective_fn: Callable[..., Any] | None = None,
) -> TrainResult:
    """Train (or continue, with `resume`) the run `cfg.out`. Raises WorkbenchError on bad input,
    on a checkpoint that does not fit, and after `cfg.max_nonfinite` non-finite losses in a row."""
    from workbench.locks import output_lock
    from workbench.training import distributed as D

    if objective_fn is None:
        from losses.objective import compute_objective as objective_fn

    check_settings(cfg)
    arch = cfg.arch().to_dict()
    out = Path(cfg.out)
    # absolute, so that a --resume from another working directory compares the same dataset
    cfg = cfg.replace(data=str(Path(cfg.data).resolve()))
    rank0 = int(os.environ.get("RANK", "0")) == 0  # only rank 0 writes the run folder
    created = not out.exists()
    with output_lock(out, "sfmwb train") if rank0 else contextlib.nullcontext():
        try:
            ckpt = check_start(cfg, out, arch, resume)  # everything that can refuse, before any write
            ctx = D.setup(cfg.device)
            try:
                run = _Run(cfg, ctx, ckpt, arch, observers, objective_fn)
                try:
                    return run.loop()
                finally:
                    run.notify("on_end")
            finally:
                D.teardown(ctx)
        except BaseException:
            if created and rank0:  # a run that wrote nothing leaves no folder the user did not have
                with contextlib.suppress(OSError):
                    out.rmdir()  # only if empty
            raise


def make_networks(
    arch: Any, cfg: TrainConfig, device: torch.device, channels_last: bool | None = None
) -> Networks:
    """A run's freshly initialised networks on `device`, the fine layers channels-last where
    `channels_last` (default: cfg.channels_last, False where that is unset) says so (before the
    optimiser is built, so that its state takes the same layout)."""
    from models.arch import build_networks
    from models.layout import fine_layers_channels_last

    nets = Networks(*build_networks(arch)).to(device)
    if channels_last is None:
        channels_last = bool(cfg.channels_last)
    if channels_last:
        fine_layers_channels_last(nets.depth_net)
        fine_layers_channels_last(nets.pose_net)
    return nets


class _Run:
    """One training run, in the jobs of its life: set up (data, networks, optimiser, state from a
    checkpoint, observers), step, validate, checkpoint. Only `train` makes one."""

    def __init__(self, cfg: TrainConfig, ctx: Any, ckpt: dict | None, arch: dict, observers, objective_fn):
        self.cfg, self.ctx, self.arch, self.objective_fn = cfg, ctx, arch, objective_fn
        self.ocfg = cfg.objective_config
        self.out = Path(cfg.out)
        self.last_path, self.best_path = self.out / "last.pt", self.out / "best.pt"
        self.device = ctx.device
        self._setup_data()
        self._setup_model(ckpt)
        self.precision = cfg.resolved_precision(self.device)
        self.autocast = (
            (lambda: torch.autocast(self.device.type, dtype=torch.bfloat16))
            if self.precision == "bf16"
            else nullcontext
        )
        self.active: list[Any] = []
        self.mid_step = False  # inside a training step (an interrupt there saves nothing)
        self.bar = None
        self.metrics = None
        if ctx.is_main:
            self._open_observers(observers, first_start=ckpt is None)

    # --- setup -----------------------------------------------------------------------------------
    def _setup_data(self) -> None:
        data = make_run_data(self.cfg, self.ctx)
        self.train_ds, self.val_ds, self.sampler = data.train_ds, data.val_ds, data.sampler
        self.loader, self.val_loader, self.depth_scenes = data.loader, data.val_loader, data.depth_scenes

    def _setup_model(self, ckpt: dict | None) -> None:
        from workbench.training.checkpoint import restore_rng

        cfg, ctx = self.cfg, self.ctx
        torch.manual_seed(cfg.seed)
        from workbench.training.layout_choice import choose_channels_last

        stored = ckpt.get("channels_last") if ckpt is not None else None
        if cfg.channels_last is None and isinstance(stored, bool):
            # a resumed run keeps the layout it was trained in (a new measurement on a loaded
            # machine may choose the other, whose float sums differ: resume would not be exact)
            from workbench.training.layout_choice import LayoutChoice

            self.layout = LayoutChoice(stored, "the layout of the run resumed")
        else:
            self.layout = choose_channels_last(
                cfg,
                self.device,
                cfg.resolved_precision(self.device),
                lambda cl: make_networks(self.arch, cfg, self.device, channels_last=cl),
            )
        self.nets = make_networks(self.arch, cfg, self.device, channels_last=self.layout.channels_last)
        if cfg.init and ckpt is None:
            self._load_initial_weights(Path(cfg.init))
        self.opt = make_optimizer(self.nets.parameters(), cfg)
        self.step, self.epoch, self.batch_in_epoch, self.best_val = 0, 0, 0, None
        self.last_saved = None
        if ckpt is not None:
            self.nets.depth_net.load_state_dict(ckpt["depth_net"])
            self.nets.pose_net.load_state_dict(ckpt["pose_net"])
            self.opt.load_state_dict(ckpt["optimizer"])
            self.step = self.last_saved = int(ckpt["step"])
            self.best_val = ckpt.get("best_val_loss")
            order = ckpt["data_order"]
            self.epoch, self.batch_in_epoch = int(order["epoch"]), int(order["batch"])
            if int(order.get("world_size", 1)) != ctx.world_size:
                consumed = self.batch_in_epoch * cfg.batch_size * int(order.get("world_size", 1))
                self.batch_in_epoch = min(
                    consumed // (cfg.batch_size * ctx.world_size), self.sampler.batches_per_epoch - 1
                )
                print(
                    f"warning: resuming with {ctx.world_size} processes, "
                    f"checkpoint had {order.get('world_size')}; "
                    "the data order continues approximately",
                    file=sys.stderr,
                )
            if ckpt.get("rng") is not None:
                restore_rng(ckpt["rng"])
        self.model: nn.Module = self.nets
        if ctx.distributed:
            self.model = nn.parallel.DistributedDataParallel(
                self.nets, device_ids=[self.device.index] if self.device.type == "cuda" else None
            )

    def _open_observers(self, observers, first_start: bool) -> None:
        """Rank 0: run folder, config.json, metrics.jsonl, progress bar, recorder, the caller's."""
        from workbench.atomic import atomic_write_json, remove_stale_temporaries
        from workbench.training.progress import MetricsLog, ProgressBar

        cfg, out = self.cfg, self.out
        out.mkdir(parents=True, exist_ok=True)
        # what a kill during a checkpoint write left (.last.pt.PID.XXXX.tmp, hundreds of MB each)
        for p in remove_stale_temporaries(out, RUN_FILES):
            print(f"note: removed {p.name}, left by an interrupted write", file=sys.stderr)
        if first_start:  # a resumed run's config.json changes only together with last.pt
            atomic_write_json(out / "config.json", cfg.to_dict())
        self.metrics = MetricsLog(out / "metrics.jsonl")
        self.active.append(self.metrics)
        if cfg.progress:
            self.bar = ProgressBar()
            self.active.append(self.bar)
        self.active.extend(observers)  # the recorder of --record among them (commands/train.py)

    # --- messages and observers ------------------------------------------------------------------
    def say(self, msg: str) -> None:
        if not self.ctx.is_main:
            return
        if self.bar is not None:
            self.bar.write(msg)
        else:
            print(msg, file=sys.stderr)

    def notify(self, method: str, *args: Any) -> None:
        for obs in list(self.active):
            try:
                getattr(obs, method)(*args)
            except Exception as e:  # a failing observer is dropped; training goes on
                if method == "on_start" and isinstance(e, WorkbenchError):
                    raise  # one that cannot start (a recording that cannot be written) refuses the run
                self.say(
                    f"warning: observer {type(obs).__name__}.{method} failed "
                    f"({type(e).__name__}: {e}); dropped"
                )
                self.active.remove(obs)

    # --- checkpoints -----------------------------------------------------------------------------
    def _load_initial_weights(self, path: Path) -> None:
        """--init: the depth and pose weights of another run's checkpoint (after the networks
        were built from the seed, so the data order and augmentation stay this run's)."""
        from workbench.training.checkpoint import load_checkpoint

        ck = load_checkpoint(path)
        try:
            self.nets.depth_net.load_state_dict(ck["depth_net"])
            self.nets.pose_net.load_state_dict(ck["pose_net"])
        except (KeyError, RuntimeError) as e:
            first = str(e).strip().splitlines()[0][:160]
            raise WorkbenchError(
                f"{path}: its networks ({ck.get('variant')}, arch {ck.get('arch')}) do not fit variant "
                f"{self.cfg.variant}'s ({first})"
            ) from None
        self.init_note = f"init: networks from {path} (step {ck.get('step')}, variant {ck.get('variant')})"

    def checkpoint_dict(self, with_optimizer: bool = True) -> dict:
        """last.pt holds Adam's state (to resume); best.pt does not (a third of the size)."""
        from workbench.training.checkpoint import capture_rng, make_checkpoint

        cfg = self.cfg
        return make_checkpoint(
            step=self.step,
            variant=cfg.variant,
            config=cfg.to_dict(),
            arch=self.arch,
            depth_net=self.nets.depth_net.state_dict(),
            pose_net=self.nets.pose_net.state_dict(),
            optimizer=self.opt.state_dict() if with_optimizer else None,
            rng=capture_rng(),
            data_order={
                "epoch": self.epoch,
                "batch": self.batch_in_epoch,
                "seed": cfg.seed,
                "world_size": self.ctx.world_size,
            },
            best_val_loss=self.best_val,
            channels_last=bool(self.layout.channels_last),
        )

    def save_finite(self, path: Path, ck: dict) -> bool:
        """Write a checkpoint unless a weight or buffer is NaN / inf (then say so and keep the
        file on disk); True when written."""
        from workbench.training.checkpoint import nonfinite_tensors, save_checkpoint

        bad = nonfinite_tensors(ck)
        if bad:
            self.say(
                f"step {self.step}: {path} not written: {bad[0]}"
                f"{f' and {len(bad) - 1} more' if len(bad) > 1 else ''} hold non-finite values"
                f"; the file on disk is kept"
            )
            return False
        save_checkpoint(path, ck)
        return True

    def save_interrupted(self) -> None:
        """After Ctrl-C or SIGTERM, on rank 0: last.pt at the step reached, so that --resume loses
        no step (unless last.pt already holds it, no step was made, the interrupt cut a DDP step
        in two, or a weight is not finite). No barrier: the other ranks are stopping too."""
        from workbench.atomic import atomic_write_json

        if not self.ctx.is_main:
            return
        if self.mid_step or self.last_saved == self.step or self.step == 0:
            kept = f"{self.last_path} (step {self.last_saved})" if self.last_saved is not None else "nothing"
            self.say(f"interrupted at step {self.step}; {kept} kept")
            return
        try:
            if self.save_finite(self.last_path, self.checkpoint_dict()):
                atomic_write_json(self.out / "config.json", self.cfg.to_dict())
                self.last_saved = self.step
                self.say(f"interrupted at step {self.step}: {self.last_path} saved; continue with --resume")
        except WorkbenchError as e:  # a full disk: the interrupt still ends the run
            self.say(f"interrupted at step {self.step}; last.pt not saved: {e}")

    def save_last(self, finite: bool) -> None:
        from workbench.atomic import atomic_write_json
        from workbench.training import distributed as D

        if self.ctx.is_main and not finite:
            self.say(f"step {self.step}: skipped, so {self.last_path} is not updated")
        elif self.ctx.is_main and self.save_finite(self.last_path, self.checkpoint_dict()):
            atomic_write_json(self.out / "config.json", self.cfg.to_dict())  # the config of last.pt
            self.last_saved = self.step
        D.barrier(self.ctx)

    # --- validation ------------------------------------------------------------------------------
    def validate(self) -> dict[str, float]:
        """Loss and photometric term over the val batches, and the held-out depth score."""
        return validation_scores(
            self.nets,
            self.val_loader,
            self.cfg,
            self.autocast,
            self.objective_fn,
            self.device,
            self.depth_scenes,
        )

    def validate_and_keep_best(self) -> None:
        from workbench.training import distributed as D

        if self.ctx.is_main:
            v = self.validate()
            if self.metrics is not None:
                self.metrics.note({"event": "validation_detail", "step": self.step, **v})
            if "depth_abs_rel" in v:
                self.say(
                    f"step {self.step}: val loss {v['loss']:.4f}, held-out depth abs rel "
                    f"{v['depth_abs_rel']:.4f}, d<1.25 {v['depth_a1']:.3f} ({v['depth_images']} frames)"
                )
            self.notify("on_validation", self.step, v["loss"])
            if math.isfinite(v["loss"]) and (self.best_val is None or v["loss"] < self.best_val):
                self.best_val = v["loss"]
                self.save_finite(self.best_path, self.checkpoint_dict(with_optimizer=False))
        D.barrier(self.ctx)

    # --- the loop --------------------------------------------------------------------------------
    def _report_step(self, result: Any, batch: dict, t0: float, t1: float, t_prev: float) -> None:
        cfg = self.cfg
        info = StepInfo(
            step=self.step,
            lr=self.opt.param_groups[0]["lr"],
            grad_norm=result.grad_norm,
            step_time=t1 - t0,
            samples_per_s=cfg.batch_size * self.ctx.world_size / max(t1 - t_prev, 1e-9),
            skipped=not result.finite,
            loss=result.loss,
            epoch=self.epoch,
        )
        o = result.outputs
        out_m = ModelOutputs(
            disps=[d.detach() for d in o.disps],
            pose_vec=o.pose_vec.detach(),
            T_src_tgt=o.T_src_tgt.detach(),
            exp_masks=None if o.exp_masks is None else [m.detach() for m in o.exp_masks],
        )
        self.notify("on_step", info, batch, out_m, result.objective)

    def loop(self) -> TrainResult:
        from workbench.training import distributed as D

        cfg, ctx = self.cfg, self.ctx
        self.notify(
            "on_start",
            RunInfo(
                config=cfg,
                out=str(self.out),
                start_step=self.step,
                total_steps=cfg.steps,
                variant=cfg.variant,
                scene_names=tuple(s.name for s in self.train_ds.scenes),
                world_size=ctx.world_size,
                precision=self.precision,
                channels_last=self.layout.channels_last,
            ),
        )
        if self.val_ds is None:
            self.say(f"note: {cfg.data}/val.txt missing: no validation, no best.pt")
        layout = "fine layers channels-last" if self.layout.channels_last else "contiguous"
        self.say(f"layout: {layout} ({self.layout.how})")
        if getattr(self, "init_note", None):
            self.say(self.init_note)
        self.nets.train()
        train_step = TrainStep(
            self.model,
            self.nets,
            self.opt,
            self.ocfg,
            self.autocast,
            self.objective_fn,
            lambda flag: D.all_true(flag, ctx),
        )
        try:
            return self._steps(train_step)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM (workbench.interrupts)
            self.save_interrupted()
            raise

    def _steps(self, train_step: TrainStep) -> TrainResult:
        from workbench.interrupts import deferred, deferred_batches

        cfg, ctx = self.cfg, self.ctx
        nonfinite_run, first_bad, last_loss = 0, None, float("nan")
        t_prev = time.perf_counter()
        while self.step < cfg.steps:
            self.sampler.set_epoch(self.epoch, self.batch_in_epoch)
            for batch in deferred_batches(self.loader):
                # the weights, Adam's state, the step counter and the step's metrics line change
                # together: an interrupt waits for the step's end, so the last.pt it saves has its
                # step logged (under DDP it does not wait: the other ranks might not)
                with deferred(enabled=not ctx.distributed):
                    self.mid_step = True
                    t0 = time.perf_counter()
                    batch = to_device(batch, self.device)
                    result = train_step(batch)
                    self.step += 1
                    self.batch_in_epoch += 1
                    if self.batch_in_epoch >= self.sampler.batches_per_epoch:
                        self.epoch, self.batch_in_epoch = self.epoch + 1, 0
                    self.mid_step = False
                    if result.finite:
                        nonfinite_run, first_bad, last_loss = 0, None, result.loss
                    else:
                        nonfinite_run += 1
                        first_bad = first_bad or self.step
                        self.say(
                            f"step {self.step}: non-finite loss ({result.loss}) or gradient; step skipped "
                            f"({nonfinite_run} in a row, limit {cfg.max_nonfinite})"
                        )
                    if ctx.is_main:
                        self._report_step(result, batch, t0, time.perf_counter(), t_prev)
                finite = result.finite
                del result
                if nonfinite_run >= cfg.max_nonfinite:
                    kept = (
                        f"{self.last_path} (step {self.last_saved}) is kept"
                        if self.last_saved is not None
                        else "no checkpoint was written"
                    )
                    raise WorkbenchError(
                        f"{cfg.max_nonfinite} non-finite losses in a row (steps {first_bad}..{self.step}); "
                        f"training stopped; the last good checkpoint {kept}. Lower --lr or check the data."
                    )
                end = self.step >= cfg.steps
                if self.val_loader is not None and (self.step % cfg.val_every == 0 or end):
                    self.validate_and_keep_best()
                if self.step % cfg.checkpoint_every == 0 or end:
                    self.save_last(finite)
                t_prev = time.perf_counter()
                if end:
                    break
        return TrainResult(
            step=self.step, last_loss=last_loss, best_val_loss=self.best_val, out=self.out, rank=ctx.rank
        )
