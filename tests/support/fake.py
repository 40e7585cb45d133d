"""Predictions made from a dataset's ground truth, for the tests of the app and of eval: the
package's own writer (workbench.evaluation.gt_predictions), which the app benchmark uses too."""

from workbench.evaluation.gt_predictions import write_predictions_from_gt

__all__ = ["write_predictions_from_gt"]
