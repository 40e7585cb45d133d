"""The viser workbench app (`sfmwb app`): scrub a dataset, compare models, find failure cases.

Parts, each one job:

- ``dataset``: the dataset root and its per-scene fingerprints;
- ``predictions``: what the app holds per model and scene, and the model-source protocol;
- ``folder_source``, ``checkpoint``: the two model sources (SfMLearner-format predictions, a
  checkpoint); ``sources``: which one a ``--model NAME=PATH`` names;
- ``maps``: the per-frame diagnostics maps (made by ``workbench.diagnostics``) at display size;
- ``cache``: the on-disk prediction cache and loading every scene of a model;
- ``failure``: per-frame depth metrics, point-cloud metrics and the failure-case rankings;
- ``inputs``: what `sfmwb app` was given and loading it before the server starts;
- ``state``: the view state, guarded by a lock;
- ``images``: colour maps with fixed ranges and the image montage;
- ``panels``: GUI panel builders; ``scene``: the 3D scene nodes and their geometry;
- ``scene_cache``: what is computed once per scene; ``frames``: the frame-image cache;
- ``cloud_metrics``: the point-cloud metrics worker;
- ``render``: one render of one view, in one ``server.atomic()`` update;
- ``recordings``: training / evaluation .rrd files, scrubbed step by step;
- ``server``: the running app, its callbacks and the render loop.
"""
