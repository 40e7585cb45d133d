"""`sfmwb predict CHECKPOINT DATA --out OUT`: depth for every image, poses for every snippet.

DATA is one of
- a sequence-folder dataset (scene folders with cam.txt; ``--split`` train/val or all scenes),
- a split list (a .txt of image paths relative to ``--root``, default the list's folder, e.g.
  KITTI's test_files_eigen.txt against a KITTI raw root), in the list's order,
- a plain folder of images: each is centre-cropped to the model's aspect first (the Make3D
  protocol of the paper).

Writes (DEVELOPERS.md, "Predictions on disk"): ``OUT/depth.npy`` (N, H, W) float32 depth at the
model's size (SfMLearner's format), ``OUT/frames.txt`` (``scene frame_stem`` per row),
with ``--png`` ``OUT/png/<scene>/<stem>.png`` colour-mapped disparity (for a split list,
<scene> is the entry's folder, which must stay inside OUT/png: no ``..``, not absolute), and with ``--poses``
(sequence folders) ``OUT/poses/<scene>/%06d.txt``: SfMLearner's snippet files, named after the
snippet's first frame, lines ``t tx ty tz qx qy qz qw`` of each frame relative to the first.

OUT is written whole: into a folder beside it, renamed into place when every file is there, with
``OUT/.sfmwb-predictions.json`` naming what wrote it (checkpoint, data, counts). An OUT that holds
that marker is replaced only once the new predictions are complete, so a killed or failed run
leaves the old ones as they were, never depth of one model beside poses of another. The files
a user added to such an OUT (an eval report, notes) are carried into the new one
(:func:`keep_users_files`); the old run's own files go with it. An OUT without the marker that
holds anything is refused.
"""

from __future__ import annotations

import argparse

from workbench.cli_types import existing_dir, existing_file, existing_path, int_range, output_dir, text

NAME = "predict"
HELP = "predict depth (SfMLearner .npy) and snippet poses with a checkpoint"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "checkpoint",
        metavar="CHECKPOINT",
        type=existing_file,
        help="an sfmwb checkpoint (last.pt, best.pt, imported)",
    )
    p.add_argument(
        "data",
        metavar="DATA",
        type=existing_path,
        help="sequence-folder dataset, split list (.txt) or folder of images",
    )
    p.add_argument("--out", required=True, type=output_dir, help="output folder")
    p.add_argument(
        "--split",
        choices=["train", "val", "all"],
        default="all",
        help="which scenes of a sequence-folder dataset (default: all scene folders)",
    )
    p.add_argument(
        "--root",
        type=existing_dir,
        default=None,
        help="base folder of the paths in a split list (default: its folder)",
    )
    p.add_argument("--png", action="store_true", help="also write colour-mapped disparity PNGs")
    p.add_argument(
        "--poses", action="store_true", help="also write SfMLearner snippet pose files (sequence folders)"
    )
    p.add_argument("--stride", type=int_range(1), default=1, help="frame stride of the pose snippets")
    p.add_argument("--batch-size", type=int_range(1), default=8, help="images per forward pass")
    p.add_argument("--device", type=text("a torch device"), default="auto", help="auto, cpu or cuda")


