"""A short training run on the TUM RGB-D frames in ../shared/data, scored against the Kinect and
the motion capture.

Steps (each an `sfmwb` command, printed before it runs; a second call reuses WORK):
  1. prepare tum at full size (640x480; the 2 frames without a mocap pose are left out),
  2. essential with the training stride (5 frames = 1/6 s apart: at stride 4 half the pairs
     move too little for the five-point algorithm, at 5 six of eight are usable),
  3. train `ours` at 192x256 for --steps steps,
  4. eval depth against the Kinect depth (median scaling, 10 m cap), for the trained network and
     for a constant depth (what median scaling alone gives),
  5. eval pose against the motion capture: snippet ATE, ATDE against the five-point algorithm.
Printed: the training loss at the start and end, how many steps were non-finite, the
validation loss, and the metrics. There are only 14 usable frames, so training and evaluation
see the same frames: this is a smoke run on real camera data, not a held-out result.

    python scripts/tum_smoke.py --work WORK/tum-smoke --steps 300
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TUM = ROOT.parent / "shared" / "data" / "tum_fr3_office"


def sfmwb(*args: str) -> None:
    cmd = [sys.executable, "-m", "workbench", *args]
    print("$ sfmwb " + shlex.join(args), flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", required=True, help="folder for the data, the run and the reports")
    p.add_argument("--tum", default=str(TUM), help="TUM sequence folder (default: ../shared/data)")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--stride", type=int, default=5)
    p.add_argument("--height", type=int, default=192)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--max-depth", type=float, default=10.0)
    args = p.parse_args()
    print("command:", shlex.join([sys.executable, *sys.argv]), flush=True)

    import numpy as np

    work = Path(args.work)
    data, run = work / "data", work / "run"
    t0 = time.perf_counter()
    if not (data / "train.txt").is_file():
        sfmwb("prepare", "tum", args.tum, "--out", str(data), "--height", "480", "--width", "640")
    sfmwb("essential", str(data), "--stride", str(args.stride), "--no-progress")
    train = [
        "train", str(data), "--out", str(run), "--variant", "ours", "--steps", str(args.steps),
        "--height", str(args.height), "--width", str(args.width), "--stride", str(args.stride),
        "--val-every", "50", "--checkpoint-every", "100", "--workers", "0", "--no-progress",
    ]  # fmt: skip
    if (run / "last.pt").is_file():
        train.append("--resume")
    sfmwb(*train)
    t_train = time.perf_counter() - t0

    events = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line]
    steps = [e for e in events if e.get("event") == "step"]
    nonfinite = [e for e in events if e.get("event") in ("nonfinite", "skipped")]
    vals = [e for e in events if e.get("event") == "validation"]
    k = max(1, min(5, len(steps) // 4))
    first = statistics.mean(e["loss"] for e in steps[:k])
    last = statistics.mean(e["loss"] for e in steps[-k:])
    all_finite = all(np.isfinite(e["loss"]) for e in steps)

    ckpt = run / "last.pt"
    depth_json, const_json, pose_json = work / "depth.json", work / "depth_constant.json", work / "pose.json"
    cap = str(args.max_depth)
    sfmwb("eval", "depth", "--data", str(data), "--split", "all", "--checkpoint", str(ckpt),
          "--max-depth", cap, "--json", str(depth_json), "--no-progress")  # fmt: skip
    n_frames = json.loads(depth_json.read_text())["n_images"]
    const = work / "constant_depth.npy"
    np.save(const, np.ones((n_frames, args.height, args.width), np.float32))
    sfmwb("eval", "depth", "--data", str(data), "--split", "all", "--predictions", str(const),
          "--max-depth", cap, "--json", str(const_json), "--no-progress")  # fmt: skip
    sfmwb("eval", "pose", "--data", str(data), "--split", "all", "--checkpoint", str(ckpt),
          "--stride", str(args.stride), "--five-point", "--json", str(pose_json),
          "--no-progress")  # fmt: skip

    depth, constant, pose = (json.loads(f.read_text()) for f in (depth_json, const_json, pose_json))
    # reference: the ATE of predicting no motion (every frame at the first), SfMLearner's formula
    from workbench.data.folders import read_poses_file
    from workbench.geometry_np import relative_pose

    T = read_poses_file(data / "tum_fr3_office" / "poses.txt")
    still = []
    for s in pose["snippets"]:
        xyz = relative_pose(T[s["frames"]], T[s["frames"][0]])[:, :3, 3]  # each frame in the first's
        still.append(float(np.sqrt((xyz**2).sum()) / len(xyz)))
    keys = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]
    print(f"\nTUM fr3 office, {n_frames} frames, `ours` at {args.height}x{args.width}, stride {args.stride}")
    print(
        f"training: {len(steps)} logged steps up to step {steps[-1]['step']}; loss {first:.4f} (mean of "
        f"the first {k} logged) -> {last:.4f} (last {k}); every logged loss finite: {all_finite}; "
        f"non-finite events: {len(nonfinite)}; prepare + essential + train took "
        f"{t_train / 60:.1f} min in this call"
    )
    if vals:
        print(f"validation loss: {vals[0]['val_loss']:.4f} (step {vals[0]['step']}) -> "
              f"{vals[-1]['val_loss']:.4f} (step {vals[-1]['step']})")  # fmt: skip
    print(f"depth vs Kinect (median-scaled, 0 < gt < {args.max_depth:g} m):")
    print("  " + " ".join(f"{k:>9s}" for k in ["", *keys]))
    for name, r in (("trained", depth), ("constant", constant)):
        print("  " + f"{name:>9s}" + " ".join(f"{r[k]:9.4f}" for k in keys))
    print(
        f"pose vs mocap ({pose['n_snippets']} snippets of {pose['length']}): ATE {pose['ate_mean']:.4f} "
        f"+- {pose['ate_std']:.4f} m; ATDE net {pose['atde_mean']:.4f} rad, five-point "
        f"{pose['atde_five_point_mean']:.4f} rad"
    )
    print(f"  no-motion prediction: ATE {min(still):.4f}-{max(still):.4f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
