"""Two lines compared on one task: the difference of their means with its interval, an effect size,
an equivalence test, and what the seeds present can detect. Every function takes the runs' final
returns of line X (n values) and line Y (m values).

- Welch's difference: d = mean(x) - mean(y), SE = sqrt(s_x^2 / n + s_y^2 / m), degrees of freedom by
  Welch-Satterthwaite, 95% interval d +- t_{0.975, df} SE (scipy.stats.ttest_ind(equal_var=False)).
  Its coverage is exact for normal returns at any n >= 2 and approximate otherwise; unlike a percentile
  bootstrap it does not shrink to the sample range at n = 3.
- Hedges' g: d / s_pooled times the small-sample correction J = 1 - 3 / (4 (n + m) - 9).
- TOST (Schuirmann 1987): X and Y are called equivalent within +-margin when both one-sided Welch tests
  (d <= -margin and d >= margin) reject at alpha, i.e. when the (1 - 2 alpha) interval lies inside
  (-margin, margin). A p-value above alpha says the seeds cannot show equivalence, not that the lines
  differ.
- Power (two-sided Welch test at alpha = 0.05, 80% power, the pooled spread s of the two lines taken as
  the true one, equal seeds per arm): the minimum detectable difference at n and m seeds is
  (t_{1 - alpha/2, df} + t_{power, df}) s sqrt(1/n + 1/m) with df = n + m - 2, and the seeds needed for
  a difference delta are the smallest n with (t_{1 - alpha/2, 2n-2} + t_{power, 2n-2}) s sqrt(2/n) <= delta.
  An estimate from few seeds is itself noisy: the spread of 3 seeds can be half or twice the truth.
- Seeds to show equivalence (TOST at alpha within +-margin, with `power` when the true difference is 0;
  Chow, Shao and Wang, Sample Size Calculations in Clinical Research, 2008, Sec. 3.2): the smallest n
  with (t_{1 - alpha, 2n-2} + t_{1 - (1 - power)/2, 2n-2}) s sqrt(2/n) <= margin. It is more than the
  seeds that detect a difference of the same size: both one-sided tests must reject.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as scipy_stats

ALPHA, POWER = 0.05, 0.8


def _arrays(x, y) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(x, dtype=np.float64).ravel(), np.asarray(y, dtype=np.float64).ravel()


def mean_half_width(values, axis: int = 0) -> np.ndarray:
    """Half the Student t 95% interval of a mean over `axis` (n >= 2 values): t_{0.975, n-1} s / sqrt(n).
    Exact for normal returns at any n; the report's per-line intervals and its curves' shading."""
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[axis]
    return scipy_stats.t.ppf(0.975, n - 1) * values.std(axis=axis, ddof=1) / np.sqrt(n)


def welch_difference(x, y, confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean(x) - mean(y), low, high): Welch's t-interval; (d, nan, nan) below two values a side."""
    x, y = _arrays(x, y)
    d = float(x.mean() - y.mean())
    if min(x.size, y.size) < 2:
        return d, float("nan"), float("nan")
    if x.std() == 0 and y.std() == 0:  # no spread at all: the difference is known exactly
        return d, d, d
    ci = scipy_stats.ttest_ind(x, y, equal_var=False).confidence_interval(confidence)
    return d, float(ci.low), float(ci.high)


def welch_p_value(x, y) -> float:
    """The two-sided Welch t-test's p-value for mean(x) = mean(y); nan below two values a side."""
    x, y = _arrays(x, y)
    if min(x.size, y.size) < 2 or (x.std() == 0 and y.std() == 0):
        return float("nan")
    return float(scipy_stats.ttest_ind(x, y, equal_var=False).pvalue)


