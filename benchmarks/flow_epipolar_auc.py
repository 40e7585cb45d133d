"""Moving-object AUC of the flow-epipolar residual per motion class, on held-out scenes
of the synthetic world with movers that cross the epipolar lines.

    .venv/bin/python benchmarks/flow_epipolar_auc.py                    # defaults below
    .venv/bin/python benchmarks/flow_epipolar_auc.py --scenes 2 --frames 40 --height 128 --width 416 \
        --mix crossing=2,pedestrian=2,lane-change=1,along=1,ahead=1,oncoming=1 --ego-turn 8 --preset medium

Builds the world (`sfmwb synth` with --motion-mix / --ego-turn), the five-point cache
(`sfmwb essential`) and the DIS flow cache (`sfmwb flow`), then scores every pixel of every
(target, source) pair with a usable five-point E by the Sampson distance in pixels of its
correspondence (workbench.flow_kernels.flow_epipolar_residual) and pools the ROC AUC of each
motion class of the epipolar ground truth (epipolar/) against the static pixels (sky left out:
it has no depth). Correspondences: the ground-truth flow, or DIS; lines: the five-point E, or the
ground-truth E. Target: DIS + five-point >= 0.9 for `across` at 128x416.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", type=int, default=2)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--mix", default="crossing=2,pedestrian=2,lane-change=1,along=1,ahead=1,oncoming=1")
    p.add_argument("--ego-turn", type=float, default=8.0)
    p.add_argument(
        "--seed", type=int, default=100, help="seed of the world (default 100: not a training seed)"
    )
    p.add_argument("--preset", default="medium", choices=["ultrafast", "fast", "medium"])
    p.add_argument("--finest-scale", type=int, default=0)
    args = p.parse_args(argv)
    print("$ " + shlex.join([sys.executable, "benchmarks/flow_epipolar_auc.py", *argv]), flush=True)
    from workbench.machine import machine_line

    print(machine_line(), flush=True)  # the AUC does not depend on it, but DIS's output may

    import numpy as np

    from workbench.cli import main as sfmwb
    from workbench.data.epipolar_truth import CLASS_NAMES, CLASS_NONE
    from workbench.data.folders import list_scenes
    from workbench.dense_flow import load_flow_cache
    from workbench.diagnostics.moving import roc_auc
    from workbench.fivepoint import load_essential_cache
    from workbench.flow_kernels import FlowConfig, flow_epipolar_residual
    from workbench.geometry_np import essential_from_pose, relative_pose

    with tempfile.TemporaryDirectory(prefix="flow_auc.") as tmp:
        data = Path(tmp) / "data"
        t0 = time.perf_counter()
        common = ["--scenes", str(args.scenes), "--frames", str(args.frames), "--val-scenes", "0"]
        size = ["--height", str(args.height), "--width", str(args.width), "--seed", str(args.seed)]
        motion = ["--motion-mix", args.mix, "--ego-turn", str(args.ego_turn)]
        rc = sfmwb(["synth", str(data), *common, *size, *motion])
        rc = rc or sfmwb(["essential", str(data), "--no-progress"])
        flow_opts = ["--preset", args.preset, "--finest-scale", str(args.finest_scale)]
        rc = rc or sfmwb(["flow", str(data), "--no-progress", *flow_opts])
        if rc:
            return rc
        print(f"data, five-point and flow caches: {time.perf_counter() - t0:.0f} s")
        methods = ("true flow + five-point E", "DIS + five-point E", "DIS + true E")
        scores = {m: {"static": [], **{c: [] for c in CLASS_NAMES if c != CLASS_NONE}} for m in methods}
        pairs = 0
        config = FlowConfig(args.preset, None if args.finest_scale == -1 else args.finest_scale)
        for scene in list_scenes(data):
            essential = load_essential_cache(scene, 3, 1)
            flows = load_flow_cache(scene, 3, 1, config)
            for k, (t, s) in enumerate(zip(essential.targets, essential.sources, strict=True)):
                if essential.status[k] != 0:
                    continue
                direction = "next" if s > t else "prev"
                motion = scene.read_motion(t)
                cls = scene.read_epipolar(t, direction).class_map(motion)
                has_depth = scene.read_depth(t) > 0
                E_true = essential_from_pose(relative_pose(scene.poses[t], scene.poses[s]))
                true_flow = scene.read_flow(t, direction)
                dis = flows.for_pair(t, s)
                for m, (flow, E) in zip(
                    methods, ((true_flow, essential.E[k]), (dis, essential.E[k]), (dis, E_true)), strict=True
                ):
                    r = flow_epipolar_residual(flow, E, scene.K)
                    ok = has_depth & np.isfinite(r)
                    scores[m]["static"].append(r[ok & (motion == 0)])
                    for c in CLASS_NAMES:
                        if c != CLASS_NONE:
                            scores[m][c].append(r[ok & (motion > 0) & (cls == c)])
                pairs += 1
        print(f"{pairs} pairs with a usable five-point E; pooled AUC against static pixels:")
        header = "".join(f"{CLASS_NAMES[c]:>14}" for c in CLASS_NAMES if c != CLASS_NONE)
        print(f"{'':28}{header}")
        for m in methods:
            static = np.concatenate(scores[m]["static"])
            row = ""
            for c in CLASS_NAMES:
                if c == CLASS_NONE:
                    continue
                pos = np.concatenate(scores[m][c]) if scores[m][c] else np.zeros(0)
                auc = roc_auc(np.concatenate([pos, static]), np.r_[np.ones(len(pos)), np.zeros(len(static))])
                row += f"{auc:>8.3f} ({len(pos) / 1000:>3.0f}k)"
            print(f"{m:28}{row}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
