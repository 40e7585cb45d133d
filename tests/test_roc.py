import numpy as np
import pytest

from workbench.diagnostics.moving import roc_auc, roc_curve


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


def test_curve_of_hand_computed_ties():
    # descending distinct scores 0.7 (pos), 0.6 (neg), 0.5 (pos + neg: one diagonal step), 0.2 (neg)
    fpr, tpr = roc_curve(np.array([0.5, 0.7, 0.5, 0.2, 0.6]), np.array([1, 1, 0, 0, 0]))
    np.testing.assert_allclose(fpr, [0, 0, 1 / 3, 2 / 3, 1])
    np.testing.assert_allclose(tpr, [0, 0.5, 0.5, 1, 1])
    assert np.trapezoid(tpr, fpr) == pytest.approx(4.5 / 6)  # = roc_auc of the same data


def test_thinned_curve_keeps_ends_monotone_and_area():
    rng = np.random.default_rng(1)
    labels = rng.random(50000) > 0.8
    scores = np.round(rng.normal(size=50000) + labels, 2)  # ties
    fpr, tpr = roc_curve(scores, labels, points=21)
    assert len(fpr) <= 21 and (fpr[0], tpr[0], fpr[-1], tpr[-1]) == (0, 0, 1, 1)
    assert (np.diff(fpr) >= 0).all() and (np.diff(tpr) >= 0).all()
    assert np.trapezoid(tpr, fpr) == pytest.approx(roc_auc(scores, labels), abs=0.01)
    full = roc_curve(scores, labels, points=10**6)
    assert np.trapezoid(full[1], full[0]) == pytest.approx(roc_auc(scores, labels), abs=1e-9)


def test_curve_one_class_is_empty_and_bad_points_refused():
    fpr, tpr = roc_curve(np.ones(3), np.zeros(3))
    assert fpr.size == 0 and tpr.size == 0
    with pytest.raises(ValueError, match="points"):
        roc_curve(np.ones(3), np.array([0, 1, 0]), points=1)


def test_auc_and_curve_from_one_sort_match_the_rank_statistic():
    from workbench.diagnostics.moving import roc_auc_and_curve

    rng = np.random.default_rng(2)
    labels = rng.random(30000) > 0.9
    scores = np.round(rng.normal(size=30000) + 0.7 * labels, 1)  # many ties
    auc, (fpr, tpr) = roc_auc_and_curve(scores, labels, points=51)
    assert auc == pytest.approx(roc_auc(scores, labels), abs=1e-12)
    np.testing.assert_array_equal(fpr, roc_curve(scores, labels, points=51)[0])
    assert np.isnan(roc_auc_and_curve(np.ones(3), np.ones(3))[0])
