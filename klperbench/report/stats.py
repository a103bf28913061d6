"""Aggregate statistics across tasks and seeds (Agarwal et al., "Deep RL at the Edge of the
Statistical Precipice", NeurIPS 2021), implemented as the `rliable` library defines them.

rliable 1.2.0 does not import beside pandas 3 (its dependency arch 7.2.0 breaks there), so the same
published estimators are written out here and tested against values computed by hand.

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


def trimmed_mean(values: np.ndarray, proportion: float = 0.25) -> float:
    """Mean after cutting int(proportion * n) values from each end of the sorted array."""
    x = np.sort(np.asarray(values, dtype=np.float64).ravel())
    k = int(proportion * x.size)
    return float(x[k : x.size - k].mean())


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of a (runs, tasks) score matrix, all entries pooled."""
    return trimmed_mean(scores, 0.25)


def stratified_bootstrap(scores: np.ndarray, statistic, reps: int, rng: np.random.Generator) -> np.ndarray:
    """`statistic` on `reps` resamples that redraw the runs of each task independently."""
    scores = np.asarray(scores, dtype=np.float64)
    runs, tasks = scores.shape
    out = np.empty(reps)
    cols = np.arange(tasks)
    for r in range(reps):
        rows = rng.integers(0, runs, size=(runs, tasks))
        out[r] = statistic(scores[rows, cols])
    return out


def interval(samples: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    lo = (1 - confidence) / 2 * 100
    return float(np.percentile(samples, lo)), float(np.percentile(samples, 100 - lo))


def iqm_with_ci(scores: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """(IQM, 95% low, 95% high) with a stratified bootstrap over runs within tasks."""
    rng = np.random.default_rng(seed)
    lo, hi = interval(stratified_bootstrap(scores, iqm, reps, rng))
    return iqm(scores), lo, hi


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) averaged over tasks; x: (n, tasks), y: (m, tasks)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    per_task = []
    for t in range(x.shape[1]):
        a, b = x[:, t][:, None], y[:, t][None, :]
        per_task.append(((a > b) + 0.5 * (a == b)).mean())
    return float(np.mean(per_task))


def probability_of_improvement_with_ci(x, y, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    rng = np.random.default_rng(seed)
    n, m, tasks = x.shape[0], y.shape[0], x.shape[1]
    cols = np.arange(tasks)
    samples = np.empty(reps)
    for r in range(reps):
        xr = x[rng.integers(0, n, size=(n, tasks)), cols]
        yr = y[rng.integers(0, m, size=(m, tasks)), cols]
        samples[r] = probability_of_improvement(xr, yr)
    lo, hi = interval(samples)
    return probability_of_improvement(x, y), lo, hi


def min_max_normalise(per_task: dict[str, np.ndarray]) -> dict[str, float]:
    """Per task, the (min, max) of every final return in the report, for (x - min) / (max - min).

    Documented normalisation: there are no standard random/expert reference scores for all offered
    tasks, so each task is scaled by the range of returns the compared runs reached on it.
    """
    return {t: (float(np.min(v)), float(np.max(v))) for t, v in per_task.items()}


def area_under_curve(steps: np.ndarray, returns: np.ndarray) -> float:
    """Mean return over the run: the trapezoid integral of the evaluation curve divided by its span."""
    steps, returns = np.asarray(steps, dtype=np.float64), np.asarray(returns, dtype=np.float64)
    if steps.size < 2:
        return float(returns.mean()) if returns.size else float("nan")
    return float(np.trapezoid(returns, steps) / (steps[-1] - steps[0]))
