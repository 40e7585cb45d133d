"""`sfmwb prepare ...`: KITTI raw, KITTI odometry, TUM RGB-D, 7-Scenes and a user's own frames into
sequence folders (workbench.data.folders) at one size, with K scaled to match.

One module a dataset, its docstring saying what it keeps and leaves out:

- :mod:`~workbench.data.prepare.from_kitti_raw`: the Eigen training split of a KITTI raw tree
  (velodyne depth, OXTS poses), and the Eigen test images;
- :mod:`~workbench.data.prepare.from_kitti_odometry`: KITTI odometry sequences and their poses;
- :mod:`~workbench.data.prepare.from_tum`: a TUM RGB-D sequence, depth/ and poses.txt kept;
- :mod:`~workbench.data.prepare.from_sevenscenes`: a 7-Scenes sequence, poses.txt and depth/ kept;
- :mod:`~workbench.data.prepare.from_video`: a folder of frames or a video file.

and what they share: :mod:`~workbench.data.prepare.common` (:class:`PrepareConfig`,
:class:`PrepareReport`, runs of consecutive frames, K from the intrinsics options),
:mod:`~workbench.data.prepare.scene_writing` (one scene, whole or not at all) and
:mod:`~workbench.data.prepare.split_lists` (train.txt / val.txt).

Every scene is written into a temporary folder and renamed when complete
(:func:`workbench.atomic.atomic_directory`), so a killed run leaves whole scenes or none; a scene
that already exists is kept (a rerun resumes) unless ``overwrite`` is set, and then only a scene
sfmwb wrote is replaced (``scene_writing.write_prepared_scene``: a scene name is one folder name inside
``out``). train.txt / val.txt are recomputed while they are prepare's own; lists of the user's
are only added to (``split_lists.write_splits``).

Static and slow frames (KITTI raw's training split, KITTI odometry, 7-Scenes, own frames): with
a ``motion`` config (:class:`workbench.data.static_frames.MotionConfig`, ``--min-parallax``)
each run of frames is thinned by the camera's motion measured from the images (after the stride
and, for KITTI raw, after static_frames.txt): a frame is kept once the rotation-compensated flow
since the last kept frame reaches the threshold, so a slow stretch keeps frames a real baseline
apart and a standing one shrinks to one frame, without splitting the run. Each scene's note says
how many frames were dropped; a run left shorter than ``min_run`` is not written.
"""

from workbench.data.prepare.common import (
    PrepareConfig,
    PrepareReport,
    consecutive_runs,
    intrinsics_from_values,
)
from workbench.data.prepare.from_kitti_odometry import prepare_kitti_odometry
from workbench.data.prepare.from_kitti_raw import prepare_kitti_raw, prepare_kitti_raw_test, scaled_projection
from workbench.data.prepare.from_sevenscenes import prepare_sevenscenes
from workbench.data.prepare.from_tum import prepare_tum
from workbench.data.prepare.from_video import prepare_video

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
