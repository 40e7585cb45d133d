"""`sfmwb prepare ...`: KITTI raw, KITTI odometry, TUM RGB-D and a user's own frames into
sequence folders (workbench.data.folders) at one size, with K scaled to match.

Every scene is written into a temporary folder and renamed when complete
(:func:`workbench.atomic.atomic_directory`), so a killed run leaves whole scenes or none; a scene
that already exists is kept (a rerun resumes) unless ``overwrite`` is set, and then only a scene
sfmwb wrote is replaced (:func:`_scene_target`: a scene name is one folder name inside ``out``).
train.txt / val.txt are recomputed while they are prepare's own; lists of the user's are only
added to (:func:`_write_splits`).

- KITTI raw (the Eigen training split): drives of ``test_scenes_eigen.txt`` are excluded; the
  frames of ``static_frames.txt`` are removed first and each drive is cut into runs of
  consecutive remaining frames, so no snippet spans a removed frame; runs shorter than
  ``min_run`` are dropped. Cameras 02 and 03 become separate sequences; K from ``P_rect_0k``.
  Scenes are named ``<drive>_<cam>`` (``_<k>`` appended when a drive has several runs).
  Where a frame has a velodyne scan (``velodyne_points/data/%010d.bin``) its sparse depth goes
  to ``depth/%06d.npy`` (float32 metres, 0 = no reading), projected straight at the PREPARED
  size with ``P_rect_0k`` scaled like K (never a resized full-size map: nearest resizing of a
  sparse map drops or moves points). The depth of a point is as the Eigen protocol defines it,
  its velodyne forward distance x (``depth_kind="velodyne_x"``, the default of ``sfmwb eval
  depth --gt-depth``), or the camera z (``"camera_z"``); pixel = round(u) (pixel centres at
  integers, the prepared images' convention; the devkit's extra -1 would shift the points by
  1/scale full-size pixels). A drive with scans for some frames only (e.g. every third) gives
  depth for those frames only (workbench.data.folders.SceneData.depth_frames). A drive with
  OXTS files (``oxts/data/%010d.txt``) gets ``poses.txt``: each kept frame's OXTS pose through
  calib_imu_to_velo.txt, calib_velo_to_cam.txt, R_rect_00 and the camera's rectified baseline
  (workbench.data.oxts), relative to the scene's first frame. ``keep_test_drives`` prepares the
  test drives as well, on purpose (test-time training: an Eigen score on them is not held out).
- KITTI raw, the Eigen *test* images (``split="test"``): one scene per (drive, camera) holding
  just the listed frames, named by their KITTI frame number (``0000000069.png``), so that
  predictions on them (``frames.txt``) map back to the velodyne ground truth.
- KITTI odometry: one scene per sequence (per run of consecutive frames in a trimmed copy), poses
  of camera ``cam`` (camera 0's poses moved by the rectified baseline of P_cam).
- TUM: frames with an associated ground-truth pose (and depth, when depth.txt exists), every
  ``stride``-th; ``depth/`` (nearest-neighbour resized, metres) and ``poses.txt`` kept.
- 7-Scenes: one sequence folder (workbench.data.sevenscenes), every ``stride``-th frame;
  ``poses.txt`` and ``depth/`` (metres, nearest-neighbour resized; only for the kept frames that
  have a depth PNG: the samples have one every fourth frame) kept; K from
  ``camera-intrinsics.txt``. Its depth is not registered to the colour images.
- Own frames: a folder of images (sorted by name) or a video file, K given at the original size.

Static and slow frames (KITTI raw's training split, KITTI odometry, 7-Scenes, own frames): with
a ``motion`` config (:class:`workbench.data.static_frames.MotionConfig`, ``--min-parallax``)
each run of frames is thinned by the camera's motion measured from the images (after the stride
and, for KITTI raw, after static_frames.txt): a frame is kept once the rotation-compensated flow
since the last kept frame reaches the threshold, so a slow stretch keeps frames a real baseline
apart and a standing one shrinks to one frame, without splitting the run. Each scene's note says
how many frames were dropped; a run left shorter than ``min_run`` is not written.
"""

from __future__ import annotations

import dataclasses
import logging
import re
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from workbench.data import kitti, oxts, sevenscenes, tum
from workbench.data.folders import (
    IMAGE_SUFFIXES,
    SceneWriter,
    check_image_file,
    check_intrinsics,
    read_image,
    read_matrix,
    read_split,
    write_split,
)
from workbench.data.kitti import splits_dir
from workbench.data.originals import ORIGINALS_FILE, originals_payload
from workbench.data.resize import resize_depth_nearest, resize_rgb, scaled_K
from workbench.data.static_frames import MotionConfig, thin_by_parallax
from workbench.errors import WorkbenchError

