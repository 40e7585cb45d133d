"""The viser workbench app (`sfmwb app`): scrub a dataset, compare models, find failure cases.

Parts, each one job:

- ``dataset_root``: the dataset root and its per-scene fingerprints;
- ``prediction_types``: what the app holds per model and scene, and the model-source protocol;
- ``folder_source``, ``checkpoint_source``: the model sources (SfMLearner-format predictions, a
  checkpoint); ``model_sources``: which one the PATH of a ``--model NAME=PATH`` names;
- ``scene_maps``: the per-frame diagnostics maps of a model on a scene (made by
  ``workbench.diagnostics``) at display size;
- ``cache``: the on-disk prediction cache and loading every scene of a model;
- ``failure``: per-frame depth metrics, point-cloud metrics and the failure-case rankings;
- ``eval_report``: the per-frame metrics of a model's ``sfmwb eval depth --json`` report, shown
  and ranked instead of recomputed; ``gt_depth``: a frame's ground-truth depth as the app shows it
  (dense, sparse LiDAR, or absent for this frame);
- ``inputs``: what `sfmwb app` was given and loading it before the server starts;
- ``state``: the view state, guarded by a lock;
- ``images``: colour maps with fixed ranges and the image montage;
- ``panels``: GUI panel builders; ``scene``: the 3D scene nodes and their geometry;
- ``scene_cache``: what is computed once per scene; ``frames``: the frame-image cache;
- ``cloud_metrics``: the point-cloud metrics worker;
- ``frame_renderer``: one render of one view, in one ``server.atomic()`` update, reading the
  app through its typed ``RenderView``;
- ``recordings``: training / evaluation .rrd files, scrubbed step by step;
- ``server``: the running app, its callbacks and the render loop.
- ``headless``: waiting on a running app without a browser (the tests and the app benchmark).
"""
