"""The paper's epipolar-mask figure on a real drive: for a few frames with moving cars, the
weight a model's epipolar loss puts on each pixel beside every other evidence of motion.

    .venv/bin/python scripts/epipolar_mask_figure.py DATA --checkpoint RUN/best.pt \
        [--scene NAME] [--frames 12,20,28 | --count 3] --out docs/kitti0926_epipolar_masks.png

One row per frame: the target, the next frame (the source), then, under the model's own warp,
the epipolar weight exp(r) its loss applies (coloured by log10 r, r the residual of the warped
pixel against the five-point epipolar line), and beside it the other evidence maps: the
flow-epipolar residual (Sampson px of the DIS flow under the same five-point E; no network), the
auto-mask of the warp (white: the unwarped source matches at least as well, so monodepth2 would
drop the pixel), the photometric error before weighting, and the predicted depth. Each map is
the mean over the sources that have a five-point E (the photometric error: over the valid
sources). Every map comes from ``workbench.diagnostics`` (the objective's own maps, as the app,
the recordings and ``sfmwb eval --moving`` show them); this script only lays them out.

Default frames: those with a five-point E for every source whose flow-epipolar residual is
over 1 px on the most pixels (the clearest movers), at least 4 frames apart.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

FLOW_MOVING_PX = 1.0  # a flow-epipolar residual above this marks a likely mover (frame choice)
MIN_GAP = 4  # default frames are at least this far apart


def _error(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def snippet_evidence(scene, t: int, length: int, model=None):
    """``diagnostics.diagnose_scene_snippet`` of target t (E, flow and, with `model`, its maps)."""
    from workbench.data.snippets import source_offsets
    from workbench.diagnostics import diagnose_scene_snippet

    return diagnose_scene_snippet(scene, t, source_offsets(length, 1), model=model)


def flow_evidence(scene, t: int, length: int):
    """The flow-epipolar residual of target t, mean over the sources with an E -> (residual
    (H, W) float64 Sampson px, NaN where none; E (S, 3, 3); E_valid (S,); e_source)."""
    import numpy as np

    ev = snippet_evidence(scene, t, length)
    flow, flow_ok = ev.flow_score()
    return np.where(flow_ok, flow, np.nan), ev.E, ev.E_valid, ev.e_source


def pick_frames(scene, length: int, count: int) -> list[int]:
    """`count` targets with an E for every source, most pixels over FLOW_MOVING_PX first, at
    least MIN_GAP apart, returned in temporal order; WorkbenchError where none has an E."""
    import numpy as np

    from workbench.data.snippets import snippet_targets
    from workbench.errors import WorkbenchError

    scored = []
    for t in snippet_targets(len(scene), length, 1):
        flow, _, E_valid, _ = flow_evidence(scene, t, length)
        if E_valid.all():
            scored.append((float(np.mean(np.nan_to_num(flow) > FLOW_MOVING_PX)), t))
    if not scored:
        raise WorkbenchError(f"{scene.path}: no frame has a five-point E for every source")
    chosen: list[int] = []
    for _, t in sorted(scored, reverse=True):
        if all(abs(t - c) >= MIN_GAP for c in chosen):
            chosen.append(t)
        if len(chosen) == count:
            break
    return sorted(chosen)


def frame_maps(model, scene, t: int) -> dict:
    """The maps of one row, each (H, W) at the model's input size except the images:
    target, source (H0, W0, 3) uint8; log10_r (log10 of the residual behind the applied weight,
    NaN where no E or no valid warp); flow_residual (H0, W0) px; auto_mask (1 masked, 0 kept,
    NaN none); photometric; depth (network scale); e_source."""
    import numpy as np

    from workbench.diagnostics.moving import source_mean

    ev = snippet_evidence(scene, t, model.num_views, model)
    srcs, images, outputs, diag = ev.sources, ev.images, ev.outputs, ev.diagnostics
    flow, flow_ok = ev.flow_score()
    flow = np.where(flow_ok, flow, np.nan)
    m = diag.numpy(0)
    with_E = m["valid"] & m["E_valid"][:, None, None]
    applied, ok = source_mean(m["applied_weight"], with_E)
    with np.errstate(divide="ignore", invalid="ignore"):
        log10_r = np.where(ok, np.log10(np.maximum(np.log(np.maximum(applied, 1.0)), 1e-7)), np.nan)
    photo, ok_p = source_mean(m["photometric_error"], m["valid"])
    margin = diag.evidence(0).get("auto_mask")
    auto = None if margin is None else np.where(margin[1], (margin[0] >= 0).astype(float), np.nan)
    return {
        "frame": t,
        "target": images[t],
        "source": images[srcs[-1]],
        "source_frame": srcs[-1],
        "log10_r": log10_r,
        "flow_residual": flow,
        "auto_mask": auto,
        "photometric": np.where(ok_p, photo, np.nan),
        "depth": 1.0 / outputs.disps[0][0, 0].cpu().numpy(),
        "e_source": ev.e_source,
        "weighting": diag.weighting,
    }


COLUMNS = (  # key, title, matplotlib keyword arguments
    ("target", "target #{frame}", {}),
    ("source", "source #{source_frame}", {}),
    ("log10_r", "epipolar weight exp(r) of the warp\n(log10 r)", {"cmap": "inferno", "vmin": -4, "vmax": 0}),
    (
        "flow_residual",
        "flow-epipolar residual\n(Sampson px, no network)",
        {"cmap": "inferno", "vmin": 0, "vmax": 3},
    ),
    ("auto_mask", "auto-mask of the warp\n(white: masked out)", {"cmap": "gray", "vmin": 0, "vmax": 1}),
    ("photometric", "photometric error\n(before weighting)", {"cmap": "magma", "vmin": 0, "vmax": 0.6}),
    ("depth", "predicted depth\n(network scale)", {"cmap": "magma_r"}),
)


def plot(rows: list[dict], title: str) -> bytes:
    """The figure as PNG bytes: one row per frame, one column per COLUMNS entry (column titles
    on the first row, colour bars under the last)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    h, w = rows[0]["target"].shape[:2]
    cols = len(COLUMNS)
    size = (2.7 * cols, 2.7 * h / w * len(rows) + 1.3)
    fig, axes = plt.subplots(len(rows), cols, figsize=size, squeeze=False, layout="constrained")
    for r, maps in enumerate(rows):
        for c, (key, label, kw) in enumerate(COLUMNS):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0 or c < 2:
                ax.set_title(label.format(**maps), fontsize=8)
            img = maps[key]
            if img is None or (img.ndim == 2 and not np.isfinite(img).any()):
                ax.text(0.5, 0.5, "none here", ha="center", va="center", transform=ax.transAxes)
                continue
            if key == "depth":
                kw = {**kw, "vmax": float(np.nanpercentile(img, 95))}
            shown = ax.imshow(img, interpolation="nearest", aspect="auto", **kw)
            if img.ndim == 2 and r == len(rows) - 1 and key != "auto_mask":
                fig.colorbar(shown, ax=ax, orientation="horizontal", fraction=0.08, pad=0.03)
    fig.suptitle(title, fontsize=9)
    from workbench.atomic import figure_png

    return figure_png(fig, dpi=85)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", type=Path, help="a dataset of sequence folders (sfmwb prepare ...)")
    p.add_argument("--checkpoint", type=Path, required=True, help="an sfmwb checkpoint (best.pt)")
    p.add_argument("--scene", default=None, help="scene folder name (default: the first)")
    p.add_argument("--frames", default=None, help="comma-separated targets (default: --count picked)")
    p.add_argument("--count", type=int, default=3, help="how many frames to pick (default 3)")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "kitti0926_epipolar_masks.png")
    args = p.parse_args(argv)
    print("$ " + shlex.join(["scripts/epipolar_mask_figure.py", *argv]), flush=True)
    from workbench.atomic import atomic_write_bytes
    from workbench.data.folders import list_scenes, load_scene
    from workbench.errors import WorkbenchError
    from workbench.inference import load_model

    try:
        scene = load_scene(args.data / args.scene) if args.scene else list_scenes(args.data)[0]
        model = load_model(args.checkpoint, "cpu")
        if args.frames:
            frames = [int(f) for f in args.frames.split(",")]
        else:
            frames = pick_frames(scene, model.num_views, args.count)
        rows = [frame_maps(model, scene, t) for t in frames]
        title = (
            # the run folder's name, not the machine's path, goes into a figure that may be committed
            f"{scene.name}: {model.variant} ({args.checkpoint.parent.name}/{args.checkpoint.name}, "
            f"step {model.step}); "
            f"E from {rows[0]['e_source']}; the model's loss weights by {rows[0]['weighting']}"
        )
        atomic_write_bytes(args.out, plot(rows, title))
    except (WorkbenchError, FileNotFoundError, ValueError) as e:
        return _error(str(e))
    print(f"wrote {args.out} (frames {', '.join(map(str, frames))})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
