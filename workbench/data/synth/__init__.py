"""The synthetic driving world (`sfmwb synth`): a street with buildings, poles, trees, parked and
moving cars and pedestrians, rendered by ray casting with exact depth, moving-object masks,
optical flow, LiDAR and poses, written as sequence folders, KITTI raw or KITTI odometry.

Python::

    from workbench.data.synth import SynthConfig, generate, render_scene
    scenes = generate(Path("data/synth"), SynthConfig(scenes=4, frames=100))
    scene = render_scene(SynthConfig(frames=20), 0)      # in memory, nothing written
    for frame in scene.frames(): ...                       # FrameData: rgb, depth, motion, flows, pose, lidar

What is written (see `writers` for the paths of each layout):

- RGB uint8; depth float32 z-depth in metres (not ray length), 0 where the ray hits nothing (sky);
  motion uint16 moving-object id (1..moving), 0 for everything static (parked cars included).
- Flow float32 (H, W, 2) [du, dv] to the next / previous frame, computed from the geometry
  (back-project, move with the object's own motion if the pixel is on a moving object, project);
  sky pixels get the rotation-only flow of a point at infinity; a point that ends behind the
  other camera (a car passing right beside it) gets NaN.
- Epipolar ground truth (folders layout, beside each flow): per pair, the distance in pixels of
  every pixel's true correspondence from its true epipolar line and a motion class per object
  (across the lines, along them, with the camera); see ``workbench.data.epipolar_truth``.
- Moving objects: by default cars along and against the ego direction and people crossing, in
  rotation (``moving``); ``motion_mix`` (``--motion-mix``) sets counts per kind instead, among
  them movers that cross the epipolar lines (cars crossing at intersections, lane changes);
  ``ego_turn_deg`` (``--ego-turn``) adds stretches where the camera swerves and turns. Both
  off, a seed gives the same bytes as before they existed.
- Poses T_world_cam, world = the camera at frame 0 (so the first pose is the identity). Camera
  1.65 m above the road, x right, y down, z forward; K with fx = fy = 0.58 W, principal point at
  the image centre. About 1 m per frame at 10 frames/s, with stretches standing exactly still
  in most scenes of 40 frames or more.
- LiDAR (KITTI layouts): 64 beams, velodyne frame x forward, y left, z up, float32 x, y, z,
  reflectance; calibration in `lidar`.

Every scene is drawn from the seed sequence (seed, scene index): the same config gives the same
bytes. Modules: ``config`` (SynthConfig), ``world`` (layout and trajectories), ``textures``
(materials), ``render`` (ray casting, flow), ``lidar`` (the velodyne), ``writers`` (layouts),
``generate`` (the driver), ``world_reference`` (a world's files as arrays, compared with a stored
reference within tolerances).
"""

from workbench.data.synth.config import LAYOUTS, SynthConfig
from workbench.data.synth.generate import FrameData, SceneRender, generate, render_scene

__all__ = ["LAYOUTS", "SynthConfig", "FrameData", "SceneRender", "generate", "render_scene"]
