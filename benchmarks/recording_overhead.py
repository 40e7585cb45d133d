"""What recording costs a training step at 128x416: time overhead and size per image step.

    .venv/bin/python benchmarks/recording_overhead.py                      # defaults below
    .venv/bin/python benchmarks/recording_overhead.py --steps 12 --every 3 --batch-size 4

Targets: at the default cadence (scalars every step, images every
DEFAULT_LOG_IMAGES_EVERY = 100 steps) the recorder adds at most 3 % to a training step, and an
image step adds under 300 KB to the file.

One process, two real training runs of `--steps` steps on the synthetic world at 128x416
(variant `ours`, its five-point cache, GT depth, motion and poses in the batch, which is the
most a recording logs): one without recording, one with `--record` at cadence `--every` (so
that a short run holds several image steps). The recorder's own time is measured around each of
its `on_step` calls (median over scalar-only steps and over image steps). Size: the last real
step (its batch, outputs and objective) is replayed into fresh recordings, 20 steps of scalars
only against 20 image steps, each image step flushed on its own (as they are minutes apart at
the default cadence) so that identical replayed images are not compressed against each other.
Overhead at cadence N:
``(scalar_cost * (N - 1) + image_cost) / N`` divided by the median step time without recording
(the trainer's own step time: forward, backward, Adam). Prints medians and its command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import statistics
import sys
import tempfile
import time
from pathlib import Path

H, W = 128, 416


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=10, help="training steps per run (default 10)")
    p.add_argument("--every", type=int, default=3, help="image cadence of the recorded run (default 3)")
    p.add_argument("--batch-size", type=int, default=4, help="batch size (default 4, the paper's)")
    p.add_argument(
        "--variant",
        default="ours",
        help="objective preset (default ours: epipolar weights and lines; sfmlearner: explainability)",
    )
    args = p.parse_args(argv)
    print("command: " + shlex.join([Path(sys.executable).name, *sys.argv]))
    from workbench.machine import machine_line

    print(machine_line(), flush=True)  # speed is machine-specific

    import torch

    from workbench.data.synth import SynthConfig, generate
    from workbench.recording import training as recmod
    from workbench.training.config import TrainConfig
    from workbench.training.observers import BaseObserver
    from workbench.training.trainer import train

    torch.set_num_threads(max(1, os.cpu_count() or 1))
    tmp = Path(tempfile.mkdtemp(prefix="sfmwb-recbench-"))
    data = tmp / "synth"
    generate(
        data,
        SynthConfig(scenes=2, frames=12, height=H, width=W, moving=2, seed=0, layout="folders", val_scenes=1),
    )
    from workbench.cli import main as cli

    if cli(["essential", str(data), "--workers", "1", "--no-progress"]) != 0:
        return 1

    class Steps(BaseObserver):
        def __init__(self):
            self.step_times = []

        def on_step(self, info, batch, model_out, objective):
            self.step_times.append(info.step_time)

    common = dict(
        data=str(data),
        variant=args.variant,
        steps=args.steps,
        batch_size=args.batch_size,
        height=H,
        width=W,
        workers=0,
        progress=False,
        val_every=10**6,
        val_batches=1,
        checkpoint_every=10**6,
    )

    # --- without recording
    plain = Steps()
    train(TrainConfig(out=str(tmp / "plain"), **common), observers=[plain])

    # --- with recording: time each on_step of the recorder (the trainer opens it from --record)
    rrd = tmp / "run.rrd"
    costs: dict[str, list[float]] = {"scalar": [], "image": []}
    original = recmod.TrainingRecorder.on_step
    captured = {}

    def timed_on_step(self, info, batch, model_out, objective):
        n_before = len(self.image_steps)
        t0 = time.perf_counter()
        original(self, info, batch, model_out, objective)
        dt = time.perf_counter() - t0
        kind = "image" if len(self.image_steps) > n_before else "scalar"
        if info.step > 1:  # the first step also pays the one-off start-up
            costs[kind].append(dt)
        captured["step"] = (info, batch, model_out, objective)

    recmod.TrainingRecorder.on_step = timed_on_step
    recorded = Steps()
    try:
        rec_cfg = TrainConfig(out=str(tmp / "rec"), record=str(rrd), log_images_every=args.every, **common)
        # the recorder as `sfmwb train --record` attaches it
        train(rec_cfg, observers=[recorded, recmod.RecordingObserver.for_config(rec_cfg)])
    finally:
        recmod.TrainingRecorder.on_step = original

    # --- size: replay the last real step into fresh recordings. Image steps are flushed one by
    # one: at the default cadence they are minutes apart, so each lands in chunks of its own (the
    # recorder batches 30 s); scalars are flushed every 20 steps (~30 s of 1.35 s steps). Without
    # that, LZ4 would compress the replayed identical images against each other.
    def replay_size(every: int, k: int, flush_every: int) -> int:
        path = tmp / f"replay_{every}.rrd"
        r = recmod.TrainingRecorder.open(path, log_images_every=every)
        r.on_start(None)
        info, batch, model_out, objective = captured["step"]
        for s in range(1, k + 1):
            r.on_step(dataclasses.replace(info, step=s), batch, model_out, objective)
            if s % flush_every == 0:
                r.rec.flush()
        r.on_end()
        return path.stat().st_size

    k = 20
    size_empty = tmp / "empty.rrd"
    e = recmod.TrainingRecorder.open(size_empty)
    e.on_start(None)
    e.on_end()
    base = size_empty.stat().st_size
    g_s = (replay_size(0, k, flush_every=20) - base) / k  # 0: scalars only
    g_i = (replay_size(1, k, flush_every=1) - replay_size(0, k, flush_every=1)) / k

    step_plain = statistics.median(plain.step_times)
    step_rec = statistics.median(recorded.step_times)
    # the smaller of the two medians (other processes slow either run): the conservative overhead
    step = min(step_plain, step_rec)
    c_s = statistics.median(costs["scalar"]) if costs["scalar"] else 0.0
    c_i = statistics.median(costs["image"]) if costs["image"] else float("nan")
    n_default = recmod.DEFAULT_LOG_IMAGES_EVERY

    def overhead(n: int) -> float:
        return (c_s * (n - 1) + c_i) / n / step

    print(
        f"training step at {H}x{W}, batch {args.batch_size}, variant {args.variant}: "
        f"median {step_plain * 1000:.0f} ms without recording ({len(plain.step_times)} steps), "
        f"{step_rec * 1000:.0f} ms (compute only) in the recorded run"
    )
    print(
        f"recorder per step: scalars only {c_s * 1000:.2f} ms (median of {len(costs['scalar'])}), "
        f"image step {c_i * 1000:.1f} ms (median of {len(costs['image'])})"
    )
    print(
        f"size (replay of the last real step, {k} steps): scalars {g_s / 1024:.1f} KB a step, an image step "
        f"{g_i / 1024:.0f} KB more (target < 300 KB); blueprint and start-up {base / 1024:.0f} KB once"
    )
    print(
        f"overhead (recorder time / the smaller median step, {step * 1000:.0f} ms) at the default cadence "
        f"(images every {n_default}): "
        f"{overhead(n_default) * 100:.2f} % (target <= 3 %)"
    )
    print(
        f"overhead at every {args.every} (this run's cadence): {overhead(args.every) * 100:.2f} %; "
        f"at every step: {overhead(1) * 100:.1f} %"
    )
    print(f"files in {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
