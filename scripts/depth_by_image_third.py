"""Where in the image a model's depth is wrong: median-scaled abs rel and the scaled depth's median
ratio to the scan, in the left, centre and right third of every frame that has a depth file.

    python scripts/depth_by_image_third.py DATA/SCENE RUN_A/last.pt [RUN_B/last.pt ...] [--json OUT]

DATA/SCENE is a prepared scene folder (frames NNNNNN.png, depth/NNNNNN.npy in metres, 0 = no
reading, at the model's size). Each frame is median-scaled over all its readings up to 80 m (as
the Eigen protocol scales a frame), then split by column: a ratio above 1 in a third means the
model puts that part of the scene too far relative to the rest. Written for the KITTI drive,
where a tanker lorry moving beside the ego car fills the right third (docs/results.md, section 3).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from workbench.atomic import atomic_write_text  # noqa: E402
from workbench.errors import WorkbenchError  # noqa: E402
from workbench.inference import load_model  # noqa: E402

CAP_M = 80.0
THIRDS = ("left", "centre", "right")


def third_errors(pred: np.ndarray, gt: np.ndarray) -> dict[str, dict[str, float]]:
    """pred, gt: (H, W) depth in metres (gt 0 = no reading) -> per third of the columns
    {abs_rel, ratio (median of scaled pred / gt), n} after median scaling over the whole frame."""
    valid = (gt > 0) & (gt <= CAP_M)
    if not valid.any():
        raise WorkbenchError("a depth file with no reading up to 80 m")
    scaled = pred * (np.median(gt[valid]) / np.median(pred[valid]))
    W = gt.shape[1]
    out = {}
    for k, name in enumerate(THIRDS):
        cols = np.zeros_like(valid)
        cols[:, k * W // 3 : (k + 1) * W // 3] = True
        m = valid & cols
        if not m.any():
            continue
        out[name] = {
            "abs_rel": float(np.mean(np.abs(scaled[m] - gt[m]) / gt[m])),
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
    depth_dir = args.scene / "depth"
    files = sorted(depth_dir.glob("*.npy")) if depth_dir.is_dir() else []
    if not files:
        raise WorkbenchError(f"{depth_dir}: no depth files (prepare the scene with depth first)")
    frames = []
    for f in files:
        img = cv2.imread(str(args.scene / f"{f.stem}.png"), cv2.IMREAD_COLOR)
        if img is None:
            raise WorkbenchError(f"{args.scene / (f.stem + '.png')}: not a readable image")
        frames.append((f.stem, cv2.cvtColor(img, cv2.COLOR_BGR2RGB), np.load(f).astype(np.float64)))
    result = {}
    for ckpt in args.checkpoints:
        model = load_model(ckpt, device="cpu")
        preds = model.predict_depth([img for _, img, _ in frames])
        per_third: dict[str, list[dict]] = {t: [] for t in THIRDS}
        for (_, _, gt), pred in zip(frames, preds, strict=True):
            if pred.shape != gt.shape:
                pred = cv2.resize(pred, (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_LINEAR)
            for t, v in third_errors(pred.astype(np.float64), gt).items():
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
        print(f"{ckpt}  ({len(frames)} frames)\n    {row}")
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except WorkbenchError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
