"""Aggregate statistics across tasks and seeds (Agarwal et al., "Deep RL at the Edge of the
Statistical Precipice", NeurIPS 2021), implemented as the `rliable` library defines them.

rliable 1.2.0 does not import beside pandas 3 (its dependency arch 7.2.0 breaks there), so the same
published estimators are computed here with SciPy's (`stats.trim_mean`, `stats.bootstrap`, whose
independent resampling of several samples is the stratified bootstrap, and `stats.mannwhitneyu`) and
tested against values computed by hand.

Scores are arrays of shape (runs, tasks): one row per seed, one column per task.

- IQM: the interquartile mean of all runs x tasks scores pooled: the mean of the middle 50%, cutting
  int(0.25 n) scores from each end (scipy.stats.trim_mean(x, 0.25), which rliable calls).
- Stratified bootstrap: each resample draws, for every task independently, `runs` rows with
  replacement; the 95% interval is the 2.5 and 97.5 percentiles of the statistic over resamples
  (rliable's default 'percentile' method).
- Probability of improvement P(X > Y): for each task, the Mann-Whitney statistic
  (1 / (n m)) sum_i sum_j S(x_i, y_j), S = 1 if x_i > y_j, 1/2 if equal, 0 otherwise; then the mean
  over tasks. Its interval bootstraps the runs of X and of Y independently, per task.
"""

from __future__ import annotations

import numpy as np
from scipy import stats as scipy_stats


def trimmed_mean(values: np.ndarray, proportion: float = 0.25) -> float:
    """Mean after cutting int(proportion * n) values from each end of the sorted array
    (scipy.stats.trim_mean, which rliable calls)."""
    return float(scipy_stats.trim_mean(np.asarray(values, dtype=np.float64).ravel(), proportion))


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of a (runs, tasks) score matrix, all entries pooled."""
    return trimmed_mean(scores, 0.25)


def _bootstrap(samples: tuple[np.ndarray, ...], statistic, reps: int, seed: int, vectorized: bool = False):
    """scipy.stats.bootstrap over independent samples: each is resampled on its own (with several
    samples, one per task, that is the stratified bootstrap), percentile interval at 95%. A `vectorized`
    statistic takes every resample at once along the last axis (`axis=-1`); SciPy draws the same
    resamples either way, so the interval is the same, and much faster (benchmarks/bootstrap_speed.py)."""
    return scipy_stats.bootstrap(
        samples,
        statistic,
        n_resamples=reps,
        vectorized=vectorized,
        paired=False,
        confidence_level=0.95,
        method="percentile",
        rng=np.random.default_rng(seed),
    )


def stratified_bootstrap(scores: np.ndarray, statistic, reps: int, seed: int = 0) -> np.ndarray:
    """`statistic` of a (runs, tasks) matrix on `reps` resamples that redraw the runs of each task
    independently (the bootstrap distribution)."""
    columns = tuple(np.asarray(scores, dtype=np.float64).T)
    return _bootstrap(columns, lambda *cols: statistic(np.column_stack(cols)), reps, seed).bootstrap_distribution


def iqm_with_ci(scores: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """(IQM, 95% low, 95% high) with a stratified bootstrap over runs within tasks. With one run per task
    every resample is that run, so there is no interval: (IQM, nan, nan)."""
    if np.shape(scores)[0] < 2:
        return iqm(scores), float("nan"), float("nan")
    columns = tuple(np.asarray(scores, dtype=np.float64).T)
    ci = _bootstrap(columns, _iqm_of_resamples, reps, seed, vectorized=True).confidence_interval
    return iqm(scores), float(ci.low), float(ci.high)


def _iqm_of_resamples(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
    """The IQM of each resample: the tasks' resampled runs (..., runs) pooled, trimmed along the last axis."""
    return scipy_stats.trim_mean(np.concatenate(columns, axis=-1), 0.25, axis=-1)


def _mann_whitney_probability(a: np.ndarray, b: np.ndarray) -> float:
    """P(a > b) for one task: the Mann-Whitney U of a over b divided by n m (ties count 1/2)."""
    return float(scipy_stats.mannwhitneyu(a, b, method="asymptotic").statistic) / (a.size * b.size)


def _pairwise_probability(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """P(a > b) of each resample, (1 / (n m)) sum_i sum_j S(a_i, b_j) along the last axis, S as in the
    Mann-Whitney statistic (1 if greater, 1/2 if equal): the same value, for every resample at once."""
    d = a[..., :, None] - b[..., None, :]
    return ((d > 0) + 0.5 * (d == 0)).mean(axis=(-2, -1))


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) averaged over tasks; x: (n, tasks), y: (m, tasks)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return float(np.mean([_mann_whitney_probability(x[:, t], y[:, t]) for t in range(x.shape[1])]))


def probability_of_improvement_with_ci(x, y, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """P(X > Y) with a 95% interval that resamples the runs of X and of Y independently, per task; no
    interval (nan, nan) where X or Y has one run per task."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if min(x.shape[0], y.shape[0]) < 2:
        return probability_of_improvement(x, y), float("nan"), float("nan")
    tasks = x.shape[1]

    def statistic(*samples, axis=-1):
        return np.mean([_pairwise_probability(samples[t], samples[tasks + t]) for t in range(tasks)], axis=0)

    ci = _bootstrap((*x.T, *y.T), statistic, reps, seed, vectorized=True).confidence_interval
    return probability_of_improvement(x, y), float(ci.low), float(ci.high)


def area_under_curve(steps: np.ndarray, returns: np.ndarray) -> float:
    """Mean return over the run: the trapezoid integral of the evaluation curve divided by its span."""
    steps, returns = np.asarray(steps, dtype=np.float64), np.asarray(returns, dtype=np.float64)
    if steps.size < 2:
        return float(returns.mean()) if returns.size else float("nan")
    return float(np.trapezoid(returns, steps) / (steps[-1] - steps[0]))
