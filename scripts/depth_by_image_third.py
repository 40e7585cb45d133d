"""Where in the image a model's depth is wrong: median-scaled abs rel and the scaled depth's median
ratio to the scan, in the left, centre and right third of every frame that has a depth file.

    python scripts/depth_by_image_third.py DATA/SCENE RUN_A/last.pt [RUN_B/last.pt ...] [--json OUT]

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
from workbench.depth_metrics import DepthEvalConfig, compute_errors, resize_depth, valid_mask
from workbench.errors import WorkbenchError
from workbench.inference import load_model

THIRDS = ("left", "centre", "right")
# as `sfmwb eval depth` scores a frame (80 m cap, predictions clamped to it), without the crop
EVAL = DepthEvalConfig(max_depth=80.0, crop="none")


def third_errors(pred: np.ndarray, gt: np.ndarray) -> dict[str, dict[str, float]]:
    """pred (h, w) depth, resized to gt (H, W) metres (0 = no reading) -> per third of the columns
    {abs_rel, ratio (median of scaled pred / gt), n} after median scaling over the whole frame."""
    valid = valid_mask(gt, EVAL)
    if not valid.any():
        raise WorkbenchError("a depth file with no reading up to 80 m")
    pred = resize_depth(pred, gt.shape).astype(np.float64)
    scaled = np.clip(pred * (np.median(gt[valid]) / np.median(pred[valid])), EVAL.min_depth, EVAL.max_depth)
    W = gt.shape[1]
    out = {}
    for k, name in enumerate(THIRDS):
        m = valid.copy()
        m[:, : k * W // 3] = False
        m[:, (k + 1) * W // 3 :] = False
        if m.any():
            out[name] = {
                "abs_rel": compute_errors(gt[m], scaled[m])["abs_rel"],
                "ratio": float(np.median(scaled[m] / gt[m])),
                "n": int(m.sum()),
            }
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", type=Path)
    ap.add_argument("checkpoints", type=Path, nargs="+")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    scene = load_scene(args.scene)
    if not scene.depth_frames:
        raise WorkbenchError(f"{args.scene / 'depth'}: no depth files (prepare the scene with depth first)")
    images = [scene.read_image(i) for i in scene.depth_frames]
    gts = [scene.read_depth(i).astype(np.float64) for i in scene.depth_frames]
    result = {}
    for ckpt in args.checkpoints:
        preds = load_model(ckpt, device="cpu").predict_depth(images)
        per_third: dict[str, list[dict]] = {t: [] for t in THIRDS}
        for gt, pred in zip(gts, preds, strict=True):
            for t, v in third_errors(pred, gt).items():
                per_third[t].append(v)
        result[str(ckpt)] = {
            t: {
                "abs_rel": float(np.mean([v["abs_rel"] for v in vs])),
                "ratio": float(np.median([v["ratio"] for v in vs])),
                "frames": len(vs),
            }
            for t, vs in per_third.items()
            if vs
        }
        row = "  ".join(
            f"{t}: abs rel {v['abs_rel']:.3f}, ratio {v['ratio']:.2f}" for t, v in result[str(ckpt)].items()
        )
        print(f"{ckpt}  ({len(images)} frames)\n    {row}")
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except WorkbenchError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
