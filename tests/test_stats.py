"""The report's estimators against values computed by hand."""

import numpy as np
import pytest

from klperbench.report import stats


def test_trimmed_mean_cuts_a_quarter_from_each_end():
    assert stats.trimmed_mean(np.arange(1, 9)) == 4.5  # cut 1,2 and 7,8 -> mean(3,4,5,6)
    assert stats.trimmed_mean(np.array([10, 1, 9, 2, 8, 3, 7, 4, 6, 5])) == pytest.approx(np.mean([3, 4, 5, 6, 7, 8]))  # cut int(2.5)=2
    assert stats.trimmed_mean(np.array([5.0])) == 5.0


def test_iqm_pools_runs_and_tasks():
    m = np.array([[0.0, 0.9], [0.2, 1.0], [0.4, 0.6], [100.0, -100.0]])  # 8 scores: cut 2 from each end
    assert stats.iqm(m) == pytest.approx(np.mean([0.2, 0.4, 0.6, 0.9]))


def test_bootstrap_interval_is_stable_and_contains_the_estimate():
    rng = np.random.default_rng(1)
    m = rng.random((10, 4))
    a = stats.iqm_with_ci(m, reps=500, seed=7)
    b = stats.iqm_with_ci(m, reps=500, seed=7)
    assert a == b
    point, lo, hi = a
    assert lo <= point <= hi and lo < hi
    assert stats.iqm_with_ci(m, reps=500, seed=8) != a  # the seed matters


def test_stratified_bootstrap_resamples_within_tasks():
    # task 0 always scores 0, task 1 always 1: any within-task resample keeps the column means
    m = np.column_stack([np.zeros(6), np.ones(6)])
    samples = stats.stratified_bootstrap(m, lambda s: s[:, 1].mean() - s[:, 0].mean(), 50, seed=0)
    assert np.all(samples == 1.0)


@pytest.mark.parametrize(
    "x,y,expected",
    [
        ([[5.0], [6.0]], [[1.0], [2.0]], 1.0),
        ([[1.0], [2.0]], [[1.0], [2.0]], 0.5),
        ([[1.0], [2.0]], [[5.0], [6.0]], 0.0),
        ([[1.0], [2.0], [3.0]], [[2.0], [2.0]], 0.5),  # 0+0 + .5+.5 + 1+1 over 6 pairs
        ([[1.0], [3.0]], [[2.0]], 0.5),
        ([[3.0, 0.0], [4.0, 0.0]], [[1.0, 1.0], [2.0, 1.0]], 0.5),  # task 0: 1.0, task 1: 0.0
        ([[3.0, 1.5]], [[1.0, 1.0], [2.0, 2.0]], 0.75),  # task 0: 1.0, task 1: 0.5
    ],
)
def test_probability_of_improvement(x, y, expected):
    assert stats.probability_of_improvement(np.array(x), np.array(y)) == pytest.approx(expected)


def test_probability_of_improvement_interval():
    x, y = np.array([[5.0], [6.0], [7.0]]), np.array([[1.0], [2.0], [3.0]])
    assert stats.probability_of_improvement_with_ci(x, y, reps=200, seed=0) == (1.0, 1.0, 1.0)
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(8, 3)), rng.normal(size=(8, 3)) + 0.5
    p, lo, hi = stats.probability_of_improvement_with_ci(x, y, reps=400, seed=0)
    assert lo <= p <= hi and p < 0.5


def test_area_under_curve_and_normalisation():
    assert stats.area_under_curve(np.array([0, 10, 20]), np.array([0.0, 10.0, 10.0])) == 7.5
    assert stats.area_under_curve(np.array([5]), np.array([3.0])) == 3.0
    assert stats.min_max_normalise({"a": np.array([1.0, 5.0, 3.0])}) == {"a": (1.0, 5.0)}


def test_one_run_per_task_has_an_estimate_and_no_interval():
    """scipy's bootstrap refuses a sample of one; every resample of one run is that run: (estimate, nan, nan)."""
    point, lo, hi = stats.iqm_with_ci(np.array([[0.25, 0.75]]), reps=50)
    assert point == 0.5 and np.isnan(lo) and np.isnan(hi)
    p, lo, hi = stats.probability_of_improvement_with_ci(np.array([[3.0, 1.5]]), np.array([[1.0, 1.0], [2.0, 2.0]]), reps=50)
    assert p == 0.75 and np.isnan(lo) and np.isnan(hi)
    p, lo, hi = stats.probability_of_improvement_with_ci(np.array([[1.0], [3.0]]), np.array([[2.0]]), reps=50)
    assert p == 0.5 and np.isnan(lo) and np.isnan(hi)
