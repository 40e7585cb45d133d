"""Evaluation under the reference protocols (method.md section 6).

Metrics: ``pose`` (snippet ATE in
SfMLearner's formula and as a true RMSE, ATDE), ``holes`` (depth on moving pixels, hole rate),
``pointcloud`` (open3d chamfer and ICP, PLY export), ``report`` (tables, atomic JSON). The
moving-object ROC and AUC are the evidence package's (``workbench.diagnostics.moving``); the
Eigen depth metrics (``workbench.depth_metrics``) and a run's five-point E (``workbench.essentials``)
are leaf modules below training, which the held-out score and the evidence use too.

The runs behind ``sfmwb eval``: ``config`` (the typed ``EvalDepthConfig`` / ``EvalPoseConfig``
each run takes whole), ``items`` (what is evaluated: depth images, pose sequences),
``predictions`` (prediction files: SfMLearner's depth ``.npy`` with ``frames.txt``, snippet pose
files), ``run_inputs`` (what the runs share: the output check, the checkpoint, a depth run's
inputs read once, the recording's lifetime), ``run_depth``, ``run_pose``, ``run_moving`` (each
``run_*(cfg)`` one run, returning its report; ``run_moving``'s evidence maps, per motion class,
come from ``workbench.diagnostics``). ``report_figures``: the command line of the scripts that
draw one PNG from such reports. ``image_thirds``: a frame's depth error per third of its columns;
``gt_predictions``: predictions made from the ground truth, perturbed (the app's tests and
benchmark).
"""
