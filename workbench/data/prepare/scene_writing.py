"""One scene of a preparation, written whole or not at all: the frames resized to the output
size, cam.txt (K scaled to match), poses.txt, depth/, source_frames.txt and originals.json, in a
temporary folder renamed when complete (:func:`workbench.atomic.atomic_directory`).

A scene that already exists is kept (a rerun resumes) unless ``overwrite`` (--force) is set,
and a kept one must match what this preparation would write (:func:`check_kept_scene`). The
scene name is one plain folder name inside ``out``, and --force replaces only a scene sfmwb
wrote (:func:`scene_target`)."""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from workbench.data.folders import IMAGE_SUFFIXES, SceneWriter
from workbench.data.originals import ORIGINALS_FILE, originals_payload
from workbench.data.prepare.common import PrepareConfig, PrepareReport
from workbench.data.resize import resize_depth_nearest, resize_image, scaled_K
from workbench.errors import WorkbenchError

__all__ = ["check_kept_scene", "kept_existing", "scene_target", "write_prepared_scene"]


def check_kept_scene(final: Path, K_src: np.ndarray, src_size: tuple[int, int], cfg: PrepareConfig) -> None:
    """A scene kept from an earlier prepare (no --force) must be what this one would write: frames
    of the output size and the cam.txt of K_src (K at the original size `src_size`, (H, W))
    scaled to it. Otherwise the dataset would mix resolutions or intrinsics without a word.
    Every preparer calls it when it keeps a scene (``if kept_existing(...): check_kept_scene(out
    / name, K_src, src_size, cfg)``, and write_prepared_scene); a folder that is not a whole scene,
    without frames or cam.txt, is left to the split files."""
    from workbench.data.folders import IMAGE_SUFFIXES, load_scene

    if not final.is_dir():
        return
    images = sorted(p for p in final.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images or not (final / "cam.txt").is_file():
        return  # not a scene this module wrote whole: the split files decide what is used
    scene = load_scene(final)
    h, w = scene.read_image(0).shape[:2]
    if (h, w) != (cfg.height, cfg.width):
        raise WorkbenchError(
            f"{final}: kept from an earlier prepare at {w}x{h}, but --width/--height ask for "
            f"{cfg.width}x{cfg.height}; pass --force to rewrite it, or use another --out"
        )
    K = scaled_K(K_src, tuple(src_size), (cfg.height, cfg.width))
    if not np.allclose(scene.K, K, rtol=1e-6, atol=1e-6):
        raise WorkbenchError(
            f"{final / 'cam.txt'}: kept from an earlier prepare with other intrinsics (fx "
            f"{scene.K[0, 0]:.3f}, cx {scene.K[0, 2]:.3f} against fx {K[0, 0]:.3f}, cx {K[0, 2]:.3f} "
            "now); pass --force to rewrite it, or use another --out"
        )


def write_prepared_scene(
    out: Path,
    name: str,
    K_src: np.ndarray,
    frames: Sequence,
    load: Callable,
    cfg: PrepareConfig,
    report: PrepareReport,
    names: Sequence[str] | None = None,
    sources: Sequence[str] | None = None,
    originals: Sequence[Path] | None = None,
    frame_path: Callable | None = None,
) -> bool:
    """Write one scene atomically. `load(frame)` -> (rgb, pose or None, depth or None) at the
    original size (a depth may come already at the output size, e.g. a projected velodyne
    scan: it is written as it is); K_src is K at that size. With `names`, frames are written under those stems
    (and without poses/depth). With `sources`, source_frames.txt names each written frame's
    original frame (one a line: which frames a stride or the static-frame thinning kept). With
    `originals` (one image file a frame, the files `load` reads), originals.json records them and
    K_src, so `sfmwb essential` can compute E at the original size (workbench.data.originals).
    `frame_path(frame)`: the file a frame is read from, for messages (default: the frame itself).
    Returns False when the scene existed and was kept."""
    from workbench.atomic import atomic_directory, remove_stale_temporaries

    name_of = frame_path or (lambda frame: frame)

    final = scene_target(out, name, cfg)  # a plain name; --force replaces only sfmwb's scenes
    remove_stale_temporaries(out, {name})  # the half-written copy of a killed prepare
    if final.exists() and not cfg.overwrite:
        check_kept_scene(final, K_src, load(frames[0])[0].shape[:2], cfg)
        report.skipped_existing.append(name)
        return False
    H, W = cfg.height, cfg.width
    with atomic_directory(final, overwrite=True) as tmp:
        writer = None
        for k, frame in enumerate(frames):
            rgb, pose, depth = load(frame)
            if writer is None:
                K = scaled_K(K_src, rgb.shape[:2], (H, W))
                writer = SceneWriter(tmp, K, image_ext=cfg.image_ext)
                src_size = rgb.shape[:2]
            elif rgb.shape[:2] != src_size:
                raise WorkbenchError(
                    f"{name_of(frame)}: image size {rgb.shape[1]}x{rgb.shape[0]} differs from the "
                    f"scene's first frame {name_of(frames[0])} ({src_size[1]}x{src_size[0]}); a "
                    "scene's frames share one size and K"
                )
            small = resize_image(rgb, H, W)
            if names is not None:
                import cv2

                path = tmp / f"{names[k]}.{cfg.image_ext}"
                if not cv2.imwrite(str(path), cv2.cvtColor(small, cv2.COLOR_RGB2BGR)):
                    raise WorkbenchError(f"{path}: cannot write")
                continue
            d = None if depth is None else resize_depth_nearest(depth, H, W)
            writer.add_frame(small, pose=pose, depth=d)
        if writer is None:
            raise WorkbenchError(f"{final}: no frames to write")
        if sources is not None and names is None:
            (tmp / "source_frames.txt").write_text("".join(f"{n}\n" for n in sources))
        if originals is not None and names is None:
            (tmp / ORIGINALS_FILE).write_text(originals_payload(K_src, src_size, originals))
        writer.close()
    report.scenes.append(name)
    report.frames += len(frames)
    return True


def kept_existing(out: Path, name: str, cfg: PrepareConfig, report: PrepareReport) -> bool:
    """True (and recorded) when scene `name` exists and is kept: nothing to measure or write.
    The name is checked first (:func:`scene_target`), and a folder ``--force`` would replace
    must be a scene sfmwb wrote."""
    final = scene_target(out, name, cfg)
    if final.exists() and not cfg.overwrite:
        report.skipped_existing.append(name)
        return True
    return False


# What a scene folder holds when sfmwb wrote it: prepare's frames and files (SceneWriter,
# write_prepared_scene; synth's times.txt), the ground-truth subfolders with their per-frame files, and
# the caches `sfmwb essential` / `sfmwb flow` add later.
_SCENE_FILE = re.compile(
    r"\d+\.(?:png|jpg)|cam\.txt|poses\.txt|source_frames\.txt|times\.txt|"
    + re.escape(ORIGINALS_FILE)
    + r"|(?:essential|flow_dis)_L\d+_s\d+\.npz"
)
_SCENE_SUBFOLDER_FILE = {
    "depth": re.compile(r"\d+\.npy"),
    "motion": re.compile(r"\d+\.png"),
    "flow": re.compile(r"\d+_(?:next|prev)\.npy"),
    "epipolar": re.compile(r"\d+_(?:next|prev)\.npz"),
}


def _not_written_by_sfmwb(folder: Path) -> list[str]:
    """The entries of a scene folder that no sfmwb command writes there (a user's notes, a folder
    of theirs, a symbolic link), as relative names; [] for a folder of sfmwb's files only."""
    from workbench.atomic import is_own_temporary

    foreign = []
    for p in sorted(folder.iterdir()):
        pattern = _SCENE_SUBFOLDER_FILE.get(p.name)
        if p.is_symlink():
            foreign.append(p.name)
        elif p.is_dir() and pattern is not None:
            foreign += [
                f"{p.name}/{q.name}"
                for q in sorted(p.iterdir())
                if q.is_symlink()
                or not q.is_file()
                or not (pattern.fullmatch(q.name) or is_own_temporary(q.name))
            ]
        elif p.is_dir() or not (_SCENE_FILE.fullmatch(p.name) or is_own_temporary(p.name)):
            foreign.append(p.name + ("/" if p.is_dir() else ""))
    return foreign


def scene_target(out: Path, name: str, cfg: PrepareConfig, what: str = "scene name") -> Path:
    """``out / name``, the folder a scene `name` is written to, after two checks: the name is one
    plain folder name inside `out` (no ``/``, ``..``, absolute path or symbolic link out of it:
    workbench.output_paths.resolve_under); and, when cfg.overwrite (--force) would replace an
    existing folder, that folder is a scene sfmwb wrote: a real folder with cam.txt and frames,
    holding only what sfmwb writes in a scene (:func:`_not_written_by_sfmwb`). Anything else is
    refused, naming the folder, and left as it is."""
    from workbench.output_paths import resolve_under

    final = resolve_under(out, name, what, plain=True)
    if not cfg.overwrite or not (final.exists() or final.is_symlink()):
        return final
    keep = "--force replaces only scenes sfmwb wrote, so it was left as it is: choose another name or --out"
    if final.is_symlink() or not final.is_dir():
        kind = "a symbolic link" if final.is_symlink() else "a file"
        raise WorkbenchError(f"{final}: is {kind}, not a scene folder; {keep}")
    frames = [p for p in final.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if not (final / "cam.txt").is_file() or not frames:
        raise WorkbenchError(f"{final}: not a scene folder (no cam.txt and frames); {keep}")
    foreign = _not_written_by_sfmwb(final)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise WorkbenchError(
            f"{final}: holds files sfmwb does not write in a scene ({shown}); {keep}, or move them out"
        )
    return final