def holm(p_values: list[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (reject where adjusted < alpha: familywise error <= alpha)."""
    order = sorted(range(len(p_values)), key=lambda i: p_values[i])
    adjusted, running = [float("nan")] * len(p_values), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(p_values) - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


def pooled_std(x, y) -> float:
    """sqrt(((n-1) s_x^2 + (m-1) s_y^2) / (n + m - 2)); nan below two values a side."""
    x, y = _arrays(x, y)
    if min(x.size, y.size) < 2:
        return float("nan")
    return math.sqrt(((x.size - 1) * x.var(ddof=1) + (y.size - 1) * y.var(ddof=1)) / (x.size + y.size - 2))


def hedges_g(x, y) -> float:
    """Standardised difference (mean(x) - mean(y)) / s_pooled with Hedges' small-sample correction."""
    x, y = _arrays(x, y)
    s = pooled_std(x, y)
    if not s > 0:
        return float("nan")
    return float((x.mean() - y.mean()) / s * (1 - 3 / (4 * (x.size + y.size) - 9)))


def tost_p_value(x, y, margin: float) -> float:
    """The TOST p-value for |mean(x) - mean(y)| < margin: the larger of the two one-sided Welch tests'."""
    x, y = _arrays(x, y)
    if min(x.size, y.size) < 2 or not margin > 0:
        return float("nan")
    lower = scipy_stats.ttest_ind(x + margin, y, equal_var=False, alternative="greater").pvalue  # H0: d <= -margin
    upper = scipy_stats.ttest_ind(x - margin, y, equal_var=False, alternative="less").pvalue  # H0: d >= margin
    return float(max(lower, upper))


def minimum_detectable_difference(std: float, n: int, m: int, alpha: float = ALPHA, power: float = POWER) -> float:
    """The difference a two-sided test at `alpha` detects with probability `power` at n and m seeds."""
    if min(n, m) < 2 or not np.isfinite(std):
        return float("nan")
    df = n + m - 2
    return float((scipy_stats.t.ppf(1 - alpha / 2, df) + scipy_stats.t.ppf(power, df)) * std * math.sqrt(1 / n + 1 / m))


def seeds_needed(std: float, delta: float, alpha: float = ALPHA, power: float = POWER, limit: int = 100_000) -> int | None:
    """The smallest seeds per arm at which `delta` is the minimum detectable difference or more; None
    where the spread is unknown (fewer than two seeds) or delta is not positive."""
    return _smallest_n(lambda n: minimum_detectable_difference(std, n, n, alpha, power) <= delta, std, delta, limit)


def seeds_for_equivalence(std: float, margin: float, alpha: float = ALPHA, power: float = POWER, limit: int = 100_000) -> int | None:
    """The smallest seeds per arm at which the TOST within +-margin shows equivalence with probability
    `power` when the true difference is 0 (the module doc); None as for seeds_needed."""

    def shown(n: int) -> bool:
        df = 2 * n - 2
        t = scipy_stats.t.ppf(1 - alpha, df) + scipy_stats.t.ppf(1 - (1 - power) / 2, df)
        return t * std * math.sqrt(2 / n) <= margin

    return _smallest_n(shown, std, margin, limit)


def _smallest_n(detectable, std: float, delta: float, limit: int) -> int | None:
    """The smallest n >= 2 with detectable(n), for a predicate that holds from some n on."""
    if not (np.isfinite(std) and delta > 0):
        return None

    high = 2
    while not detectable(high):  # MDD falls with n: bracket the answer by doubling, then bisect
        high *= 2
        if high > limit:
            return None
    low = high // 2  # not detectable at low (unless high is 2)
    if high == 2:
        return 2
    while high - low > 1:
        mid = (low + high) // 2
        low, high = (low, mid) if detectable(mid) else (mid, high)
    return high


def comparison(x, y, baseline_mean: float | None = None) -> dict:
    """Everything the report says about X against Y on one task (see the module doc); percentages are of
    |mean(y)| (or `baseline_mean`)."""
    x, y = _arrays(x, y)
    d, lo, hi = welch_difference(x, y)
    s = pooled_std(x, y)
    ref = abs(float(y.mean()) if baseline_mean is None else baseline_mean)
    return {
        "n_x": x.size,
        "n_y": y.size,
        "difference": d,
        "ci_low": lo,
        "ci_high": hi,
        "hedges_g": hedges_g(x, y),
        "mdd": minimum_detectable_difference(s, x.size, y.size),
        "pooled_std": s,
        "seeds_10pct": seeds_needed(s, 0.1 * ref) if ref > 0 else None,
        "seeds_20pct": seeds_needed(s, 0.2 * ref) if ref > 0 else None,
        "tost_10pct_p": tost_p_value(x, y, 0.1 * ref) if ref > 0 else float("nan"),
        "seeds_equivalence_10pct": seeds_for_equivalence(s, 0.1 * ref) if ref > 0 else None,
        "reference_mean": ref,
    }
