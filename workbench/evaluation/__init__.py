"""Evaluation under the reference protocols (method.md section 6).

Modules: ``depth`` (Eigen metrics, crop, caps, median scaling), ``pose`` (snippet ATE in
SfMLearner's formula and as a true RMSE, ATDE, SfMLearner snippet files), ``moving``
(moving-object ROC AUC of the epipolar weight / inverted explainability), ``pointcloud``
(open3d chamfer and ICP, PLY export), ``report`` (tables, atomic JSON), ``runner`` (the runs
behind ``sfmwb eval``), ``roc`` (numpy ROC AUC).
"""