__all__ = [
    "PrepareConfig",
    "PrepareReport",
    "consecutive_runs",
    "prepare_kitti_raw",
    "prepare_kitti_raw_test",
    "prepare_kitti_odometry",
    "prepare_tum",
    "prepare_sevenscenes",
    "prepare_video",
    "scaled_projection",
    "intrinsics_from_values",
]

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class PrepareConfig:
    """Output size and format of prepared scenes."""

    height: int = 128
    """output image height (divisible by 8)."""
    width: int = 416
    """output image width (divisible by 8)."""
    image_ext: str = "png"
    """'png' (lossless) or 'jpg'."""
    min_run: int = 3
    """shortest run of consecutive frames kept as a scene (a 3-frame snippet needs 3)."""
    overwrite: bool = False
    """replace existing scenes instead of keeping them."""
    val_fraction: float = 0.1
    """share of scenes listed in val.txt (at least one when there are two scenes or more)."""

    def __post_init__(self):
        from workbench.data.sizes import check_image_size

        check_image_size(self.height, self.width, "prepare --height/--width")
        if self.image_ext not in ("png", "jpg"):
            raise WorkbenchError(f"prepare --ext: must be png or jpg, got {self.image_ext!r}")


@dataclasses.dataclass
class PrepareReport:
    """What a preparation wrote."""

    out: Path
    scenes: list[str] = dataclasses.field(default_factory=list)
    frames: int = 0
    skipped_existing: list[str] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)

    def summary(self) -> str:
        s = f"{self.out}: {len(self.scenes)} scenes, {self.frames} frames written"
        if self.skipped_existing:
            s += f", {len(self.skipped_existing)} existing scenes kept"
        return s


def consecutive_runs(ids: Iterable[int], step: int = 1) -> list[list[int]]:
    """Sorted ids -> runs where each id is the previous + step, e.g. [1,2,3,5,6] -> [[1,2,3],[5,6]]."""
    runs: list[list[int]] = []
    for i in sorted(ids):
        if runs and i == runs[-1][-1] + step:
            runs[-1].append(i)
        else:
            runs.append([i])
    return runs


def intrinsics_from_values(
    size: tuple[int, int],
    fx: float | None,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    intrinsics_file: Path | None = None,
) -> np.ndarray:
    """K (3, 3) at the original image size (H, W) from --fx [--fy --cx --cy] or an intrinsics file
    (3x3, like cam.txt). fy defaults to fx, the principal point to the image centre."""
    if intrinsics_file is not None:
        if fx is not None:
            raise WorkbenchError("give either --intrinsics FILE or --fx/--fy/--cx/--cy, not both")
        return read_matrix(Path(intrinsics_file), (3, 3))
    if fx is None:
        raise WorkbenchError(
            "the camera's intrinsics are needed: --fx F [--fy --cx --cy] or --intrinsics FILE"
        )
    H, W = size
    fy = fx if fy is None else fy
    cx = (W - 1) / 2 if cx is None else cx
    cy = (H - 1) / 2 if cy is None else cy
    if fx <= 0 or fy <= 0:
        raise WorkbenchError(f"focal lengths must be positive, got fx={fx}, fy={fy}")
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)


# --------------------------------------------------------------------------------------------
# Scene writing
# --------------------------------------------------------------------------------------------


