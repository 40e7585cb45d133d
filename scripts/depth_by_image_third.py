"""Where in the image a model's depth is wrong: median-scaled abs rel and the scaled depth's median
ratio to the scan, in the left, centre and right third of every frame that has a depth file.

    python scripts/depth_by_image_third.py DATA/SCENE [RUN_A/last.pt ...] [--constant] [--json OUT]

DATA/SCENE is a prepared scene folder with depth files (depth/NNNNNN.npy in metres, 0 = no
reading). Each frame is median-scaled over all its readings under 80 m and clamped to the cap, as
`sfmwb eval depth` scores a frame (no crop), then split by column: a ratio above 1 in a third means the
model puts that part of the scene too far relative to the rest. Written for the KITTI drive,
where a tanker lorry moving beside the ego car fills the right third (docs/results.md, section 3).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from workbench.atomic import atomic_write_text
from workbench.data.folders import load_scene
from workbench.errors import WorkbenchError
from workbench.evaluation.image_thirds import THIRDS, third_errors
from workbench.inference import load_model
from workbench.study.scripts import exit_status


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", type=Path)
    ap.add_argument("checkpoints", type=Path, nargs="*")
    ap.add_argument(
        "--constant", action="store_true", help="a row for a constant depth too (a model that learns nothing)"
    )
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if not args.checkpoints and not args.constant:
        ap.error("give a checkpoint or --constant")
    return exit_status(lambda: _print_thirds(args))


def _print_thirds(args: argparse.Namespace) -> None:
    scene = load_scene(args.scene)
    if not scene.depth_frames:
        raise WorkbenchError(f"{args.scene / 'depth'}: no depth files (prepare the scene with depth first)")
    images = [scene.read_image(i) for i in scene.depth_frames]
    gts = [scene.read_depth(i).astype(np.float64) for i in scene.depth_frames]
    result = {}
    rows = [("constant depth", None)] if args.constant else []
    for name, ckpt in rows + [(str(c), c) for c in args.checkpoints]:
        if ckpt is None:
            preds = [np.ones(image.shape[:2]) for image in images]
        else:
            preds = load_model(ckpt, device="cpu").predict_depth(images)
        per_third: dict[str, list[dict]] = {t: [] for t in THIRDS}
        for gt, pred in zip(gts, preds, strict=True):
            for t, v in third_errors(pred, gt).items():
                per_third[t].append(v)
        result[name] = {
            t: {
                "abs_rel": float(np.mean([v["abs_rel"] for v in vs])),
                "ratio": float(np.median([v["ratio"] for v in vs])),
                "frames": len(vs),
            }
            for t, vs in per_third.items()
            if vs
        }
        row = "  ".join(
            f"{t}: abs rel {v['abs_rel']:.3f}, ratio {v['ratio']:.2f}" for t, v in result[name].items()
        )
        print(f"{name}  ({len(images)} frames)\n    {row}")
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
