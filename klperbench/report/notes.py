"""The report's notes: which runs finished, what is missing or repeated, and CAUTIONs where seeds,
evaluation episodes, evaluations or the budget are too few for the statistics to mean much."""

from __future__ import annotations

from klperbench.recording import table as eval_table
from klperbench.report.collect import Line, SavedRun
from klperbench.report.statistics import FEW_EPISODES, FEW_EVALUATIONS, FEW_SEEDS, SHORT_BUDGET


def untrained_window_note(runs: list[SavedRun], last: int) -> str | None:
    """CAUTION where a finished run's final-return window holds an evaluation made before its first
    update (at or before train.start_steps): the mean then includes the untrained policy."""
    hit = [r for r in runs if r.finished and eval_table.untrained_in_window(r.steps, int(r.config.get("train.start_steps", 0) or 0), last)]
    if not hit:
        return None
    return (
        f"CAUTION: in {len(hit)} of {sum(r.finished for r in runs)} finished runs the final return (the mean of the last {last} "
        f"evaluations) includes an evaluation at or before train.start_steps, of a policy that had not trained yet "
        f"(e.g. {hit[0].path.name}, evaluated at steps {', '.join(map(str, hit[0].steps[-last:]))}); evaluate more often "
        "(train.eval_every) or train longer, or pass a smaller --last."
    )


def completeness(runs: list[SavedRun], lines: list[Line], notes: list[str]) -> None:
    bad = [r for r in runs if not r.finished]
    tasks = len({l.task for l in lines})
    notes.append(
        f"{len(runs) - len(bad)} of {len(runs)} runs finished, in {len(lines)} line{'s' * (len(lines) != 1)} "
        f"({tasks} task{'s' * (tasks != 1)}); {len(bad)} unfinished."
    )
    for r in bad:
        got = r.evaluations[-1]["env_step"] if r.evaluations else 0
        why = f": {r.error}" if r.error else ""
        notes.append(f"INCOMPLETE: {r.path.name} ({r.status}, evaluated up to step {got}{why}); not in any average.")
    for l in lines:
        failed = [r for r in l.runs if r.status == "failed"]
        if failed:
            notes.append(
                f"FAILED: {l.task} / {l.label}: {len(failed)} of {len(l.runs)} runs failed (seeds "
                f"{', '.join(str(r.seed) for r in failed)}); this line's mean, interval and tests are over the "
                f"{len(l.finished)} that finished. The pre-registered test (experiment=claim_klper) scores such a run 0, a "
                "random policy's normalised score, and keeps it in its arm."
            )
        for r in l.repeats:
            kept = next(k for k in l.runs if k.seed == r.seed)
            notes.append(
                f"REPEATED: {l.task} / {l.label}: seed {r.seed} again in {r.path}; a seed counts once per line, "
                f"so only {kept.path} is in its numbers."
            )
    for task in sorted({l.task for l in lines}):
        task_lines = [l for l in lines if l.task == task]
        all_seeds = set().union(*({r.seed for r in l.runs} for l in task_lines))
        for l in task_lines:
            missing = sorted(all_seeds - {r.seed for r in l.finished})
            if missing:
                notes.append(f"MISSING: {task} / {l.label}: seeds {missing} have no finished run.")
    budgets = {}
    for l in lines:
        if "train.total_steps" in l.settings:
            budgets.setdefault((l.task, l.settings.get("buffer.name")), set()).add(l.settings["train.total_steps"])
    if any(len(v) > 1 for v in budgets.values()):
        notes.append("Runs with different budgets (train.total_steps) are shown as separate lines, never averaged together.")
    keys = {k for l in lines for k in l.settings if not k.startswith(("buffer.", "env."))}
    other = sorted(k for k in keys if len({repr(l.settings.get(k)) for l in lines}) > 1)
    if other:
        notes.append(
            f"CAUTION: the lines differ in {', '.join(other)} as well as in their replay strategy: a difference "
            "between two lines that differ in these comes from them too, not from the strategy alone."
        )
    cautions([r for r in runs if r.finished], [l for l in lines if l.finished], notes)


def cautions(runs: list[SavedRun], lines: list[Line], notes: list[str]) -> None:
    """Say where budgets, evaluation episodes or seeds are too few for the statistics to mean much."""
    if not runs:
        return
    seeds = min(len(l.finished) for l in lines)
    if seeds < FEW_SEEDS:
        notes.append(
            f"CAUTION: a line has only {seeds} finished seed(s); below {FEW_SEEDS} per line a percentile bootstrap "
            "interval covers well under 95% (at 3 seeds it is the sample range, about 75%), the std is itself "
            "uncertain by a factor of about 2, and a comparison detects only large differences (comparisons.md)."
        )
    episodes = min(int(r.config.get("train.eval_episodes", FEW_EPISODES)) for r in runs)
    if episodes < FEW_EPISODES:
        notes.append(f"CAUTION: evaluations average only {episodes} episode(s); a final return is then one noisy draw.")
    evaluations = min(len(r.evaluations) for r in runs)
    if evaluations < FEW_EVALUATIONS:
        notes.append(f"CAUTION: a run has only {evaluations} evaluation(s); its curve and area under it rest on that many points.")
    budget = min(int(r.steps[-1]) for r in runs)
    if budget < SHORT_BUDGET:
        notes.append(f"CAUTION: the shortest run trained {budget} steps (the paper: 1,000,000); differences this early need not last.")
