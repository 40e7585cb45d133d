"""Learning studies on a fixed dataset, in parts that any machine can continue: whole runs, each
finished run's numbers committed as small JSON, the tables and plots rebuilt from that JSON alone.

    sfmwb study run docs/results/kitchen --work WORK/kitchen --budget-min 100 \\
        --reference-checkout WORK/refs/SfmLearner-Pytorch --reference-python WORK/refs/venv/bin/python
    sfmwb study status docs/results/kitchen
    sfmwb study report docs/results/kitchen    # -> report.md, curves.png

A study is a folder STUDY holding study.json (what is compared, written by hand and committed):

    {"format": "sfmwb-study", "version": 1, "name": ..., "description": ...,
     "data": {"stages": [[sfmwb argv...], ...],   # {data} = the work data folder, {shared} = ../shared
              "train": [scene, ...], "val": [scene, ...]},       # optional: the split lists to write
     "schedule": {"steps", "batch_size", "height", "width", "val_every", "checkpoint_every", "precision"},
     "train_args": [extra `sfmwb train` arguments of every run],
     "variants": [...],                      # runs named after their preset, or, for other runs:
     "runs": [{"name": ..., "variant": ..., "train_args": [...],    # e.g. a fine-tune
               "seeds": [...]}, ...],        # optional: the run's own seeds, else the study's
     "seeds": [...],
     "evaluate": {"depth": [argv], "pose": [argv] or null,       # optional; {checkpoint}, {json}, ...
                  "depth_columns": {"column": [argv], ...}},     # optional: more depth columns
     "predictions": {"label": "FILE.npy", ...},  # optional: rows of other methods' predictions
     "reference": {"seeds": [...], "args": [SfmLearner-Pytorch train.py arguments]}}   # optional

Placeholders in the stages, train_args, evaluate and predictions: {data} (the work data folder),
{shared} (../shared, or --shared), {work} (--work), {study} (the study folder), each NAME of an
``--input NAME=PATH`` (data a study names but cannot ship, e.g. a fetched KITTI raw tree), and in
evaluate also {checkpoint} and {json}. The default evaluation is `sfmwb eval depth` and
`sfmwb eval pose` on the data's val split. A predictions row is an (N, H, W) array aligned with
the lines of evaluate.depth's ``--split FILE``; every depth command scores it.

Once runs have finished, STUDY/runs/NAME.json (NAME = VARIANT-sSEED, or reference-sSEED for
SfmLearner-Pytorch's own train.py): the settings and machine it ran with (its train_argv with
placeholders, never this machine's folders), the held-out curve, the final scores, the epipolar
weight's statistics during the last 100 steps, wall time. Nothing else goes to STUDY.

`run` makes the data in WORK/data from the stages (once; refused if WORK/data was made from
other stages), then trains the runs that have no record yet, one per core, each with one torch
thread, evaluates each one as it finishes, and writes its record. With --budget-min it starts no
run after the deadline and stops the running ones there: an `sfmwb train` run resumes from
WORK/runs/NAME/last.pt at the next call on the same machine (exact); a reference run cannot
resume and starts again; on another machine every unfinished run starts again. `report` needs
nothing but STUDY.

The modules, one job each:

- :mod:`~workbench.study.spec`: study.json -> a checked :class:`~workbench.study.spec.Study`;
  the placeholders and ``--input``;
- :mod:`~workbench.study.records`: the run records (STUDY/runs/NAME.json), read and made;
- :mod:`~workbench.study.data`: WORK/data made from the stages;
- :mod:`~workbench.study.runner`: the generic job runner (a queue of jobs run N at a time, a
  deadline, resume by a wall-clock file), for any caller with its own job functions;
- :mod:`~workbench.study.evaluate`: the study's evaluation commands of one checkpoint;
- :mod:`~workbench.study.ours`: an `sfmwb train` run as a job;
- :mod:`~workbench.study.reference`, :mod:`~workbench.study.reference_export`: SfmLearner-Pytorch's
  own train.py as a job, on the data exported to its layout;
- :mod:`~workbench.study.baselines`: the rows a learned score is read against;
- :mod:`~workbench.study.report`: report.md and curves.png from the records alone;
- :mod:`~workbench.study.run`: `sfmwb study run`, the above put together.

Nothing here imports torch at import time: `sfmwb --help` builds every parser.
"""

from __future__ import annotations
