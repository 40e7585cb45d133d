"""What the cache commands (`sfmwb essential`, `sfmwb flow`) share: DATA and the snippet options,
the scene scan with its frame-size check, the progress bar, and the dataset's writer lock. A
module whose name starts with ``_`` is not a subcommand (workbench.cli skips it)."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from workbench.cli_types import existing_dir, int_range

__all__ = [
    "add_snippet_arguments",
    "check_frame_sizes",
    "checked_scenes",
    "find_scenes",
    "pair_progress",
    "run_on_dataset",
]


def add_snippet_arguments(p: argparse.ArgumentParser) -> None:
    """DATA, --length and --stride: the dataset and the snippets whose pairs a cache command
    (essential, flow) computes."""
    p.add_argument(
        "data", metavar="DATA", type=existing_dir, help="sequence-folder dataset root (or one scene folder)"
    )
    p.add_argument("--length", type=int_range(3), default=3, help="snippet length (odd, default 3)")
    p.add_argument("--stride", type=int_range(1), default=1, help="frame stride inside a snippet (default 1)")


def find_scenes(root):
    """The scene folders of a dataset root: those listed in train.txt / val.txt if present, else
    every sub-folder with a cam.txt or image frames; a folder with a cam.txt is itself one scene.
    Every scene is a folder inside `root` (workbench.output_paths.resolve_under), never a link
    out of it."""
    from pathlib import Path

    from workbench.data.folders import IMAGE_SUFFIXES, load_scene, read_split
    from workbench.errors import WorkbenchError

    root = Path(root)
    if not root.is_dir():
        raise WorkbenchError(f"{root}: dataset folder missing")
    if (root / "cam.txt").is_file():
        return [load_scene(root)]
    names: list[str] = []
    for split in ("train", "val"):
        if (root / f"{split}.txt").is_file():
            names += [n for n in read_split(root, split) if n not in names]
    if not names and any((d / "cam.txt").is_file() for d in root.iterdir() if d.is_dir()):
        raise WorkbenchError(
            f"{root}: no train.txt or val.txt: an incomplete dataset (synth and prepare write the "
            "split files last, so an interrupted run leaves none); give one scene folder to "
            "process only that scene"
        )
    if not names:
        names = sorted(
            d.name
            for d in root.iterdir()
            if d.is_dir()
            and not d.name.startswith(".")
            and ((d / "cam.txt").is_file() or any(f.suffix.lower() in IMAGE_SUFFIXES for f in d.iterdir()))
        )
    if not names:
        raise WorkbenchError(
            f"{root}: no scenes (no train.txt / val.txt, no folder with a cam.txt or images)"
        )
    # the caches go beside each scene's frames: a scene folder that is a symbolic link out of the
    # root would put them there (split-list entries are checked by read_split already)
    from workbench.output_paths import resolve_under

    return [load_scene(resolve_under(root, n, f"{root}: scene {n}", plain=True)) for n in names]


def check_frame_sizes(scene) -> None:
    """WorkbenchError naming the first frame whose size differs from the scene's first frame:
    the scene's one K (cam.txt) would be wrong for it. Unreadable frames are left to the
    five-point step (their pairs get status 3)."""
    from PIL import Image

    from workbench.errors import WorkbenchError

    first = None
    for p in scene.image_paths:
        try:
            with Image.open(p) as im:
                size = im.size
        except Exception:
            continue
        if first is None:
            first = (p, size)
        elif size != first[1]:
            raise WorkbenchError(
                f"{p}: image size {size[0]}x{size[1]} differs from {first[0].name} "
                f"({first[1][0]}x{first[1][1]}); the scene's one K ({scene.path / 'cam.txt'}) "
                "cannot hold for both (resize it, or remove it from the scene)"
            )


def checked_scenes(root) -> list:
    """:func:`find_scenes` of `root`, each checked by :func:`check_frame_sizes`, before any work."""
    scenes = find_scenes(root)
    for scene in scenes:
        check_frame_sizes(scene)
    return scenes


def pair_progress(total: int, desc: str, disabled: bool):
    """The progress bar on stderr of a cache command, counting `total` pairs (none for 0)."""
    import sys

    from tqdm import tqdm

    return tqdm(
        total=total,
        unit="pair",
        desc=desc,
        disable=disabled or total == 0,
        file=sys.stderr,
        dynamic_ncols=True,
    )


def run_on_dataset(args, command: str, body: Callable[[argparse.Namespace], int]) -> int:
    """`body(args)` of `sfmwb COMMAND DATA` after the snippet options' check, holding DATA's lock
    of that command (DATA/.sfmwb-COMMAND.lock): one writer of the dataset's COMMAND caches at a
    time, a second would interleave them. A DATA that is not a folder gets no lock: the body's own
    one-line error names it."""
    from pathlib import Path

    from workbench.data.snippets import check_snippet_options
    from workbench.locks import output_lock

    def checked() -> int:
        check_snippet_options(args.length, args.stride)
        return body(args)

    if not Path(args.data).is_dir():
        return checked()
    with output_lock(args.data, f"sfmwb {command}", lock_name=f".sfmwb-{command}.lock"):
        return checked()