def _sources(data, split, root, png: bool = False):
    """-> (kind, list of (scene name, frame stem, image path), scenes or None).

    A split list's entry names its image's scene (the entry's folder) in frames.txt and, with
    `png`, the PNG written under OUT/png: such an entry must then be a relative path with no
    ``..`` (workbench.output_paths.check_entry), or a WorkbenchError names the list's line."""
    from pathlib import Path

    from workbench.data.folders import IMAGE_SUFFIXES, list_scenes, read_text_file, scene_folder_names
    from workbench.errors import WorkbenchError
    from workbench.output_paths import check_entry

    data = Path(data)
    if data.is_file():
        base = Path(root) if root else data.parent
        items = []
        for lineno, line in enumerate(read_text_file(data, "split list").splitlines(), 1):
            rel = line.strip().split()[0] if line.strip() else ""
            if not rel:
                continue
            if png:  # OUT/png/<entry's folder>/<stem>.png must stay inside OUT/png
                check_entry(rel, f"{data}:{lineno}", root="OUT/png, where --png writes its PNG")
            path = base / rel
            if not path.is_file():
                alt = [path.with_suffix(s) for s in IMAGE_SUFFIXES if path.with_suffix(s).is_file()]
                if not alt:
                    raise WorkbenchError(f"{data}:{lineno}: {path} missing")
                path = alt[0]
            items.append((str(Path(rel).parent), path.stem, path))
        if not items:
            raise WorkbenchError(f"{data}: lists no images")
        return "list", items, None
    if not data.is_dir():
        raise WorkbenchError(f"{data}: no such file or folder")
    if scene_folder_names(data):
        scenes = list_scenes(data, None if split == "all" else split)
        items = [(sc.name, sc.frame_stem(i), sc.image_paths[i]) for sc in scenes for i in range(len(sc))]
        if not items:
            raise WorkbenchError(f"{data}: the scenes hold no images")
        return "folders", items, scenes
    images = sorted(p for p in data.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise WorkbenchError(f"{data}: neither scene folders (with cam.txt) nor images")
    return "images", [(data.resolve().name, p.stem, p) for p in images], None


def _npy_bytes(arr) -> bytes:
    import io

    import numpy as np

    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def write_snippet_poses(model, scene, out_dir, stride: int) -> int:
    """SfMLearner snippet files of one scene; returns how many were written."""
    import numpy as np

    from workbench.atomic import atomic_write_text
    from workbench.data.snippets import snippet_targets, source_offsets
    from workbench.evaluation.predictions import format_snippet
    from workbench.inference import snippet_poses_from_first

    L = model.num_views
    offsets = source_offsets(L, stride)
    times = None
    tfile = scene.path / "times.txt"
    if tfile.is_file():
        times = np.loadtxt(tfile, ndmin=1)
        if len(times) != len(scene):
            times = None
    n = 0
    for t in snippet_targets(len(scene), L, stride):
        frames = sorted([t] + [t + o for o in offsets])
        imgs = [scene.read_image(i) for i in frames]
        T_first = snippet_poses_from_first(model.predict_poses(imgs))  # (L, 4, 4)
        stamps = [float(times[i]) if times is not None else float(i) for i in frames]
        atomic_write_text(out_dir / f"{frames[0]:06d}.txt", format_snippet(stamps, T_first))
        n += 1
    return n


MARKER = ".sfmwb-predictions.json"


def check_out_folder(out) -> None:
    """Refuse an --out that holds files `sfmwb predict` did not write (WorkbenchError naming them)."""
    from workbench.errors import WorkbenchError

    if out.exists() and not out.is_dir():
        raise WorkbenchError(f"{out}: is a file; --out names the folder for depth.npy and frames.txt")
    if not out.is_dir() or (out / MARKER).is_file():
        return
    entries = sorted(p.name for p in out.iterdir())
    if entries:
        shown = ", ".join(entries[:5]) + (f" and {len(entries) - 5} more" if len(entries) > 5 else "")
        raise WorkbenchError(
            f"{out}: holds files sfmwb predict did not write ({shown}); choose another --out, or "
            "empty it; nothing was written"
        )


def _written_by_predict(rel) -> bool:
    """Whether a path of an earlier OUT (relative to it) is one sfmwb predict writes: depth.npy,
    frames.txt and the marker at the top, the PNGs under png/, the snippet files under poses/."""
    import re

    from workbench.atomic import is_own_temporary

    top = rel.parts[0]
    if is_own_temporary(rel.name):  # an atomic write's temporary: never the user's
        return True
    if len(rel.parts) == 1:
        return top in ("depth.npy", "frames.txt", MARKER)
    if top == "png":
        return rel.suffix == ".png"
    return top == "poses" and re.fullmatch(r"\d+\.txt", rel.name) is not None


def keep_users_files(old, new) -> list[str]:
    """Carry the files a user added to an earlier OUT (`old`: an eval report, notes; everything
    :func:`_written_by_predict` does not claim) into the new one (`new`, not yet in place), at
    the same relative paths: hard links (a copy where the file system has none), symbolic links
    as links, empty folders as folders. `old` is untouched, so a failure before the swap loses
    nothing; after it the user's files are in the new OUT. A user's file where this run writes
    one of its own is refused (WorkbenchError naming it). -> the carried paths, relative."""
    import os
    import shutil
    from pathlib import Path

    from workbench.errors import WorkbenchError

    old, new = Path(old), Path(new)
    if not old.is_dir() or old.is_symlink():
        return []
    kept: list[str] = []
    for dirpath, dirnames, filenames in os.walk(old):
        here = Path(dirpath)
        rel_dir = here.relative_to(old)
        links = [d for d in dirnames if (here / d).is_symlink()]
        dirnames[:] = sorted(d for d in dirnames if d not in links)
        if rel_dir.parts and rel_dir.parts[0] not in ("png", "poses"):
            (new / rel_dir).mkdir(parents=True, exist_ok=True)  # a folder of the user's, even empty
        for name in sorted(filenames + links):
            rel = rel_dir / name
            if _written_by_predict(rel):
                continue
            src, dst = here / name, new / rel
            if dst.exists() or dst.is_symlink():
                raise WorkbenchError(
                    f"{src}: a file of yours where sfmwb predict writes its {rel}; move it out of "
                    f"{old} first; nothing was changed"
                )
            try:
                dst.parent.mkdir(parents=True, exist_ok=True)
                if src.is_symlink():
                    os.symlink(os.readlink(src), dst)
                else:
                    try:
                        os.link(src, dst, follow_symlinks=False)
                    except OSError:
                        shutil.copy2(src, dst)
            except OSError as e:
                raise WorkbenchError(
                    f"{src}: cannot keep this file of yours in the new {old} ({e.strerror or e}); "
                    "nothing was changed"
                ) from None
            kept.append(str(rel))
    return kept


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from workbench.atomic import atomic_directory, atomic_write_bytes, atomic_write_json, atomic_write_text
    from workbench.data.folders import read_image
    from workbench.errors import WorkbenchError
    from workbench.inference import center_crop_to_aspect, load_model

    if args.batch_size < 1 or args.stride < 1:
        raise WorkbenchError("--batch-size and --stride must be at least 1")
    out = Path(args.out)
    check_out_folder(out)
    model = load_model(args.checkpoint, device=args.device)
    kind, items, scenes = _sources(args.data, args.split, args.root, png=args.png)
    if args.poses and kind != "folders":
        raise WorkbenchError(
            f"{args.data}: --poses needs a sequence-folder dataset (frames in order, one folder a scene)"
        )
    H, W = model.height, model.width
    depth = np.zeros((len(items), H, W), np.float32)
    from tqdm import tqdm

    bs = args.batch_size
    for i in tqdm(range(0, len(items), bs), desc="depth", unit="batch", disable=len(items) <= bs):
        imgs = [read_image(p) for _, _, p in items[i : i + bs]]
        if kind == "images":
            imgs = [center_crop_to_aspect(im, H, W) for im in imgs]
        depth[i : i + len(imgs)] = model.predict_depth(imgs, batch_size=bs)
    n_poses = 0
    with atomic_directory(out, overwrite=True) as tmp:
        atomic_write_bytes(tmp / "depth.npy", _npy_bytes(depth))
        atomic_write_text(tmp / "frames.txt", "".join(f"{s} {f}\n" for s, f, _ in items))
        if args.png:
            from workbench.output_paths import resolve_under
            from workbench.recording.colormaps import colorize, encode_png

            for (scene, stem, _), d in zip(items, depth, strict=False):
                png = resolve_under(tmp / "png", f"{scene}/{stem}.png", f"--png {scene} {stem}")
                atomic_write_bytes(png, encode_png(colorize(1.0 / d, cmap="magma")))
        if args.poses:
            for sc in scenes:
                n_poses += write_snippet_poses(model, sc, tmp / "poses" / sc.name, args.stride)
        marker = {
            "format": "sfmwb-predictions",
            "checkpoint": str(Path(args.checkpoint).resolve()),
            "data": str(Path(args.data).resolve()),
            "split": args.split,
            "images": len(items),
            "snippet_pose_files": n_poses if args.poses else None,
            "stride": args.stride,
        }
        atomic_write_json(tmp / MARKER, marker)
        kept = keep_users_files(out, tmp)  # the user's own files in an earlier OUT stay
    shown = ", ".join(kept[:3]) + (f" and {len(kept) - 3} more" if len(kept) > 3 else "")
    print(
        f"wrote {out / 'depth.npy'} ({len(items)} x {H} x {W} depth)"
        + (f", {n_poses} snippet pose files" if args.poses else "")
        + (", PNGs" if args.png else "")
        + (f"; kept your {shown} in {out}" if kept else "")
    )
    return 0
