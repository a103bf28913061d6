"""The report's numbers: per task and line the final return and its t-interval and the AUC after the
warm-up (results), each pair's difference with its Welch interval, power and equivalence test
(comparisons, compare.py), and over tasks the IQM of normalised scores and P(X > Y) with stratified
bootstrap intervals (aggregate, stats.py). Nothing here draws or writes."""

from __future__ import annotations

import numpy as np

from klperbench.recording import table as eval_table
from klperbench.report import compare, normalise, stats
from klperbench.report.collect import Line, SavedRun
from klperbench.report.contents import Report


def sample_std(values: np.ndarray) -> float:
    """Standard deviation over seeds with ddof=1 (the sample std); nan for fewer than two values."""
    return float(np.std(values, ddof=1)) if np.size(values) >= 2 else float("nan")


def final_return(run: SavedRun, last: int) -> float:
    """The run's final return: the mean of its last `last` evaluation returns (fewer if it has fewer;
    table.final_return, the definition the sweep's table and status.json use too)."""
    return eval_table.final_return(run.returns, last)


def auc_after_warmup(run: SavedRun) -> float:
    """The area under the evaluation curve from the end of the random warm-up (train.start_steps) on, as
    a mean return: the warm-up's evaluations measure a policy that has not trained."""
    start = int(run.config.get("train.start_steps", 0) or 0)
    keep = run.steps >= start
    if not keep.any():
        return float("nan")
    return stats.area_under_curve(run.steps[keep], run.returns[keep])


def mean_interval(values: np.ndarray) -> tuple[float, float]:
    """The Student t 95% interval of a mean: exact for normal returns at any n >= 2; (nan, nan) below 2."""
    values = np.asarray(values, dtype=np.float64)
    if values.size < 2:
        return float("nan"), float("nan")
    half = float(compare.mean_half_width(values))
    return float(values.mean() - half), float(values.mean() + half)


def results_rows(lines: list[Line], last: int = 3) -> list[dict]:
    rows = []
    for line in lines:
        done = line.finished
        finals = np.array([final_return(r, last) for r in done])
        aucs = np.array([auc_after_warmup(r) for r in done])
        low, high = mean_interval(finals)
        rows.append(
            {
                "task": line.task,
                "line": line.label,
                "seeds": len(done),
                "seed_ids": " ".join(str(r.seed) for r in done),
                "incomplete": len(line.incomplete),
                "final_mean": float(finals.mean()) if finals.size else float("nan"),
                "final_std": sample_std(finals),
                "final_ci_low": low,
                "final_ci_high": high,
                "auc_mean": float(aucs.mean()) if aucs.size else float("nan"),
                "auc_std": sample_std(aucs),
                "steps": int(max(r.steps[-1] for r in done)) if done else 0,
            }
        )
    return rows


def pairs(labels: list[str], baseline: str | None) -> list[tuple[str, str]]:
    """(X, Y) to compare: each line against `baseline`, or every pair once (P(Y > X) = 1 - P(X > Y))."""
    if baseline is not None:
        return [(lab, baseline) for lab in labels if lab != baseline]
    return [(x, y) for i, x in enumerate(labels) for y in labels[i + 1 :]]


def comparison_rows(lines: list[Line], last: int, baseline: str | None) -> list[dict]:
    """Per task, X against Y on final returns (compare.comparison), percentages of Y's mean."""
    rows = []
    for task in sorted({l.task for l in lines}):
        by = {l.label: l for l in lines if l.task == task and len(l.finished)}
        if baseline is not None and baseline not in by:  # not run on this task: nothing to compare against
            continue
        for x, y in pairs(sorted(by), baseline):
            fx = np.array([final_return(r, last) for r in by[x].finished])
            fy = np.array([final_return(r, last) for r in by[y].finished])
            row = {"task": task, "x": x, "y": y, **compare.comparison(fx, fy)}
            row["p"] = stats.probability_of_improvement(fx[:, None], fy[:, None])
            rows.append(row)
    return rows