def _check_kept_scene(final: Path, K_src: np.ndarray, src_size: tuple[int, int], cfg: PrepareConfig) -> None:
    """A scene kept from an earlier prepare (no --force) must be what this one would write: frames
    of the output size and the cam.txt of K_src (K at the original size `src_size`, (H, W))
    scaled to it. Otherwise the dataset would mix resolutions or intrinsics without a word.
    Every preparer calls it when it keeps a scene (``if _kept_existing(...): _check_kept_scene(out
    / name, K_src, src_size, cfg)``, and _write_scene); a folder that is not a whole scene,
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


def _write_scene(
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

    final = _scene_target(out, name, cfg)  # a plain name; --force replaces only sfmwb's scenes
    remove_stale_temporaries(out, {name})  # the half-written copy of a killed prepare
    if final.exists() and not cfg.overwrite:
        _check_kept_scene(final, K_src, load(frames[0])[0].shape[:2], cfg)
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
            small = resize_rgb(rgb, H, W)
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


def _write_splits(
    out: Path,
    scenes: Sequence[str],
    cfg: PrepareConfig,
    val: Sequence[str] | None = None,
    report: PrepareReport | None = None,
    every_scene_in_val: bool = False,
) -> None:
    """train.txt / val.txt of the dataset `out` holding `scenes` (every scene folder there).

    Lists prepare wrote itself (the record :data:`SPLITS_RECORD` holds exactly them) are
    recomputed: `val` the scenes of val.txt (None: every k-th scene, cfg.val_fraction of them;
    `every_scene_in_val`: all of them, as for one own video), train.txt the others. Lists of the
    user's (made or edited by hand, or older than the record) are never rewritten: the scenes
    this call wrote that they do not name yet are appended (to val.txt those of `val`, to
    train.txt the others), every line already there kept as it is (:func:`_add_to_users_splits`).
    """
    scenes = sorted(set(scenes))
    if not scenes:
        # the report's last note says why the last candidate scene was not written
        why = f"; {report.notes[-1]}" if report is not None and report.notes else ""
        raise WorkbenchError(f"{out}: nothing was prepared (no usable scenes){why}")
    users = _users_splits(out)
    if users is not None:
        _add_to_users_splits(out, users, scenes, val, report)
        return
    if every_scene_in_val:
        val = scenes
    elif val is None:
        n_val = int(round(cfg.val_fraction * len(scenes)))
        if len(scenes) >= 2:
            n_val = max(1, n_val)
        # Deterministic and spread over the list: every k-th scene.
        step = len(scenes) / n_val if n_val else 0
        val = [scenes[int(i * step)] for i in range(n_val)]
    train = [s for s in scenes if s not in set(val)] or list(scenes)
    _write_split_lists(out, train, list(val) or train[:1])


def _add_to_users_splits(
    out: Path,
    users: dict[str, list[str]],
    scenes: Sequence[str],
    val: Sequence[str] | None,
    report: PrepareReport | None,
) -> None:
    """Append the scenes this call wrote (report.scenes; all of `scenes` without a report) that
    the user's lists `users` ({split: names}, the files there) do not name: to val.txt those in
    `val`, to train.txt the others. A scene the user left out of both stays out unless this call
    wrote it anew; an entry naming no scene folder is kept (the user's to fix) and named in the
    note. Nothing is written when nothing is new, and the record is not touched: the lists stay
    the user's."""
    listed = {name for names in users.values() for name in names}
    written_now = set(report.scenes) if report is not None else set(scenes)
    new = [s for s in scenes if s not in listed and s in written_now]
    to_val = [s for s in new if val is not None and s in set(val)]
    to_train = [s for s in new if s not in set(to_val)]
    for split, names in (("train", to_train), ("val", to_val)):
        if names:
            write_split(out, split, names, append=True)
    if report is None:
        return
    not_there = sorted(listed - set(scenes))
    n_val = len(users.get("val", [])) + len(to_val)
    report.notes.append(
        f"{out}: kept your train.txt / val.txt ({n_val} val scenes)"
        + (f"; new scenes added to train.txt: {', '.join(to_train)}" if to_train else "")
        + (f"; new scenes added to val.txt: {', '.join(to_val)}" if to_val else "")
        + (
            f"; they name scene folders that are not there (kept): {', '.join(not_there)}"
            if not_there
            else ""
        )
        + ("; val.txt names no scene (sfmwb train needs one)" if not n_val else "")
    )


SPLITS_RECORD = ".sfmwb-splits.json"


def _write_split_lists(out: Path, train: Sequence[str], val: Sequence[str]) -> None:
    """train.txt and val.txt as prepare's own, and the record of them (:data:`SPLITS_RECORD`), so
    that a later call can tell its own lists (recomputed) from the user's (only added to). The
    record is written last: a kill between leaves lists that no longer match it, taken as the
    user's (kept), never the other way round."""
    from workbench.atomic import atomic_write_json

    write_split(out, "train", list(train))
    write_split(out, "val", list(val))
    atomic_write_json(out / SPLITS_RECORD, {"train": list(train), "val": list(val)})


def _users_splits(out: Path) -> dict[str, list[str]] | None:
    """{split: names} of the train.txt / val.txt in `out` when they are the user's, None when
    there are none or they are exactly what prepare last wrote (both files there, equal to the
    record). The user's: made or edited by hand, one of the two missing, an empty one, or lists
    of a dataset prepared before the record existed (they cannot be told from the user's, so
    they are kept: nothing the user chose is lost). An entry read_split refuses (``..``, a path)
    is a WorkbenchError naming the list and the line."""
    import json

    present = {
        split: read_split(out, split) for split in ("train", "val") if (out / f"{split}.txt").is_file()
    }
    if not present:
        return None
    try:
        written = json.loads((out / SPLITS_RECORD).read_text())
    except (OSError, ValueError):
        written = None
    if set(present) == {"train", "val"} and written == present:
        return None
    return present


def _existing_scenes(out: Path) -> list[str]:
    from workbench.data.folders import scene_folder_names

    return scene_folder_names(out)  # never a dot-named temporary of a killed writer


def _kept_existing(out: Path, name: str, cfg: PrepareConfig, report: PrepareReport) -> bool:
    """True (and recorded) when scene `name` exists and is kept: nothing to measure or write.
    The name is checked first (:func:`_scene_target`), and a folder ``--force`` would replace
    must be a scene sfmwb wrote."""
    final = _scene_target(out, name, cfg)
    if final.exists() and not cfg.overwrite:
        report.skipped_existing.append(name)
        return True
    return False


# What a scene folder holds when sfmwb wrote it: prepare's frames and files (SceneWriter,
# _write_scene; synth's times.txt), the ground-truth subfolders with their per-frame files, and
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


def _scene_target(out: Path, name: str, cfg: PrepareConfig, what: str = "scene name") -> Path:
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


def _thin(
    frames: Sequence,
    load_rgb: Callable,
    K: np.ndarray,
    motion: MotionConfig | None,
    name: str,
    cfg: PrepareConfig,
    report: PrepareReport,
) -> list:
    """The frames of one run left after dropping static / slow ones (workbench.data.static_frames),
    with the scene's note; [] (and a note) when fewer than cfg.min_run remain."""
    frames = list(frames)
    if motion is None:
        return frames
    thinning = thin_by_parallax(frames, load_rgb, K, motion)
    report.notes.append(thinning.note(name))
    kept = [frames[k] for k in thinning.kept]
    if len(kept) < cfg.min_run:
        report.notes.append(
            f"{name}: {len(kept)} frames left, fewer than --min-run {cfg.min_run}: not written"
        )
        return []
    return kept


# --------------------------------------------------------------------------------------------
# KITTI raw
# --------------------------------------------------------------------------------------------


def scaled_projection(P: np.ndarray, src_size: tuple[int, int], dst_size: tuple[int, int]) -> np.ndarray:
    """A rectified projection P (3, 4) of images of src_size (H, W) -> the P (3, 4) of the same
    images resized to dst_size: the pixel map of :func:`scaled_K` applied on the left, so the
    baseline column scales with the focal length."""
    K = np.asarray(P, dtype=np.float64)[:, :3]
    A = scaled_K(K, src_size, dst_size) @ np.linalg.inv(K)  # (3, 3) pixel map src -> dst
    return A @ np.asarray(P, dtype=np.float64)


def _velodyne_path(drive_path: Path, fid: int) -> Path:
    return drive_path / "velodyne_points" / "data" / f"{fid:010d}.bin"


def _raw_runs(drive: kitti.RawDrive, cam: int, static: set, cfg: PrepareConfig) -> list[list[int]]:
    """The runs of consecutive frames of one camera of a drive left after static_frames.txt, each
    at least cfg.min_run long (before any --min-parallax thinning)."""
    ids = [i for i in kitti.raw_frame_ids(drive.path, cam) if (drive.name, i) not in static]
    return [r for r in consecutive_runs(ids) if len(r) >= cfg.min_run]


def _drive_oxts(drive: kitti.RawDrive, cams: Sequence[int], static: set, cfg: PrepareConfig) -> dict:
    """{frame: OXTS packet (30,)} of every frame a scene of the drive may use (workbench.data.oxts,
    every file checked), {} for a drive without oxts/: read before anything is written."""
    frames = sorted(
        {
            f
            for cam in cams
            if (drive.path / f"image_{cam:02d}" / "data").is_dir()
            for run in _raw_runs(drive, cam, static, cfg)
            for f in run
        }
    )
    if not oxts.has_oxts(drive.path) or not frames:
        return {}
    return dict(zip(frames, oxts.read_oxts_drive(drive.path, frames), strict=True))


def prepare_kitti_raw(
    raw: Path,
    out: Path,
    cfg: PrepareConfig = PrepareConfig(),
    cams: Sequence[int] = (2, 3),
    test_scenes: Path | None = None,
    static_frames: Path | None = None,
    progress: Callable | None = None,
    depth_kind: str = "velodyne_x",
    motion: MotionConfig | None = None,
    keep_test_drives: bool = False,
) -> PrepareReport:
    """The Eigen training split of a KITTI raw tree into sequence folders (see the module doc),
    with the velodyne depth of the frames that have a scan (depth_kind: "velodyne_x", the
    published protocol and default, or "camera_z"; workbench.data.kitti.velodyne_depth_map) and,
    for a drive with OXTS files, poses.txt of each camera (workbench.data.oxts, relative to the
    scene's first frame; every OXTS file of the frames used is read and checked before anything
    is written). keep_test_drives: prepare the Eigen test drives too (none excluded; `test_scenes`
    must then be None): their frames are then training data, so an Eigen score on them is
    test-time training, not a held-out result."""
    raw, out = Path(raw), Path(out)
    if depth_kind not in kitti.DEPTH_KINDS:
        raise WorkbenchError(
            f"prepare kitti-raw: depth kind must be one of {kitti.DEPTH_KINDS}, got {depth_kind!r}"
        )
    if keep_test_drives and test_scenes is not None:
        raise WorkbenchError(
            "prepare kitti-raw: --keep-test-drives keeps every drive; give it or --test-scenes, not both"
        )
    eigen_test = kitti.read_test_scenes(test_scenes or splits_dir() / "test_scenes_eigen.txt")
    excluded = set() if keep_test_drives else eigen_test
    static = kitti.read_static_frames(static_frames or splits_dir() / "static_frames.txt")
    report = PrepareReport(out=out)
    drives = kitti.list_raw_drives(raw)
    kept = [d for d in drives if d.short_name not in excluded]
    if keep_test_drives:
        test_here = [d.name for d in drives if d.short_name in eigen_test]
        report.notes.append(
            f"--keep-test-drives: {len(test_here)} Eigen test drive(s) prepared as training data"
            + (f" ({', '.join(test_here)})" if test_here else "")
            + ": an Eigen depth score on them is test-time training, not a held-out result"
        )
    else:
        report.notes.append(f"{len(drives) - len(kept)} of {len(drives)} drives excluded (Eigen test scenes)")
    calib_cache: dict[tuple[str, int], kitti.CamToCam] = {}
    velo_cache: dict[str, np.ndarray] = {}
    imu_cache: dict[str, np.ndarray] = {}
    # every OXTS file (and the calibration the poses need) checked before anything is written
    oxts_of: dict[str, dict[int, np.ndarray]] = {}
    for drive in kept:
        oxts_of[drive.name] = _drive_oxts(drive, cams, static, cfg)
        if oxts_of[drive.name] and drive.date not in imu_cache:
            imu_cache[drive.date] = kitti.read_imu_to_velo(raw / drive.date / "calib_imu_to_velo.txt")
            velo_cache[drive.date] = kitti.read_velo_to_cam(raw / drive.date / "calib_velo_to_cam.txt")
        elif not oxts_of[drive.name] and not oxts.has_oxts(drive.path):
            report.notes.append(f"{drive.path}: no oxts/, so no poses.txt")
    # the cameras share the rig's motion: measure a run once (first camera), thin every camera alike
    thinned: dict[tuple[str, tuple[int, ...]], tuple[str, list[int]]] = {}
    for drive in kept:
        for cam in cams:
            if not (drive.path / f"image_{cam:02d}" / "data").is_dir():
                report.notes.append(f"{drive.path}: no image_{cam:02d}, skipped")
                continue
            key = (drive.date, cam)
            if key not in calib_cache:
                calib_cache[key] = kitti.read_cam_to_cam(raw / drive.date / "calib_cam_to_cam.txt", cam)
            cal = calib_cache[key]

            def image_path(fid, drive=drive, cam=cam):
                return kitti.resolve_raw_image(drive.path, cam, fid)

            runs = _raw_runs(drive, cam, static, cfg)
            for k, run in enumerate(runs):
                name = f"{drive.name}_{cam:02d}" + (f"_{k}" if len(runs) > 1 else "")
                if _kept_existing(out, name, cfg, report):
                    _check_kept_scene(out / name, cal.K, check_image_file(image_path(run[0])), cfg)
                    continue
                key_run = (drive.name, tuple(run))
                if key_run not in thinned:

                    def rgb_of(fid, image_path=image_path):
                        return read_image(image_path(fid))

                    thinned[key_run] = (name, _thin(run, rgb_of, cal.K, motion, name, cfg, report))
                elif motion is not None:
                    report.notes.append(f"{name}: the frames kept in {thinned[key_run][0]} (same rig motion)")
                run = thinned[key_run][1]
                if not run:
                    continue
                with_scan = [f for f in run if _velodyne_path(drive.path, f).is_file()]
                if with_scan and drive.date not in velo_cache:
                    velo_cache[drive.date] = kitti.read_velo_to_cam(
                        raw / drive.date / "calib_velo_to_cam.txt"
                    )
                poses = None
                if oxts_of[drive.name]:
                    # the kept frames' own OXTS (thinning and static frames followed), camera `cam`;
                    # the Mercator scale of the drive's first frame, as the devkit's
                    packets = oxts_of[drive.name]
                    scale = oxts.mercator_scale(packets[min(packets)][oxts.LAT])
                    T_world_imu = oxts.poses_from_oxts(np.stack([packets[f] for f in run]), scale)
                    T = oxts.camera_poses_from_oxts(
                        T_world_imu, imu_cache[drive.date], velo_cache[drive.date], cal.R_rect_00, cal.P_rect
                    )
                    poses = dict(zip(run, T, strict=True))

                def load(fid, drive=drive, cal=cal, image_path=image_path, poses=poses):
                    rgb = read_image(image_path(fid))
                    pose = None if poses is None else poses[fid]
                    scan = _velodyne_path(drive.path, fid)
                    if not scan.is_file():
                        return rgb, pose, None
                    P = scaled_projection(cal.P_rect, rgb.shape[:2], (cfg.height, cfg.width))
                    depth = kitti.velodyne_depth_map(
                        kitti.read_velodyne(scan),
                        velo_cache[drive.date],
                        cal.R_rect_00,
                        P,
                        (cfg.height, cfg.width),
                        pixel_offset=0,
                        depth_kind=depth_kind,
                    )
                    return rgb, pose, depth  # already at the output size: written as it is

                src_names = [f"{f:010d}" for f in run]
                written = _write_scene(
                    out,
                    name,
                    cal.K,
                    run,
                    load,
                    cfg,
                    report,
                    sources=src_names,
                    frame_path=image_path,
                    originals=[image_path(f) for f in run],
                )
                if written and with_scan:
                    report.notes.append(
                        f"{name}: velodyne depth ({depth_kind}) for {len(with_scan)} of {len(run)} frames"
                    )
                if written and poses is not None:
                    report.notes.append(f"{name}: poses.txt from OXTS, relative to frame {run[0]:010d}")
                if progress:
                    progress(name)
    _write_splits(out, _existing_scenes(out), cfg, report=report)
    return report


def prepare_kitti_raw_test(
    raw: Path,
    out: Path,
    cfg: PrepareConfig = PrepareConfig(),
    split_file: Path | None = None,
) -> PrepareReport:
    """The Eigen test images of a KITTI raw tree: one scene per (drive, camera), frames named by
    their KITTI frame number; test.txt lists the scenes."""
    raw, out = Path(raw), Path(out)
    entries = kitti.read_eigen_files(split_file or splits_dir() / "test_files_eigen.txt")
    groups: dict[tuple[str, str, int], list[int]] = {}
    for e in entries:
        groups.setdefault((e.date, e.drive, e.cam), []).append(e.frame)
    report = PrepareReport(out=out)
    for (date, drive, cam), frames in sorted(groups.items()):
        dpath = raw / date / drive
        if not dpath.is_dir():
            report.notes.append(f"{dpath}: not in this download, skipped")
            continue
        K = kitti.read_cam_to_cam(raw / date / "calib_cam_to_cam.txt", cam).K
        frames = sorted(set(frames))

        def load(fid, dpath=dpath, cam=cam):
            return read_image(kitti.resolve_raw_image(dpath, cam, fid)), None, None

        _write_scene(
            out,
            f"{drive}_{cam:02d}",
            K,
            frames,
            load,
            cfg,
            report,
            names=[f"{f:010d}" for f in frames],
            frame_path=lambda fid, dpath=dpath, cam=cam: kitti.resolve_raw_image(dpath, cam, fid),
        )
    scenes = sorted(set(report.scenes) | set(report.skipped_existing))
    if not scenes:
        raise WorkbenchError(f"{raw}: none of the drives of the test split are here")
    write_split(out, "test", scenes)
    return report


# --------------------------------------------------------------------------------------------
# KITTI odometry
# --------------------------------------------------------------------------------------------


def prepare_kitti_odometry(
    root: Path,
    out: Path,
    cfg: PrepareConfig = PrepareConfig(),
    sequences: Sequence[str] | None = None,
    cam: int = 2,
    val_sequences: Sequence[str] | None = None,
    motion: MotionConfig | None = None,
) -> PrepareReport:
    """KITTI odometry sequences (official layout, or one trimmed sequence folder) into scenes
    named by sequence (``NN``, ``NN_<k>`` for each run of consecutive frames of a trimmed copy);
    `motion`: thin static / slow frames (module docstring; off for a pose evaluation on the
    prepared folders that must keep the protocol's consecutive snippets)."""
    root, out = Path(root), Path(out)
    if (root / "sequences").is_dir():
        names = (
            list(sequences)
            if sequences
            else sorted(p.name for p in (root / "sequences").iterdir() if p.is_dir())
        )
        seqs = [kitti.find_odometry_sequence(root, s, cam) for s in names]
    else:
        seqs = [kitti.find_odometry_sequence(root, sequences[0] if sequences else None, cam)]
    report = PrepareReport(out=out)
    val_scenes = []
    for seq in seqs:
        report.notes.append(f"sequence {seq.name}: K from {seq.K_source}")
        poses = None
        if seq.poses is not None:
            # poses are camera 0's; camera `cam` sits at t_cam = K^-1 P[:, 3] in camera 0's frame
            calib = seq.image_dir.parent / "calib.txt"
            T_cam0_camk = np.eye(4)
            if calib.is_file():
                P = kitti.read_odometry_calib(calib).P[cam]
                T_cam0_camk[:3, 3] = -np.linalg.solve(P[:, :3], P[:, 3])
            poses = seq.poses @ T_cam0_camk
        by_frame = dict(zip(seq.frames, seq.image_paths, strict=True))
        runs = [r for r in consecutive_runs(seq.frames) if len(r) >= cfg.min_run]
        for k, run in enumerate(runs):
            name = seq.name + (f"_{k}" if len(runs) > 1 else "")
            if _kept_existing(out, name, cfg, report):
                _check_kept_scene(out / name, seq.K, check_image_file(by_frame[run[0]]), cfg)
                continue
            run = _thin(run, lambda fid, b=by_frame: read_image(b[fid]), seq.K, motion, name, cfg, report)
            if not run:
                continue

            def load(fid, by_frame=by_frame, poses=poses):
                return read_image(by_frame[fid]), (None if poses is None else poses[fid]), None

            _write_scene(
                out,
                name,
                seq.K,
                run,
                load,
                cfg,
                report,
                sources=[f"{f:06d}" for f in run],
                originals=[by_frame[f] for f in run],
                frame_path=by_frame.__getitem__,
            )
            if val_sequences and seq.name in val_sequences:
                val_scenes.append(name)
        if not runs:
            report.notes.append(f"sequence {seq.name}: no run of {cfg.min_run} consecutive frames")
    _write_splits(out, _existing_scenes(out), cfg, val=val_scenes or None, report=report)
    return report


# --------------------------------------------------------------------------------------------
# TUM RGB-D
# --------------------------------------------------------------------------------------------


def prepare_tum(
    root: Path,
    out: Path,
    cfg: PrepareConfig = PrepareConfig(height=192, width=256),
    stride: int = 1,
    K: np.ndarray | None = None,
    name: str | None = None,
) -> PrepareReport:
    """A TUM RGB-D sequence into a sequence folder with depth/ and poses.txt ground truth."""
    root, out = Path(root), Path(out)
    if stride < 1:
        raise WorkbenchError(f"prepare tum --stride: must be at least 1, got {stride}")
    seq = tum.load_tum(root)
    if K is None:
        K = tum.intrinsics_for(root)
        if K is None:
            raise WorkbenchError(
                f"{root}: the folder name does not say which TUM camera (fr1/fr2/fr3); "
                "give --fx --fy --cx --cy or --intrinsics"
            )
    has_depth_list = (root / "depth.txt").is_file()
    usable = [
        i
        for i in range(len(seq))
        if seq.has_pose[i] and (seq.depth_paths[i] is not None or not has_depth_list)
    ]
    if not usable:
        raise WorkbenchError(f"{root}: no frame has an associated ground-truth pose (groundtruth.txt)")
    # every `stride`-th frame of the original numbering, cut where a frame lacks ground truth
    runs = consecutive_runs([i for i in usable if (i - usable[0]) % stride == 0], step=stride)
    runs = [r for r in runs if len(r) >= cfg.min_run]
    if not runs:
        raise WorkbenchError(f"{root}: fewer than {cfg.min_run} usable frames at stride {stride}")
    report = PrepareReport(out=out)
    report.notes.append(f"{len(seq) - len(usable)} of {len(seq)} frames lack ground truth and were left out")
    base = name or root.name
    for k, run in enumerate(runs):
        scene = base + (f"_{k}" if len(runs) > 1 else "")

        def load(i):
            d = tum.read_depth_png(seq.depth_paths[i]) if seq.depth_paths[i] is not None else None
            return read_image(seq.rgb_paths[i]), seq.poses[i], d

        _write_scene(
            out,
            scene,
            K,
            run,
            load,
            cfg,
            report,
            sources=[seq.rgb_paths[i].stem for i in run],
            originals=[seq.rgb_paths[i] for i in run],
            frame_path=seq.rgb_paths.__getitem__,
        )
    _write_splits(out, _existing_scenes(out), cfg)
    return report


# --------------------------------------------------------------------------------------------
# Microsoft 7-Scenes
# --------------------------------------------------------------------------------------------


def _check_sevenscenes_frames(seq: sevenscenes.SevenScenesSequence, idx: Sequence[int]) -> tuple[int, int]:
    """Every file of the frames `idx` whole and consistent before anything is written: poses
    4x4 rigid, colour images whole and of one size, depth PNGs of that size. -> (H, W)."""
    from workbench.data.folders import check_image_file

    size = check_image_file(seq.color_paths[idx[0]])
    for i in idx:
        sevenscenes.read_pose(seq.pose_paths[i])
        got = check_image_file(seq.color_paths[i])
        if got != size:
            raise WorkbenchError(
                f"{seq.color_paths[i]}: colour frame is {got[1]}x{got[0]}, "
                f"the sequence's are {size[1]}x{size[0]}"
            )
        if seq.depth_paths[i] is not None:
            got = check_image_file(seq.depth_paths[i])
            if got != size:
                raise WorkbenchError(
                    f"{seq.depth_paths[i]}: depth is {got[1]}x{got[0]}, "
                    f"the colour frames are {size[1]}x{size[0]}"
                )
    return size


def prepare_sevenscenes(
    seq_dir: Path,
    out: Path,
    cfg: PrepareConfig = PrepareConfig(height=192, width=256),
    stride: int = 8,
    K: np.ndarray | None = None,
    name: str | None = None,
    motion: MotionConfig | None = None,
    first: int | None = None,
    last: int | None = None,
    phases: bool = False,
) -> PrepareReport:
    """A 7-Scenes sequence folder into a sequence folder with poses.txt and depth/ (the kept
    frames that have a depth PNG). K: at the original size; None reads camera-intrinsics.txt
    (in the sequence folder or one level up). The scene is named ``<scene>_<seq>`` (e.g.
    ``kitchen_seq-01``) unless `name` is given. Every kept frame's files are checked before
    anything is written (WorkbenchError naming the first damaged one).

    first, last: the frame numbers (original numbering, both kept) of the part to prepare (None:
    the sequence's first / last). phases: one scene per phase of the stride (``NAME_p0`` from
    frame `first`, ``NAME_p1`` from `first` + 1, ...), so that every frame of the part is in
    exactly one scene and each scene still steps `stride` frames (at stride 5 a 600-frame part
    gives 5 scenes of 120 frames; without it 480 of the 600 frames are left out)."""
    seq_dir, out = Path(seq_dir), Path(out)
    if stride < 1:
        raise WorkbenchError(f"prepare 7scenes --stride: must be at least 1, got {stride}")
    seq = sevenscenes.load_sevenscenes(seq_dir)
    lo = seq.frames[0] if first is None else first
    hi = seq.frames[-1] if last is None else last
    if lo > hi:
        raise WorkbenchError(f"prepare 7scenes --first {lo} --last {hi}: the first frame is after the last")
    frames = [f for f in seq.frames if lo <= f <= hi]
    if not frames:
        raise WorkbenchError(
            f"{seq_dir}: no frame numbered {lo}..{hi} (the sequence has {seq.frames[0]}..{seq.frames[-1]})"
        )
    if K is None:
        path = sevenscenes.find_intrinsics(seq_dir)
        K = check_intrinsics(read_matrix(path, (3, 3)), path)
    at = {f: i for i, f in enumerate(seq.frames)}
    base = name or f"{seq_dir.resolve().parent.name}_{seq_dir.name}"
    # every `stride`-th frame of the original numbering (from `lo`, or from each phase's start);
    # a gap in the numbering ends a run
    named_runs = []
    for phase in range(stride if phases else 1):
        runs = consecutive_runs([f for f in frames if (f - lo) % stride == phase], step=stride)
        runs = [r for r in runs if len(r) >= cfg.min_run]
        stem = f"{base}_p{phase}" if phases else base
        named_runs += [(stem + (f"_{k}" if len(runs) > 1 else ""), r) for k, r in enumerate(runs)]
    if not named_runs:
        raise WorkbenchError(f"{seq_dir}: fewer than {cfg.min_run} frames at stride {stride} in {lo}..{hi}")
    size = _check_sevenscenes_frames(seq, [at[f] for _, r in named_runs for f in r])
    report = PrepareReport(out=out)
    for scene, run in named_runs:
        if _kept_existing(out, scene, cfg, report):
            _check_kept_scene(out / scene, K, size, cfg)
            continue
        run = _thin(run, lambda f: read_image(seq.color_paths[at[f]]), K, motion, scene, cfg, report)
        if not run:
            continue

        def load(f):
            i = at[f]
            d = seq.depth_paths[i]
            depth = None if d is None else sevenscenes.read_depth_png(d, size)
            return read_image(seq.color_paths[i]), sevenscenes.read_pose(seq.pose_paths[i]), depth

        originals = [seq.color_paths[at[f]] for f in run]
        if _write_scene(
            out,
            scene,
            K,
            run,
            load,
            cfg,
            report,
            sources=[f"frame-{f:06d}" for f in run],
            originals=originals,
            frame_path=lambda f: seq.color_paths[at[f]],
        ):
            n_depth = sum(seq.depth_paths[at[f]] is not None for f in run)
            report.notes.append(
                f"{scene}: depth for {n_depth} of {len(run)} frames (the frames with a depth PNG; "
                "not registered to the colour images)"
            )
    _write_splits(out, _existing_scenes(out), cfg, report=report)
    return report


# --------------------------------------------------------------------------------------------
# Own frames or video
# --------------------------------------------------------------------------------------------


def _video_frames(path: Path, every: int) -> list[np.ndarray]:
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise WorkbenchError(f"{path}: cannot open as a video")
    frames, k = [], 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        if k % every == 0:
            frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        k += 1
    cap.release()
    if not frames:
        raise WorkbenchError(f"{path}: no frames could be decoded")
    return frames


def prepare_video(
    source: Path,
    out: Path,
    cfg: PrepareConfig,
    fx: float | None = None,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    intrinsics_file: Path | None = None,
    stride: int = 1,
    name: str | None = None,
    motion: MotionConfig | None = None,
) -> PrepareReport:
    """A folder of frames (sorted by name) or a video file into one scene. The intrinsics are
    those of the original frames; they are scaled to the output size. `motion`: thin static /
    slow frames after the stride (module docstring)."""
    source, out = Path(source), Path(out)
    if stride < 1:
        raise WorkbenchError(f"prepare video --stride: must be at least 1, got {stride}")
    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)[::stride]
        if len(files) < cfg.min_run:
            raise WorkbenchError(
                f"{source}: {len(files)} frames (png/jpg) at stride {stride}, need at least {cfg.min_run}"
            )
        first = read_image(files[0])

        def load(p):
            return read_image(p), None, None

        frames: list = files
    elif source.is_file():
        imgs = _video_frames(source, stride)
        if len(imgs) < cfg.min_run:
            raise WorkbenchError(
                f"{source}: {len(imgs)} frames at stride {stride}, need at least {cfg.min_run}"
            )
        first = imgs[0]

        def load(k):
            return imgs[k], None, None

        frames = list(range(len(imgs)))
    else:
        raise WorkbenchError(f"{source}: no such folder or video file")
    K = intrinsics_from_values(first.shape[:2], fx, fy, cx, cy, intrinsics_file)
    report = PrepareReport(out=out)
    scene = name or source.resolve().stem
    # before any work: the scene's folder (a plain name inside --out; with --force one of
    # sfmwb's scenes) and the split lists there (the user's entries must be readable)
    _scene_target(out, scene, cfg, what="--name" if name else "scene name (the source's name)")
    _users_splits(out)
    if _kept_existing(out, scene, cfg, report):
        _check_kept_scene(out / scene, K, first.shape[:2], cfg)  # same size and --fx, or refused
    else:
        frames = _thin(frames, lambda f: load(f)[0], K, motion, scene, cfg, report)
        if not frames:
            raise WorkbenchError(f"{source}: {report.notes[-1]}")
        names = [f.name if isinstance(f, Path) else str(f * stride) for f in frames]
        # a folder of frames is its own original; a video file's frames exist only decoded
        originals = list(frames) if source.is_dir() else None
        _write_scene(out, scene, K, frames, load, cfg, report, sources=names, originals=originals)
    # one own video is its own validation scene too; the user's lists are only added to
    _write_splits(out, _existing_scenes(out), cfg, report=report, every_scene_in_val=True)
    return report
