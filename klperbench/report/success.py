"""The success rate of goal tasks in the report, beside the return: per line its final success rate
(the mean of a run's last `last` evaluations' success rates, as the final return is made), and per
task every pair of lines compared on it.

A success rate lies in [0, 1], so the comparisons' percentages and margins are of the whole range
(compare.comparison with a reference of 1): "+10%" is ten points, and the equivalence test is the
TOST of |X - Y| < 0.1, a margin fixed before the data rather than a fraction of Y's own rate (which
is 0 for a line that never succeeds). Only tasks whose runs report `success_rate` (eval.csv's column,
from `info["is_success"]`) get these rows.
"""

from __future__ import annotations

import numpy as np

from klperbench.report import compare, stats

RATE_RANGE = 1.0  # percentages and the equivalence margin are of this


def successes(run) -> np.ndarray | None:
    """A run's evaluation success rates, or None where its task reports none."""
    rates = [e.get("success_rate") for e in run.evaluations]
    if not rates or any(r is None for r in rates):
        return None
    return np.asarray(rates, dtype=np.float64)


def final_success(run, last: int) -> float | None:
    """The mean of the run's last `last` evaluation success rates; None without success rates."""
    rates = successes(run)
    return None if rates is None else float(rates[-last:].mean())


def with_success(lines: list) -> list:
    """The lines whose every finished run reports success rates."""
    return [l for l in lines if l.finished and all(successes(r) is not None for r in l.finished)]


def success_rows(lines: list, last: int) -> list[dict]:
    """Per line of a goal task: seeds, the final success rate's mean, std (ddof=1) and 95% t-interval."""
    rows = []
    for line in with_success(lines):
        finals = np.array([final_success(r, last) for r in line.finished])
        half = float(compare.mean_half_width(finals)) if finals.size >= 2 else float("nan")
        std = float(finals.std(ddof=1)) if finals.size >= 2 else float("nan")
        rows.append({"task": line.task, "line": line.label, "seeds": finals.size, "mean": float(finals.mean()), "std": std, "half": half})
    return rows


def success_comparisons(lines: list, last: int, pairs) -> list[dict]:
    """Per goal task, X against Y on final success rates: compare.comparison in points of the rate."""
    rows = []
    usable = with_success(lines)
    for task in sorted({l.task for l in usable}):
        by = {l.label: l for l in usable if l.task == task}
        for x, y in pairs(sorted(by)):
            fx = np.array([final_success(r, last) for r in by[x].finished])
            fy = np.array([final_success(r, last) for r in by[y].finished])
            row = {"task": task, "x": x, "y": y, **compare.comparison(fx, fy, baseline_mean=RATE_RANGE)}
            row["p"] = stats.probability_of_improvement(fx[:, None], fy[:, None])
            rows.append(row)
    return rows


def _f(x: float, digits: int = 2) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.{digits}f}"


def success_markdown(rows: list[dict], comparisons: list[dict]) -> str:
    """success.md: the final success rates, then the comparisons."""
    md = ["| task | line | seeds | final success rate (mean ± std) | mean's 95% t-interval |", "|---|---|---|---|---|"]
    for r in rows:
        md.append(
            f"| {r['task']} | {r['line']} | {r['seeds']} | {_f(r['mean'])} ± {_f(r['std'])} | "
            f"[{_f(r['mean'] - r['half'])}, {_f(r['mean'] + r['half'])}] |"
        )
    md += [
        "",
        "| task | X | Y | seeds X / Y | X - Y [Welch 95% CI] | P(X > Y) | detectable at these seeds (80% power) "
        "| equivalence within 0.1: TOST p (seeds per arm to show it) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        tost = c["tost_10pct_p"]
        verdict = "n/a" if not np.isfinite(tost) else f"p = {tost:.3f}, {'shown' if tost < 0.05 else 'not shown'}"
        need = c["seeds_equivalence_10pct"]
        md.append(
            f"| {c['task']} | {c['x']} | {c['y']} | {c['n_x']} / {c['n_y']} | {_f(c['difference'])} "
            f"[{_f(c['ci_low'])}, {_f(c['ci_high'])}] | {c['p']:.2f} | {_f(c['mdd'])} | {verdict} "
            f"({'n/a' if need is None else need}) |"
        )
    return "\n".join(md) + "\n"


SUCCESS = (
    "Goal tasks only. Final success rate: the mean of a run's last {last} evaluations' success rates (the "
    "share of evaluation episodes that end at the goal). X - Y is in points of the rate, with Welch's 95% "
    "t-interval; the equivalence column is the TOST of |X - Y| < 0.1 at 5%, a margin fixed in advance. "
    "The t-intervals assume normal rates and are not clipped: at few seeds a bimodal rate (a seed has "
    "learned the task or not) gives intervals past [0, 1], which say how little these seeds pin down."
)
