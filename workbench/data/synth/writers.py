"""Writers of the three on-disk layouts. Each scene is written into a temporary folder that is
renamed when complete (workbench.atomic.atomic_directory).

``folders`` (method.md section 7 plus our ground truth; see workbench/data/folders.py)::

    OUT/train.txt, OUT/val.txt              scene names (val: the last `val_scenes` scenes)
    OUT/synth_000/000000.png ... cam.txt poses.txt depth/ motion/ flow/ epipolar/

``kitti-raw`` (KITTI raw's names; DATE = 2000_01_01, drives numbered from 0001)::

    OUT/DATE/calib_cam_to_cam.txt           P_rect_02, R_rect_00, S_rect_02 ... (KITTI text format,
                                            written by workbench.data.kitti's writers)
    OUT/DATE/calib_velo_to_cam.txt          R, T (X_cam = R X_velo + T)
    OUT/DATE/calib_imu_to_velo.txt          identity (there is no IMU; written for completeness)
    OUT/DATE/DATE_drive_NNNN_sync/image_02/data/%010d.png, image_02/timestamps.txt
    OUT/DATE/DATE_drive_NNNN_sync/velodyne_points/data/%010d.bin, velodyne_points/timestamps.txt
    -- our extensions (KITTI raw has no such files):
    OUT/DATE/DATE_drive_NNNN_sync/poses.txt             T_world_cam2 per frame, 12 numbers a line
    OUT/DATE/DATE_drive_NNNN_sync/depth_02/data/%010d.npy    float32 z-depth, 0 = sky
    OUT/DATE/DATE_drive_NNNN_sync/motion_02/data/%010d.png   uint16 moving-object ids
    OUT/train.txt, OUT/val.txt              drive folder names
    OUT/test_files.txt                      the val drives' frames, one image path (relative to
                                            OUT) a line, as in SfMLearner's test_files_eigen.txt

``kitti-odometry`` (sequences numbered from 00)::

    OUT/sequences/NN/image_2/%06d.png, calib.txt (P0..P3, Tr), times.txt, velodyne/%06d.bin
    OUT/poses/NN.txt                        camera-0 (= camera-2, the rendered one) to world
    -- our extensions: OUT/sequences/NN/depth_2/%06d.npy, motion_2/%06d.png,
       OUT/train.txt, OUT/val.txt (sequence numbers)

The velodyne folders are left out with ``lidar=False`` (``sfmwb synth --no-lidar``).
Poses everywhere are camera-to-world with the world frame the camera at frame 0 (KITTI
odometry's convention), so the first pose is the identity. Cam 0 and cam 2 coincide (zero
baseline term in P2 / P_rect_02, identity R_rect_00); P1 and P3 carry KITTI's 0.54 m baseline
but nothing is rendered for them.
"""

from __future__ import annotations

import datetime
import re
import shutil
from pathlib import Path

import cv2
import numpy as np

from workbench.atomic import atomic_directory, atomic_write_text
from workbench.data.folders import SceneWriter, format_poses, why_not_written, write_split
from workbench.errors import WorkbenchError

__all__ = [
    "KITTI_DATE",
    "FRAME_DT",
    "FoldersLayout",
    "KittiRawLayout",
    "KittiOdometryLayout",
    "LAYOUT_CLASSES",
]

KITTI_DATE = "2000_01_01"
FRAME_DT = 0.1  # seconds between frames (KITTI: 10 Hz)
STEREO_BASELINE = 0.54


def _num(values) -> str:
    return " ".join(f"{float(v):.12e}" for v in np.asarray(values, np.float64).reshape(-1))


def _imwrite(path: Path, img: np.ndarray) -> None:
    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise WorkbenchError(f"{path}: cannot write{why_not_written(path.parent)}")


def _remove_stale(folder: Path, pattern: str, keep: set[str]) -> None:
    """After an overwrite: remove the scenes of an earlier, larger run (names matching `pattern`
    that this run did not write). Nothing else in the folder is touched."""
    if not folder.is_dir():
        return
    for p in folder.iterdir():
        if re.fullmatch(pattern, p.name) and p.name not in keep:
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink()


