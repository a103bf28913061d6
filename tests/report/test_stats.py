"""The report's estimators against values computed by hand."""

import numpy as np
import pytest
import scipy.stats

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


@pytest.mark.parametrize("n, m, tasks, ties", [(3, 3, 1, False), (17, 17, 1, False), (5, 4, 3, True)])
def test_the_vectorised_bootstraps_give_the_intervals_of_one_statistic_call_per_resample(n, m, tasks, ties):
    """The IQM and P(X > Y) intervals equal, exactly, scipy.stats.bootstrap's with the plain statistic
    called once per resample (scipy.stats.trim_mean of the pooled runs; mannwhitneyu's U / (n m) per task)."""
    rng = np.random.default_rng(n + m + tasks)
    x, y = rng.normal(size=(n, tasks)), rng.normal(size=(m, tasks))
    if ties:
        x, y = np.round(x), np.round(y)

    def per_resample(samples, statistic):
        ci = scipy.stats.bootstrap(
            samples, statistic, n_resamples=200, vectorized=False, paired=False, method="percentile", rng=np.random.default_rng(5)
        ).confidence_interval
        return float(ci.low), float(ci.high)

    iqm = per_resample(tuple(x.T), lambda *cols: scipy.stats.trim_mean(np.concatenate(cols), 0.25))
    assert stats.iqm_with_ci(x, reps=200, seed=5)[1:] == iqm

    def u_over_nm(*s):
        return np.mean([scipy.stats.mannwhitneyu(s[k], s[tasks + k]).statistic / (n * m) for k in range(tasks)])

    assert stats.probability_of_improvement_with_ci(x, y, reps=200, seed=5)[1:] == per_resample((*x.T, *y.T), u_over_nm)


def test_area_under_curve_and_normalisation():
    assert stats.area_under_curve(np.array([0, 10, 20]), np.array([0.0, 10.0, 10.0])) == 7.5
    assert stats.area_under_curve(np.array([5]), np.array([3.0])) == 3.0
    from klperbench.report import normalise

    assert normalise.ranges("minmax", {"a": np.array([1.0, 5.0, 3.0])}) == ({"a": (1.0, 5.0)}, [])


def test_one_run_per_task_has_an_estimate_and_no_interval():
    """scipy's bootstrap refuses a sample of one; every resample of one run is that run: (estimate, nan, nan)."""
    point, lo, hi = stats.iqm_with_ci(np.array([[0.25, 0.75]]), reps=50)
    assert point == 0.5 and np.isnan(lo) and np.isnan(hi)
    p, lo, hi = stats.probability_of_improvement_with_ci(np.array([[3.0, 1.5]]), np.array([[1.0, 1.0], [2.0, 2.0]]), reps=50)
    assert p == 0.75 and np.isnan(lo) and np.isnan(hi)
    p, lo, hi = stats.probability_of_improvement_with_ci(np.array([[1.0], [3.0]]), np.array([[2.0]]), reps=50)
    assert p == 0.5 and np.isnan(lo) and np.isnan(hi)


def test_tost_p_value_is_the_larger_one_sided_welch_test_and_agrees_with_the_90_percent_interval():
    """Schuirmann's TOST written out: t statistics of d + margin and d - margin over Welch's SE, with
    Welch-Satterthwaite df; equivalence at 5% exactly when the 90% Welch interval lies inside the margin."""
    from scipy import stats as scipy_stats

    from klperbench.report import compare

    rng = np.random.default_rng(3)
    for _ in range(30):
        n, m = rng.integers(2, 12, size=2)
        x, y = rng.normal(0.2, 1, n), rng.normal(0, 1.5, m)
        margin = float(rng.uniform(0.2, 3))
        vx, vy = x.var(ddof=1) / n, y.var(ddof=1) / m
        se, df = np.sqrt(vx + vy), (vx + vy) ** 2 / (vx**2 / (n - 1) + vy**2 / (m - 1))
        d = x.mean() - y.mean()
        p_lower = scipy_stats.t.sf((d + margin) / se, df)  # H0: d <= -margin
        p_upper = scipy_stats.t.cdf((d - margin) / se, df)  # H0: d >= margin
        p = compare.tost_p_value(x, y, margin)
        assert p == pytest.approx(max(p_lower, p_upper), rel=1e-9)
        _, lo, hi = compare.welch_difference(x, y, confidence=0.90)
        assert (p < 0.05) == (-margin < lo and hi < margin)
    assert np.isnan(compare.tost_p_value([1.0], [1.0, 2.0], 1.0))  # one value a side: no spread, no test


def test_minimum_detectable_difference_has_its_power_by_simulation():
    """At the MDD for n = m = 8 and sigma = 1, a two-sided Welch test at 5% rejects about 80% of the time."""
    from scipy import stats as scipy_stats

    from klperbench.report import compare

    mdd = compare.minimum_detectable_difference(1.0, 8, 8)
    rng = np.random.default_rng(0)
    x, y = rng.normal(mdd, 1, (4000, 8)), rng.normal(0, 1, (4000, 8))
    rejected = scipy_stats.ttest_ind(x, y, axis=1, equal_var=False).pvalue < 0.05
    assert rejected.mean() == pytest.approx(0.8, abs=0.025)
    assert compare.seeds_needed(1.0, mdd) == 8  # the same formula, inverted
    assert compare.seeds_needed(float("nan"), 1.0) is None


def test_seeds_for_equivalence_give_the_tost_its_power_by_simulation():
    """At the seeds it gives for a +-1 sigma margin (true difference 0), the Welch TOST at 5% shows
    equivalence about 80% of the time, and one seed fewer falls short; the seeds that only detect a
    1 sigma difference (seeds_needed) are too few for it."""
    from scipy import stats as scipy_stats

    from klperbench.report import compare

    def tost_power(n: int, margin: float, sims: int = 40_000) -> float:
        rng = np.random.default_rng(n)
        x, y = rng.standard_normal((sims, n)), rng.standard_normal((sims, n))
        d, vx, vy = x.mean(1) - y.mean(1), x.var(1, ddof=1) / n, y.var(1, ddof=1) / n
        se, df = np.sqrt(vx + vy), (vx + vy) ** 2 / ((vx**2 + vy**2) / (n - 1))
        p = np.maximum(scipy_stats.t.sf((d + margin) / se, df), scipy_stats.t.cdf((d - margin) / se, df))
        return float((p < 0.05).mean())

    n = compare.seeds_for_equivalence(1.0, 1.0)
    assert n == 18 and compare.seeds_needed(1.0, 1.0) == 17
    assert 0.79 <= tost_power(n, 1.0) <= 0.83
    assert tost_power(n - 1, 1.0) < 0.79
    assert compare.seeds_for_equivalence(2.0, 2.0) == n  # only margin / std matters
    assert compare.seeds_for_equivalence(float("nan"), 1.0) is None and compare.seeds_for_equivalence(1.0, 0.0) is None


def test_holm_adjusts_as_written_out():
    """Holm: sort p ascending, multiply the k-th smallest by (m - k + 1), keep the running maximum, cap at 1."""
    from klperbench.report import compare

    assert compare.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert compare.holm([0.5, 0.001]) == pytest.approx([0.5, 0.002])
    assert compare.holm([0.9, 0.8]) == pytest.approx([1.0, 1.0])  # 2 x 0.8 capped at 1, then the running maximum
