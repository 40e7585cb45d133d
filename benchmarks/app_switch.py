"""The viser app: server-side frame-switch time and start-up time with cached predictions.

Frame switch: one 128x416 synthetic sequence, three models (SfMLearner-format predictions made
from the ground truth), so each switch rebuilds three predicted point clouds plus the
ground-truth one, the frustum images and the image montage, inside one ``server.atomic()``.
Timed on the server (no browser): the median over many switches from setting the slider until
the render loop has shown the frame.
Target: median under 100 ms.

Start-up: a 500-frame sequence (the synthetic frames repeated along a continuing trajectory),
three models whose predictions are already cached (a first start computes and caches them; that
time is printed too): load the inputs and start the server, median of several starts.

.venv/bin/python benchmarks/app_switch.py [--frames 40] [--long-frames 500] [--switches 60]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path


def _long_sequence(src_root: Path, out: Path, frames: int) -> Path:
    """A sequence folder of `frames` frames made by repeating the synthetic scene's frames along
    a trajectory that continues (each repeat starts where the last one ended)."""
    import numpy as np

    from workbench.data.folders import SceneWriter, list_scenes, write_split
    from workbench.geometry_np import relative_pose

    scene = list_scenes(src_root)[0]
    n = len(scene)
    P = scene.poses
    step = relative_pose(P[-1], P[-2])  # the last frame in the one before it
    writer = SceneWriter(out / "long", scene.K)
    base = np.eye(4)
    for k in range(frames):
        i = k % n
        if k and i == 0:
            base = base @ P[-1] @ step
        writer.add_frame(scene.read_image(i), base @ P[i], scene.read_depth(i), scene.read_motion(i))
    writer.close()
    write_split(out, "train", ["long"])
    write_split(out, "val", [])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=40, help="frames of the 128x416 sequence for switching")
    p.add_argument("--long-frames", type=int, default=500, help="frames of the start-up sequence")
    p.add_argument("--switches", type=int, default=60)
    p.add_argument("--starts", type=int, default=3)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    args = p.parse_args(argv)
    print("command: " + " ".join([Path(sys.executable).name, *sys.argv]), flush=True)
    from workbench.machine import machine_line

    print(machine_line(), flush=True)  # speed is machine-specific

    import cv2

    cv2.setNumThreads(1)  # as `sfmwb app` does
    from workbench.app.headless import no_progress, wait_idle, wait_rendered
    from workbench.app.server import AppConfig, WorkbenchApp, load_inputs
    from workbench.data.synth import SynthConfig, generate
    from workbench.evaluation.gt_predictions import write_predictions_from_gt

    quiet = lambda m: None  # noqa: E731
    work = Path(tempfile.mkdtemp(prefix="app_switch."))
    try:
        t = time.perf_counter()
        data = work / "data"
        generate(
            data,
            SynthConfig(
                scenes=1,
                frames=args.frames,
                height=args.height,
                width=args.width,
                moving=3,
                seed=0,
                val_scenes=0,
            ),
        )
        names = ("ours", "sfmlearner", "epi-only")
        models = tuple(
            (n, write_predictions_from_gt(data, work / n, depth_noise=0.05 * (k + 1), seed=k))
            for k, n in enumerate(names)
        )
        print(
            f"data: {args.frames} frames {args.height}x{args.width}, 3 models "
            f"({time.perf_counter() - t:.1f} s to make)"
        )

        # ---- frame switch
        inputs = load_inputs(AppConfig(data=data, models=models), log=quiet)
        app = WorkbenchApp(inputs, port=8090, log=quiet).start()
        try:
            n = app.state.n_frames()
            render, callback, cpu = [], [], []
            load0 = os.getloadavg()[0]
            for k in range(args.switches):
                f = (k * 7 + 1) % n
                if f == app.state.view.frame:
                    f = (f + 1) % n
                t, c = time.perf_counter(), time.thread_time()
                app.scrub.gui_frame.value = f
                wait_rendered(app, 60)  # the render runs in the app's render loop
                callback.append(time.perf_counter() - t)
                cpu.append(time.thread_time() - c)
                render.append(app.last_render_s)
                time.sleep(0.05)  # a person scrubbing, not a tight loop: lets the metrics worker run
            pts = sum(v["points"] for v in app.last_frame_info["models"].values())
            wait_idle(app, 60)
        finally:
            app.stop()
        med = statistics.median(callback) * 1e3
        print(
            f"frame switch (slider to rendered frame, server side): median {med:.1f} ms, "
            f"p90 {sorted(callback)[int(0.9 * len(callback))] * 1e3:.1f} ms over {len(callback)} switches "
            f"({pts} predicted points + GT per frame); render alone median "
            f"{statistics.median(render) * 1e3:.1f} ms; "
            f"CPU time of the setting thread (not the render loop) "
            f"median {statistics.median(cpu) * 1e3:.1f} ms; "
            f"target < 100 ms: {'met' if med < 100 else 'NOT met'} "
            f"(load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: "
            "wall time above CPU time is time spent waiting for a core)"
        )

        # ---- start-up with cached predictions, long sequence
        t = time.perf_counter()
        long_root = _long_sequence(data, work / "long_data", args.long_frames)
        long_models = tuple(
            (n, write_predictions_from_gt(long_root, work / f"long_{n}", depth_noise=0.05 * (k + 1), seed=k))
            for k, n in enumerate(names)
        )
        print(f"start-up data: {args.long_frames} frames, 3 models ({time.perf_counter() - t:.1f} s to make)")
        cfg = AppConfig(data=long_root, models=long_models)
        t = time.perf_counter()
        load_inputs(cfg, log=quiet, progress=no_progress)
        first = time.perf_counter() - t
        starts = []
        for _ in range(args.starts):
            t = time.perf_counter()
            app = WorkbenchApp(load_inputs(cfg, log=quiet), port=8091, log=quiet).start()
            starts.append(time.perf_counter() - t)
            app.stop()
        print(
            f"start-up, {args.long_frames}-frame sequence, 3 models: first start (computes and "
            f"caches) {first:.1f} s; "
            f"with cached predictions median {statistics.median(starts):.2f} s over {len(starts)} starts "
            "(load inputs + start the server + first render)"
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
