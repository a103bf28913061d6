"""The pre-registered test of docs/preregistration.md, computed as the document writes it, for a report
over the runs of `experiment=claim_klper` (every run's saved overrides name it).

    endpoint    per seed and arm: the mean over the six tasks of (final - random) / (reference - random),
                the package's stored scores (normalise.reference_scores), final = the mean of the last 3
                evaluations
    failed run  a run whose training failed (status "failed": diverged, or any error of its own) is
                scored 0 on its task, a uniform-random policy's score, and counted; it is never left out
    pending     a run that is neither finished nor failed (running, preempted, killed, unreadable) or a
                planned run that is missing: the test is not computed until it is resumed or rerun
    tests       X - Y with X = KLPER and Y each of PER, LAP, uniform (this direction, whatever --baseline
                says): Welch's two-sided t-test, Holm-Bonferroni over the three at a familywise 5%; and the
                TOST at 5% within +-MARGIN normalised units, a margin fixed before the data
    decision    KLPER's claim holds when all three Holm-adjusted tests reject with X - Y > 0; a rejection
                with X - Y < 0 says KLPER is worse than that comparator; TOST p < 0.05 says no difference
                larger than MARGIN; anything else is inconclusive
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from klperbench.recording import table as eval_table
from klperbench.report import compare, normalise
from klperbench.report.collect import Line, SavedRun

EXPERIMENT = "experiment=claim_klper"
TREATMENT, COMPARATORS = "td3 klper", ("td3 per", "td3 lap", "td3 uniform")
TASKS = ("halfcheetah", "hopper", "inverted_pendulum", "lunarlander", "reacher", "walker2d")
SEEDS = tuple(range(10))
ALPHA = 0.05
MARGIN = 0.1  # normalised units of the endpoint (absolute, not a fraction of any arm's mean)
FAILED_SCORE = 0.0  # a failed run's normalised score: the random policy's
LAST = 3  # the final return: the mean of the last 3 evaluations


def applies(runs: list[SavedRun]) -> bool:
    """Whether these are the pre-registered experiment's runs: each one's saved overrides name it."""
    return bool(runs) and all(EXPERIMENT in r.overrides for r in runs)


@dataclass
class Arm:
    """One arm's endpoint per seed, and which of its runs were scored by the failed-run rule."""

    label: str
    endpoint: np.ndarray = field(default_factory=lambda: np.zeros(0))
    failed: list[str] = field(default_factory=list)  # "task seed N: why"


@dataclass
class Outcome:
    """The test's rows (one per comparator), the decision, the arms, and why it was not computed."""

    rows: list[dict] = field(default_factory=list)
    decision: str = ""
    arms: dict[str, Arm] = field(default_factory=dict)
    not_computed: list[str] = field(default_factory=list)


def run_score(run: SavedRun, task: str) -> float:
    """A finished run's normalised final return; a failed run's FAILED_SCORE."""
    if run.status == "failed":
        return FAILED_SCORE
    scores = normalise.reference_scores()[task]
    return (eval_table.final_return(run.returns, LAST) - scores["random"]) / (scores["reference"] - scores["random"])


def arm_of(lines: list[Line], label: str, missing: list[str]) -> Arm:
    """The arm's endpoint over SEEDS; every planned run that is neither finished nor failed goes to `missing`."""
    arm, scores = Arm(label), np.zeros((len(SEEDS), len(TASKS)))
    by = {l.task: {r.seed: r for r in l.runs} for l in lines if l.label == label}
    for j, task in enumerate(TASKS):
        for i, seed in enumerate(SEEDS):
            run = by.get(task, {}).get(seed)
            if run is None or not (run.finished or run.status == "failed"):
                missing.append(f"{label} / {task} / seed {seed}: " + ("no run" if run is None else run.status))
                continue
            scores[i, j] = run_score(run, task)
            if run.status == "failed":
                arm.failed.append(f"{task} seed {seed}" + (f" ({run.error})" if run.error else ""))
    arm.endpoint = scores.mean(1)
    return arm


def outcome(lines: list[Line]) -> Outcome:
    """The pre-registered test over these lines (the module doc), or why it cannot be computed yet."""
    out, missing = Outcome(), []
    out.arms = {label: arm_of(lines, label, missing) for label in (TREATMENT, *COMPARATORS)}
    if missing:
        out.not_computed = missing
        return out
    x = out.arms[TREATMENT].endpoint
    for label in COMPARATORS:
        y = out.arms[label].endpoint
        d, low, high = compare.welch_difference(x, y)
        out.rows.append(
            {
                "x": TREATMENT,
                "y": label,
                "difference": d,
                "ci_low": low,
                "ci_high": high,
                "welch_p": compare.welch_p_value(x, y),
                "tost_p": compare.tost_p_value(x, y, MARGIN),
            }
        )
    for row, adjusted in zip(out.rows, compare.holm([r["welch_p"] for r in out.rows])):
        row["holm_p"] = adjusted
        row["verdict"] = verdict(row)
    out.decision = decision(out.rows)
    return out


def verdict(row: dict) -> str:
    """One comparison's reading under the document's rule."""
    if row["holm_p"] < ALPHA:
        return "KLPER higher" if row["difference"] > 0 else "KLPER lower"
    if row["tost_p"] < ALPHA:
        return f"no difference larger than {MARGIN:g} (equivalent)"
    return "inconclusive"


def decision(rows: list[dict]) -> str:
    """The claim's decision: supported only when KLPER is higher than all three comparators."""
    if all(r["verdict"] == "KLPER higher" for r in rows):
        return "KLPER's claim is supported: its endpoint is higher than each of PER's, LAP's and uniform's (Holm, familywise 5%)."
    lower = [r["y"] for r in rows if r["verdict"] == "KLPER lower"]
    said = f" KLPER is lower than {', '.join(lower)}." if lower else ""
    return f"KLPER's claim is not supported: it needs KLPER higher than all three comparators.{said}"


def failed_line(arm: Arm) -> str:
    """The failed-run rule's outcome for one arm, in one line."""
    runs = len(SEEDS) * len(TASKS)
    if not arm.failed:
        return f"{arm.label}: {runs} of {runs} runs finished; none scored by the failed-run rule."
    return (
        f"{arm.label}: {runs - len(arm.failed)} of {runs} runs finished, {len(arm.failed)} failed and scored "
        f"{FAILED_SCORE:g} (a random policy's) by the pre-registered rule: {'; '.join(arm.failed)}."
    )


def per_task_margin() -> list[tuple[str, float, float]]:
    """(task, MARGIN in that task's returns if every task moved by it, and if that task alone carried it):
    MARGIN x (reference - random) and len(TASKS) x MARGIN x (reference - random)."""
    table = normalise.reference_scores()
    out = []
    for task in TASKS:
        width = table[task]["reference"] - table[task]["random"]
        out.append((task, MARGIN * width, len(TASKS) * MARGIN * width))
    return out
