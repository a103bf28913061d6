"""The report's bootstrap intervals: one vectorised statistic call over every resample against one call
per resample (how klperbench computed them before), on the same resamples and the same scores.

    python benchmarks/bootstrap_speed.py [--rounds 3] [--reps 2000]

Arms, alternated over `--rounds` rounds in this process, each timed over the same scores:
    per resample   scipy.stats.bootstrap(vectorized=False) with trim_mean of the pooled runs (IQM) and
                   mannwhitneyu's U / (n m) per task (P(X > Y)), the statistic called once per resample
    vectorised     klperbench.report.stats.iqm_with_ci and probability_of_improvement_with_ci
Scores: 17 runs x 1 task a line (docs/parity.md's TD3 comparison) and 3 runs x 6 tasks (the paper's
six tasks at 3 seeds). Both arms give the same interval (checked here and in tests/report/test_stats.py).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import scipy.stats

from klperbench.report import stats


def per_resample(x: np.ndarray, y: np.ndarray, reps: int) -> tuple[tuple, tuple]:
    """The IQM interval of x and the P(X > Y) interval, the statistic called once per resample."""

    def boot(samples, statistic):
        ci = scipy.stats.bootstrap(
            samples, statistic, n_resamples=reps, vectorized=False, paired=False, method="percentile", rng=np.random.default_rng(0)
        ).confidence_interval
        return float(ci.low), float(ci.high)

    n, m, tasks = x.shape[0], y.shape[0], x.shape[1]
    iqm = boot(tuple(x.T), lambda *cols: scipy.stats.trim_mean(np.concatenate(cols), 0.25))

    def u_over_nm(*s):
        return np.mean([scipy.stats.mannwhitneyu(s[k], s[tasks + k]).statistic / (n * m) for k in range(tasks)])

    return iqm, boot((*x.T, *y.T), u_over_nm)


def vectorised(x: np.ndarray, y: np.ndarray, reps: int) -> tuple[tuple, tuple]:
    return stats.iqm_with_ci(x, reps=reps, seed=0)[1:], stats.probability_of_improvement_with_ci(x, y, reps=reps, seed=0)[1:]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--reps", type=int, default=2000, help="resamples per interval (klperbench-report's default: 2000)")
    args = p.parse_args()
    if args.rounds < 1 or args.reps < 2:
        p.error(f"--rounds must be >= 1 and --reps >= 2, got {args.rounds} and {args.reps}")
    from machine import cpu_model

    print(f"CPU: {cpu_model()}; {args.rounds} rounds alternated, {args.reps} resamples per interval", flush=True)
    rng = np.random.default_rng(0)
    for shape in ((17, 1), (3, 6)):
        x, y = rng.normal(size=shape), rng.normal(size=shape) + 0.3
        seconds = {"per resample": [], "vectorised": []}
        results = {}
        for _ in range(args.rounds):
            for name, arm in (("per resample", per_resample), ("vectorised", vectorised)):
                start = time.perf_counter()
                results[name] = arm(x, y, args.reps)
                seconds[name].append(time.perf_counter() - start)
        assert results["per resample"] == results["vectorised"], results
        slow, fast = statistics.median(seconds["per resample"]), statistics.median(seconds["vectorised"])
        print(
            f"{shape[0]} runs x {shape[1]} tasks: per resample {slow:.3f} s, vectorised {fast:.4f} s (medians), "
            f"{slow / fast:.0f}x; the same intervals"
        )


if __name__ == "__main__":
    main()
