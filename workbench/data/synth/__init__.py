"""The synthetic driving world (`sfmwb synth`): a street with buildings, poles, trees, parked and
moving cars and pedestrians, rendered by ray casting with exact depth, moving-object masks,
optical flow, LiDAR and poses, written as sequence folders, KITTI raw or KITTI odometry.

Python::

    from workbench.data.synth import SynthConfig, generate
    scenes = generate(Path("data/synth"), SynthConfig(scenes=4, frames=100))

Modules: ``config`` (SynthConfig), ``world`` (layout and trajectories), ``textures``
(materials), ``render`` (ray casting, flow), ``lidar`` (the velodyne), ``writers`` (layouts),
``generate`` (the driver).
"""

from workbench.data.synth.config import LAYOUTS, SynthConfig
from workbench.data.synth.generate import FrameData, generate, render_scene

__all__ = ["LAYOUTS", "SynthConfig", "FrameData", "generate", "render_scene"]