def score_matrices(lines: list[Line], notes: list[str], last: int = 3, method: str = "fixed") -> tuple[dict[str, np.ndarray], list[str]]:
    """Per strategy line (label across tasks): a (runs, tasks) matrix of normalised final returns
    (final_return, normalise.ranges by `method`), over the tasks every label has and the seeds
    finished on all of those tasks."""
    lines = [l for l in lines if l.finished]
    labels = sorted({l.label for l in lines})
    by = {(l.label, l.task): l for l in lines}
    tasks = sorted({l.task for l in lines if all((lab, l.task) in by for lab in labels)})
    if not tasks:
        return {}, []
    dropped = sorted({l.task for l in lines} - set(tasks))
    if len(labels) < 1:
        return {}, []
    if dropped:
        notes.append(f"Tasks left out of the aggregate (not run by every line): {', '.join(dropped)}.")
    finals = {t: np.concatenate([[final_return(r, last) for r in by[(lab, t)].finished] for lab in labels]) for t in tasks}
    ranges, said = normalise.ranges(method, finals)
    notes += said
    flat = [t for t in tasks if t in ranges and not ranges[t][1] > ranges[t][0]]
    for t in flat:
        notes.append(
            f"No aggregate score for {t}: all {finals[t].size} of its final returns equal {finals[t][0]:.1f}, so "
            "(x - min) / (max - min) is 0/0; it is left out of the IQM and P(X > Y)."
        )
    tasks = [t for t in tasks if t in ranges and t not in flat]
    if not tasks:
        return {}, []
    matrices = {}
    for lab in labels:
        seeds = set.intersection(*[{r.seed for r in by[(lab, t)].finished} for t in tasks])
        if not seeds:
            notes.append(f"{lab}: no seed finished on every aggregated task; left out of the aggregate.")
            continue
        partial = {r.seed for t in tasks for r in by[(lab, t)].finished} - seeds
        if partial:
            notes.append(f"{lab}: seeds {sorted(partial)} did not finish on every task and are left out of the aggregate.")
        m = np.empty((len(seeds), len(tasks)))
        for j, t in enumerate(tasks):
            lo, hi = ranges[t]
            per_seed = {r.seed: final_return(r, last) for r in by[(lab, t)].finished}
            for i, s in enumerate(sorted(seeds)):
                m[i, j] = (per_seed[s] - lo) / (hi - lo)
        matrices[lab] = m
    return matrices, tasks


# Below these, intervals and spreads are computed but say little: stated next to them.
FEW_SEEDS, FEW_EPISODES, FEW_EVALUATIONS, SHORT_BUDGET = 5, 5, 5, 100_000


def trimmed_count(scores: np.ndarray) -> int:
    """How many scores the IQM cuts from each end of the pooled runs x tasks: int(0.25 N)."""
    return int(0.25 * np.size(scores))


def interval_note(m: np.ndarray) -> str:
    """What the IQM and its percentile-bootstrap interval really are at this many runs per task."""
    runs, tasks = m.shape
    notes = []
    if trimmed_count(m) == 0:
        notes.append(f"IQM = mean: {m.size} scores, nothing trimmed")
    if runs <= 3 and tasks == 1:  # every resample all-minimum with probability runs^-runs >= 2.5%
        coverage = 1 - 2 * 0.5**runs
        notes.append(f"interval = the sample range (min, max), which covers the median with probability {coverage:.2f}, not 0.95")
    elif runs < FEW_SEEDS:
        notes.append(f"{runs} runs per task: a percentile bootstrap interval covers less than 95%")
    return "; ".join(notes)


def aggregate(report: Report, reps: int, seed: int) -> None:
    """IQM of every line over the tasks, and P(X > Y) for the report's pairs (`pairs`), with intervals."""
    matrices, agg_tasks = score_matrices(report.lines, report.notes, report.last, report.normalise)
    report.aggregate_tasks = agg_tasks
    single = [lab for lab, m in matrices.items() if m.shape[0] < 2]
    if single:
        report.notes.append(
            f"CAUTION: {', '.join(single)}: one run per task in the aggregate, so no bootstrap interval (n/a) for its IQM or its P(X > Y)."
        )
    for lab, m in matrices.items():
        point, lo, hi = stats.iqm_with_ci(m, reps=reps, seed=seed)
        report.aggregate.append(
            {
                "line": lab,
                "runs": m.shape[0],
                "tasks": m.shape[1],
                "iqm": point,
                "ci_low": lo,
                "ci_high": hi,
                "mean": float(m.mean()),
                "note": interval_note(m),
            }
        )
    chosen = pairs(sorted(matrices), report.baseline) if report.baseline is None or report.baseline in matrices else []
    for x, y in chosen:
        p, lo, hi = stats.probability_of_improvement_with_ci(matrices[x], matrices[y], reps=reps, seed=seed)
        ex, ey = matrices[x].mean(1), matrices[y].mean(1)  # per seed: the mean normalised score over the tasks
        c = compare.comparison(ex, ey)  # the difference, its interval and its power, in mean normalised score
        report.improvement.append(
            {
                "x": x,
                "y": y,
                "p": p,
                "ci_low": lo,
                "ci_high": hi,
                "tasks": len(agg_tasks),
                "difference": c["difference"],
                "difference_low": c["ci_low"],
                "difference_high": c["ci_high"],
                "welch_p": compare.welch_p_value(ex, ey),
                "mdd": c["mdd"],
                "seeds_10pct": c["seeds_10pct"],
                "seeds_20pct": c["seeds_20pct"],
            }
        )
    for row, adjusted in zip(report.improvement, compare.holm([r["welch_p"] for r in report.improvement])):
        row["holm_p"] = adjusted
