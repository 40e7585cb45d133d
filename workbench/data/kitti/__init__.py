"""KITTI raw and odometry readers (method.md section 7), the velodyne ground-truth depth map of
the Eigen protocol (section 6), and small writers of the same formats (for test trees).

KITTI raw::

    RAW/<date>/calib_cam_to_cam.txt        P_rect_0k (3x4), R_rect_00 (3x3), S_rect_0k (W H) ...
    RAW/<date>/calib_velo_to_cam.txt       R (3x3), T (3): velodyne -> camera 0 (unrectified)
    RAW/<date>/calib_imu_to_velo.txt       R (3x3), T (3): OXTS (IMU) -> velodyne
    RAW/<date>/<date>_drive_<nnnn>_sync/oxts/data/%010d.txt            GPS/IMU (workbench.data.oxts)
    RAW/<date>/<date>_drive_<nnnn>_sync/image_02/data/%010d.png
    RAW/<date>/<date>_drive_<nnnn>_sync/velodyne_points/data/%010d.bin   float32 (x, y, z, refl)

KITTI odometry::

    ROOT/sequences/NN/image_2/%06d.png, ROOT/sequences/NN/calib.txt (P0..P3, Tr), times.txt
    ROOT/poses/NN.txt                      3x4 row-major camera 0 -> world per line

Parts, each one job (their names are all here, ``kitti.read_cam_to_cam`` ...):

- :mod:`~workbench.data.kitti.calibration`: the calibration files of both datasets;
- :mod:`~workbench.data.kitti.velodyne`: scans and the Eigen protocol's depth map (the reference
  systems' projection and pixel rounding, in its docstring);
- :mod:`~workbench.data.kitti.raw_drives`: the drives and frames of a raw tree, the Eigen lists;
- :mod:`~workbench.data.kitti.odometry_sequences`: an odometry sequence, official or trimmed;
- :mod:`~workbench.data.kitti.file_writers`: the same formats written (test trees, synth).

Every reader checks what it parsed (workbench.data.checked): a calibration key's count and
finite values (naming the file and line), its rotations, a scan's size (16-byte points, at
least one) and finite values.
"""

from workbench.data.kitti import calibration, file_writers, odometry_sequences, raw_drives, velodyne
from workbench.data.kitti.calibration import (  # noqa: F401 (re-exported: calibration.__all__)
    CalibFile,
    CamToCam,
    OdometryCalib,
    calib_values,
    read_calib_file,
    read_cam_to_cam,
    read_imu_to_velo,
    read_odometry_calib,
    read_velo_to_cam,
)
from workbench.data.kitti.file_writers import (  # noqa: F401 (re-exported: file_writers.__all__)
    write_calib_cam_to_cam,
    write_calib_imu_to_velo,
    write_calib_velo_to_cam,
    write_odometry_calib,
    write_velodyne,
)
from workbench.data.kitti.odometry_sequences import (  # noqa: F401 (re-exported: odometry_sequences.__all__)
    KITTI_ODOMETRY_K2,
    OdometrySequence,
    find_odometry_sequence,
    read_times,
)
from workbench.data.kitti.raw_drives import (  # noqa: F401 (re-exported: raw_drives.__all__)
    EigenEntry,
    RawDrive,
    list_raw_drives,
    parse_eigen_file_line,
    raw_frame_ids,
    read_eigen_files,
    read_static_frames,
    read_test_scenes,
    resolve_raw_image,
    splits_dir,
)
from workbench.data.kitti.velodyne import (  # noqa: F401 (re-exported: velodyne.__all__)
    DEPTH_KINDS,
    raw_depth_map,
    read_velodyne,
    velodyne_depth_map,
)

__all__ = [
    *calibration.__all__,
    *velodyne.__all__,
    *odometry_sequences.__all__,
    *raw_drives.__all__,
    *file_writers.__all__,
]
