import numpy as np
import pytest

from workbench.evaluation.roc import roc_auc


def test_perfect_and_inverted():
    labels = np.array([0, 0, 1, 1])
    assert roc_auc(np.array([0.1, 0.2, 0.8, 0.9]), labels) == 1.0
    assert roc_auc(np.array([0.9, 0.8, 0.2, 0.1]), labels) == 0.0


def test_hand_computed_with_ties():
    # Positive scores {0.5, 0.7}, negatives {0.5, 0.2, 0.6}:
    # pairs won 0.5 (tie) + 1 + 0 + 1 + 1 + 1 = 4.5 of 6.
    scores = np.array([0.5, 0.7, 0.5, 0.2, 0.6])
    labels = np.array([1, 1, 0, 0, 0])
    assert roc_auc(scores, labels) == pytest.approx(4.5 / 6)


def test_random_scores_near_half():
    rng = np.random.default_rng(0)
    assert abs(roc_auc(rng.random(20000), rng.random(20000) > 0.5) - 0.5) < 0.02


def test_one_class_is_nan():
    assert np.isnan(roc_auc(np.ones(3), np.zeros(3)))
