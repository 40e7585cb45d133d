"""`sfmwb prepare kitti-raw`: a KITTI raw tree (workbench.data.kitti) into sequence folders.

- The Eigen training split (:func:`prepare_kitti_raw`): drives of ``test_scenes_eigen.txt`` are
  excluded; the frames of ``static_frames.txt`` are removed first and each drive is cut into
  runs of consecutive remaining frames, so no snippet spans a removed frame; runs shorter than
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
  With a ``motion`` config the runs are thinned after static_frames.txt, both cameras alike
  (workbench.data.static_frames).
- The Eigen *test* images (:func:`prepare_kitti_raw_test`, ``--split test``): one scene per
  (drive, camera) holding just the listed frames, named by their KITTI frame number
  (``0000000069.png``), so that predictions on them (``frames.txt``) map back to the velodyne
  ground truth.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from workbench.data import kitti, oxts
from workbench.data.folders import check_image_file, read_image, write_split
from workbench.data.kitti import splits_dir
from workbench.data.prepare.common import (
    DEFAULT_CONFIG,
    PrepareConfig,
    PrepareReport,
    consecutive_runs,
    thin_frames,
)
from workbench.data.prepare.scene_writing import check_kept_scene, kept_existing, write_prepared_scene
from workbench.data.prepare.split_lists import existing_scenes, write_splits
from workbench.data.resize import scaled_K
from workbench.data.static_frames import MotionConfig
from workbench.errors import WorkbenchError

__all__ = ["prepare_kitti_raw", "prepare_kitti_raw_test", "scaled_projection"]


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
    cfg: PrepareConfig = DEFAULT_CONFIG,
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
                if kept_existing(out, name, cfg, report):
                    check_kept_scene(out / name, cal.K, check_image_file(image_path(run[0])), cfg)
                    continue
                key_run = (drive.name, tuple(run))
                if key_run not in thinned:

                    def rgb_of(fid, image_path=image_path):
                        return read_image(image_path(fid))

                    thinned[key_run] = (name, thin_frames(run, rgb_of, cal.K, motion, name, cfg, report))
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
                written = write_prepared_scene(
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
    write_splits(out, existing_scenes(out), cfg, report=report)
    return report


def prepare_kitti_raw_test(
    raw: Path,
    out: Path,
    cfg: PrepareConfig = DEFAULT_CONFIG,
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

        write_prepared_scene(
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