def _projection(K: np.ndarray, tx: float = 0.0) -> np.ndarray:
    P = np.zeros((3, 4))
    P[:, :3] = K
    P[0, 3] = K[0, 0] * tx
    return P


def _kitti_rig(K: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The KITTI rig of the rendered camera: T_cam0_velo (4, 4) (X_cam = R X_velo + T) and the
    projections P0..P3 (3, 4): cameras 0 and 2 at the rendered one, 1 and 3 at the stereo
    baseline to its right."""
    from workbench.data.synth.lidar import velo_to_cam

    R, T = velo_to_cam()
    T_cam0_velo = np.eye(4)
    T_cam0_velo[:3, :3], T_cam0_velo[:3, 3] = R, T
    P = [_projection(K), _projection(K, -STEREO_BASELINE), _projection(K), _projection(K, -STEREO_BASELINE)]
    return T_cam0_velo, P


def _write_kitti_frame(f, stem: str, image: Path, velodyne: Path, depth: Path, motion: Path) -> None:
    """One frame into a KITTI layout's folders: the RGB image, the scan (where the frame has
    one), and our extensions, the depth (float32 .npy) and the moving-object ids (uint16 PNG)."""
    _imwrite(image / f"{stem}.png", f.rgb)
    if f.lidar is not None:
        velodyne.mkdir(parents=True, exist_ok=True)
        f.lidar.astype(np.float32).tofile(velodyne / f"{stem}.bin")
    depth.mkdir(parents=True, exist_ok=True)
    np.save(depth / f"{stem}.npy", f.depth.astype(np.float32))
    _imwrite(motion / f"{stem}.png", f.motion.astype(np.uint16))


class _Layout:
    """What the layouts share: the names of the scenes written so far, the split files that
    :meth:`finish` writes, and after an overwrite the removal of an earlier run's extra scenes
    (:meth:`remove_stale`, per layout)."""

    def __init__(self, root: Path, K: np.ndarray, height: int, width: int, overwrite: bool):
        self.root, self.K, self.overwrite = root, K, overwrite
        self.names: list[str] = []

    def finish(self, num_val: int) -> None:
        """train.txt and val.txt (val: the last `num_val` scenes), the layout's own index of the
        val scenes (:meth:`write_val_index`), then the stale scenes removed."""
        n = len(self.names) - num_val
        write_split(self.root, "train", self.names[:n])
        write_split(self.root, "val", self.names[n:])
        self.write_val_index(self.names[n:])
        if self.overwrite:
            self.remove_stale(self.root)

    def write_val_index(self, val_names: list[str]) -> None:
        """A layout's extra list of its val scenes' frames; none by default."""

    def remove_stale(self, root: Path) -> None:
        raise NotImplementedError


class FoldersLayout(_Layout):
    """Sequence folders with ground truth, via workbench.data.folders.SceneWriter."""

    def scene_path(self, k: int) -> Path:
        return self.root / f"synth_{k:03d}"

    def write_scene(self, k: int, frames) -> Path:
        final = self.scene_path(k)
        with atomic_directory(final, overwrite=self.overwrite) as tmp:
            writer = SceneWriter(tmp, self.K)
            for f in frames:
                writer.add_frame(
                    f.rgb,
                    f.pose,
                    f.depth,
                    f.motion,
                    f.flow_next,
                    f.flow_prev,
                    f.epipolar_next,
                    f.epipolar_prev,
                )
            writer.close()
        self.names.append(final.name)
        return final

    def remove_stale(self, root: Path) -> None:
        _remove_stale(root, r"synth_\d{3}", set(self.names))


class KittiRawLayout(_Layout):
    """KITTI raw: one date folder with the calibration, drives below it."""

    def __init__(self, root: Path, K: np.ndarray, height: int, width: int, overwrite: bool):
        from workbench.data.kitti import write_calib_cam_to_cam, write_calib_velo_to_cam

        super().__init__(root, K, height, width, overwrite)
        self.date_dir = root / KITTI_DATE
        T_cam0_velo, P = _kitti_rig(K)
        write_calib_cam_to_cam(self.date_dir / "calib_cam_to_cam.txt", dict(enumerate(P)), (height, width))
        write_calib_velo_to_cam(self.date_dir / "calib_velo_to_cam.txt", T_cam0_velo)
        imu = ["calib_time: 01-Jan-2000 12:00:00", f"R: {_num(np.eye(3))}", f"T: {_num(np.zeros(3))}"]
        atomic_write_text(self.date_dir / "calib_imu_to_velo.txt", "\n".join(imu) + "\n")

    def scene_path(self, k: int) -> Path:
        return self.date_dir / f"{KITTI_DATE}_drive_{k + 1:04d}_sync"

    @staticmethod
    def _timestamps(n: int) -> str:
        base = datetime.datetime(2000, 1, 1, 12, 0, 0)
        out = []
        for i in range(n):
            ns = round(i * FRAME_DT * 1e9)
            t = base + datetime.timedelta(seconds=ns // 1_000_000_000)
            out.append(t.strftime("%Y-%m-%d %H:%M:%S") + f".{ns % 1_000_000_000:09d}\n")
        return "".join(out)

    def write_scene(self, k: int, frames) -> Path:
        final = self.scene_path(k)
        with atomic_directory(final, overwrite=self.overwrite) as tmp:
            poses = []
            for i, f in enumerate(frames):
                _write_kitti_frame(
                    f,
                    f"{i:010d}",
                    tmp / "image_02" / "data",
                    tmp / "velodyne_points" / "data",
                    tmp / "depth_02" / "data",
                    tmp / "motion_02" / "data",
                )
                poses.append(f.pose)
            stamps = self._timestamps(len(poses))
            (tmp / "image_02" / "timestamps.txt").write_text(stamps)
            if (tmp / "velodyne_points").is_dir():
                (tmp / "velodyne_points" / "timestamps.txt").write_text(stamps)
            (tmp / "poses.txt").write_text(format_poses(np.stack(poses)))
        self.names.append(final.name)
        return final

    def write_val_index(self, val_names: list[str]) -> None:
        """test_files.txt: the val drives' frames, as SfMLearner's test_files_eigen.txt."""
        lines = []
        for name in val_names:
            images = sorted((self.date_dir / name / "image_02" / "data").glob("*.png"))
            lines += [f"{KITTI_DATE}/{name}/image_02/data/{p.name}\n" for p in images]
        atomic_write_text(self.root / "test_files.txt", "".join(lines))

    def remove_stale(self, root: Path) -> None:
        _remove_stale(root / KITTI_DATE, KITTI_DATE + r"_drive_\d{4}_sync", set(self.names))


class KittiOdometryLayout(_Layout):
    """KITTI odometry: sequences/NN and poses/NN.txt."""

    def __init__(self, root: Path, K: np.ndarray, height: int, width: int, overwrite: bool):
        super().__init__(root, K, height, width, overwrite)
        self.Tr, self.P = _kitti_rig(K)

    def scene_path(self, k: int) -> Path:
        return self.root / "sequences" / f"{k:02d}"

    def write_scene(self, k: int, frames) -> Path:
        from workbench.data.kitti import write_odometry_calib

        final = self.scene_path(k)
        poses = []
        with atomic_directory(final, overwrite=self.overwrite) as tmp:
            for i, f in enumerate(frames):
                _write_kitti_frame(
                    f, f"{i:06d}", tmp / "image_2", tmp / "velodyne", tmp / "depth_2", tmp / "motion_2"
                )
                poses.append(f.pose)
            write_odometry_calib(tmp / "calib.txt", self.P, self.Tr)
            (tmp / "times.txt").write_text("".join(f"{i * FRAME_DT:.6e}\n" for i in range(len(poses))))
        atomic_write_text(self.root / "poses" / f"{k:02d}.txt", format_poses(np.stack(poses)))
        self.names.append(final.name)
        return final

    def remove_stale(self, root: Path) -> None:
        _remove_stale(root / "sequences", r"\d{2}", set(self.names))
        _remove_stale(root / "poses", r"\d{2}\.txt", {f"{name}.txt" for name in self.names})


LAYOUT_CLASSES = {
    "folders": FoldersLayout,
    "kitti-raw": KittiRawLayout,
    "kitti-odometry": KittiOdometryLayout,
}
