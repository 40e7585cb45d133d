"""The viser workbench app (`sfmwb app`): scrub a dataset, compare models, find failure cases.

Parts, each one job:

- ``sources``: the models (checkpoints through ``workbench.inference``, or SfMLearner-format
  predictions), the epipolar weights derived from them, and the on-disk prediction cache;
- ``failure``: per-frame metrics (depth, moving-object AUC, point clouds) and the rankings;
- ``state``: the view state, guarded by a lock;
- ``images``: colour maps with fixed ranges and the image montage;
- ``panels``: GUI panel builders; ``scene``: the 3D scene nodes and their geometry;
- ``recordings``: training / evaluation .rrd files, scrubbed step by step;
- ``server``: loading the inputs, the running app, its callbacks and renders;
- ``fake``: predictions made from ground truth, for tests and benchmarks.
"""
