"""The moving-object maps of one frame, for one or more checkpoints, as one PNG.

    .venv/bin/python scripts/moving_maps.py DATA --scene synth_006 [--frame 12] \
        --checkpoint ours=RUN/best.pt --checkpoint ours-flow=RUN2/best.pt --out docs/moving_maps.png

Top row (the frame and what needs no network): the target image, the ground-truth depth, the
motion class of each mover (across the epipolar lines / along them / with the camera, from
``epipolar/``; the motion ids without it) and the flow-epipolar residual (Sampson px of the DIS
flow under the five-point E, mean over the sources with an E). One row per checkpoint: its
depth, the residual of its own warp as the weight ``ours`` would give it (log r), the weight its
own objective applies (the mean over sources of ``applied_weight``: exp(r) x flow factor for
``ours-flow``, exp(r) for ``ours``, ones for the unweighted), and the auto-mask of its warp
(white: masked out). Every map comes from ``workbench.diagnostics.diagnose_scene_snippet``, as in
``sfmwb eval --moving``, the recordings and the app; nothing is computed here but the layout.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _error(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def frame_maps(data: Path, scene_name: str, frame: int, checkpoints: list[tuple[str, Path]]) -> dict:
    """The maps of the figure: {"target", "gt_depth", "classes" or "motion", "flow_residual",
    "models": [(name, {depth, ours_log_weight, applied_weight, auto_mask})]} (numpy arrays).
    WorkbenchError naming the file or the frame when one cannot be read or has no full snippet."""
    import numpy as np

    from workbench.data.folders import load_scene
    from workbench.data.snippets import source_offsets
    from workbench.diagnostics import diagnose_scene_snippet
    from workbench.diagnostics.moving import source_mean
    from workbench.errors import WorkbenchError
    from workbench.inference import load_model

    scene = load_scene(data / scene_name)
    models = [(name, load_model(path, "cpu")) for name, path in checkpoints]
    L = models[0][1].num_views if models else 3
    if frame is None:
        frame = busiest_frame(scene, L)
    offsets = source_offsets(L, 1)
    srcs = [frame + o for o in offsets]
    if frame < 0 or min(srcs) < 0 or max(srcs) >= len(scene):
        raise WorkbenchError(
            f"{scene.path}: frame {frame} has no full {L}-frame snippet (the scene has {len(scene)} frames)"
        )
    ev = diagnose_scene_snippet(scene, frame, offsets)  # E, flow and classes, shared by every model
    flow, flow_ok = ev.flow_score()
    out: dict = {"target": ev.images[frame], "flow_residual": np.where(flow_ok, flow, np.nan), "models": []}
    out["frame"] = frame
    out["gt_depth"] = scene.read_depth(frame) if scene.has_depth else None
    out["classes"] = ev.classes
    out["motion"] = ev.motion
    for name, model in models:
        mev = ev.with_model(model)  # its own objective, given the same E and flow (ours-flow)
        diag = mev.diagnostics
        evidence = diag.evidence(0)
        m = diag.numpy(0)
        score, ok = evidence["epipolar_weight"]
        applied, ok_a = source_mean(m["applied_weight"], m["valid"])
        margin = evidence.get("auto_mask")
        out["models"].append(
            (
                name,
                {
                    "depth": 1.0 / mev.outputs.disps[0][0, 0].numpy(),
                    "ours_log_weight": np.where(ok, np.log(np.maximum(score, 1.0)), np.nan),
                    "applied_weight": np.where(ok_a, applied, np.nan),
                    "auto_mask": None if margin is None else np.where(margin[1], margin[0] >= 0, np.nan),
                },
            )
        )
    return out


def busiest_frame(scene, length: int) -> int:
    """The frame with a full snippet, a usable five-point E for every source and the most pixels
    of movers across the epipolar lines (then of any movers); WorkbenchError where none has an E."""
    import numpy as np

    from workbench.data.snippets import source_offsets
    from workbench.diagnostics import snippet_essential, snippet_motion_classes
    from workbench.errors import WorkbenchError

    offsets = source_offsets(length, 1)
    best, best_key = None, None
    for t in range(-min(offsets), len(scene) - max(offsets)):
        srcs = [t + o for o in offsets]
        _, E_valid, _ = snippet_essential(scene, t, srcs)
        if not np.all(E_valid) or not scene.has_motion:
            continue
        motion = scene.read_motion(t)
        classes = snippet_motion_classes(scene, t, srcs, motion)
        key = (0 if classes is None else int((classes == 1).sum()), int((motion > 0).sum()))
        if best_key is None or key > best_key:
            best, best_key = t, key
    if best is None:
        raise WorkbenchError(f"{scene.path}: no frame with motion masks and a five-point E for every source")
    return best


def plot(maps: dict, title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from workbench.app.images import MOTION_CLASS_COLORS, colorize_classes

    rows = 1 + len(maps["models"])
    fig, axes = plt.subplots(rows, 4, figsize=(16, 2.1 * rows + 0.6), squeeze=False)

    def show(ax, img, label, **kw):
        ax.set_title(label, fontsize=9)
        ax.axis("off")
        if img is None:
            ax.text(0.5, 0.5, "none here", ha="center", va="center", transform=ax.transAxes, color="0.4")
            return
        im = ax.imshow(img, **kw)
        if img.ndim == 2 and kw.get("cmap") not in (None, "gray"):
            fig.colorbar(im, ax=ax, fraction=0.03, pad=0.01)

    gt = maps["gt_depth"]
    vmax = float(np.nanpercentile(gt[gt > 0], 95)) if gt is not None and (gt > 0).any() else None
    show(axes[0, 0], maps["target"], "target")
    show(
        axes[0, 1],
        None if gt is None else np.where(gt > 0, gt, np.nan),
        "ground-truth depth (m)",
        cmap="magma_r",
        vmin=0,
        vmax=vmax,
    )
    if maps["classes"] is not None:
        show(axes[0, 2], colorize_classes(maps["classes"]), "motion class of each mover")
        handles = [plt.Rectangle((0, 0), 1, 1, color=np.array(c) / 255) for c in MOTION_CLASS_COLORS.values()]
        axes[0, 2].legend(handles, list(MOTION_CLASS_COLORS), fontsize=7, loc="lower right")
    else:
        show(axes[0, 2], maps["motion"], "motion ids", cmap="tab20")
    show(
        axes[0, 3],
        maps["flow_residual"],
        "flow-epipolar residual (Sampson px)",
        cmap="inferno",
        vmin=0,
        vmax=3,
    )
    for k, (name, m) in enumerate(maps["models"], start=1):
        show(
            axes[k, 0],
            m["depth"],
            f"{name}: depth (network scale)",
            cmap="magma_r",
            vmax=float(np.nanpercentile(m["depth"], 95)),
        )
        show(axes[k, 1], m["ours_log_weight"], f"{name}: residual of its warp, log r", cmap="viridis")
        show(
            axes[k, 2],
            m["applied_weight"],
            f"{name}: weight it applies (mean over sources)",
            cmap="cividis",
            vmin=0,
        )
        show(
            axes[k, 3], m["auto_mask"], f"{name}: auto-mask (white: masked out)", cmap="gray", vmin=0, vmax=1
        )
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    from workbench.atomic import figure_png

    return figure_png(fig, dpi=100)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", type=Path, help="a dataset of sequence folders (the synthetic world)")
    p.add_argument("--scene", required=True)
    p.add_argument(
        "--frame",
        type=int,
        default=None,
        help="default: the frame with an E for every source and the most movers across the lines",
    )
    p.add_argument("--checkpoint", action="append", default=[], metavar="NAME=CKPT")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "moving_maps.png")
    args = p.parse_args(argv)
    print("$ " + shlex.join(["scripts/moving_maps.py", *argv]), flush=True)
    checkpoints = []
    for spec in args.checkpoint:
        name, sep, path = spec.partition("=")
        if not sep or not name:
            return _error(f"--checkpoint {spec!r}: give NAME=CKPT")
        checkpoints.append((name, Path(path)))
    from workbench.atomic import atomic_write_bytes
    from workbench.errors import WorkbenchError

    try:
        maps = frame_maps(args.data, args.scene, args.frame, checkpoints)
        png = plot(maps, f"{args.scene} frame {maps['frame']}")
        atomic_write_bytes(args.out, png)
    except (WorkbenchError, FileNotFoundError) as e:
        return _error(str(e))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
