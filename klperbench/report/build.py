"""Assemble a report folder from runs: tables, aggregate statistics, figures and an index page.

Output (self-contained; paths inside are relative):
    index.md, index.html      everything below, with the figures inline
    results.md, results.csv   per task and line: seeds, final return (the mean of the last k evaluations)
                               mean +- std with its t-interval, AUC after the warm-up mean +- std
    provenance.md             per line: its precision, klperbench / torch / plugin versions, machines
    comparisons.md, .csv      per task, every pair of lines (or each against --baseline): the difference
                               of means with its Welch interval, Hedges' g, P(X > Y), and the power the
                               seeds give (minimum detectable difference, seeds for 10% and 20%), and
                               the TOST within 10% of Y with the seeds it needs
    aggregate.md, aggregate.csv  IQM of normalised final returns with 95% stratified-bootstrap CIs, and
                               P(X > Y) for the same pairs with its interval
    curves_<task>.png/.svg     learning curves, mean with its 95% t-interval over seeds (paper Figs. 1, 3)
    kl_<task>.png/.svg         KL of the trained batches (paper Figs. 2, 4)
    offpolicy_<task>.png/.svg  the off-policy measure of the trained batches, beside the KL
    ablation_<param>_<task>.png/.svg  final return against N or sigma, when runs differ in those
    rerun_commands.sh         one `rerun` command per line, opening its runs side by side
"""

from __future__ import annotations

import csv
import html
import logging
import os
import re
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from klperbench.errors import RecordingError
from klperbench.recording import table as eval_table
from klperbench.recording.read import read_recording
from klperbench.report import compare, normalise, plots, stats, success, viewer
from klperbench.report.collect import DAMAGED, Line, SavedRun, find_runs, group, label_of
from klperbench.report.folder import check_out, mark
from klperbench.report.provenance import line_provenance, provenance_notes

log = logging.getLogger("klperbench.report")


@dataclass
class Report:
    out: Path
    lines: list[Line]
    reps: int = 2000
    notes: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    results: list[dict] = field(default_factory=list)
    aggregate: list[dict] = field(default_factory=list)
    improvement: list[dict] = field(default_factory=list)
    comparisons: list[dict] = field(default_factory=list)
    success: list[dict] = field(default_factory=list)  # goal tasks: final success rates (report/success.py)
    success_comparisons: list[dict] = field(default_factory=list)
    last: int = 3  # the final return is the mean of a run's last `last` evaluations
    baseline: str | None = None  # compare every line with this one, not every pair
    normalise: str = "fixed"  # the aggregate's per-task scale (normalise.METHODS)
    aggregate_tasks: list[str] = field(default_factory=list)
    screenshot: tuple[Path, str] | None = None  # (png, run name)
    unreadable_recordings: set[Path] = field(default_factory=set)  # left out of curves, screenshot, commands
    unreadable_configs: list[str] = field(default_factory=list)  # runs in no line, each said with its file
    damaged_runs: list[Path] = field(default_factory=list)  # an unreadable eval.csv or status.json: INCOMPLETE

    def viewable(self, run: SavedRun) -> bool:
        """Whether `run` has a recording that the report could read (or has not tried to yet)."""
        return run.recording.exists() and run.recording not in self.unreadable_recordings

    @property
    def damaged(self) -> int:
        """How many files the report could not read (each named in its notes): the command exits 1 if any."""
        return len(self.unreadable_configs) + len(self.damaged_runs) + len(self.unreadable_recordings)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def _progress(items, desc: str):
    """A bar on a terminal; nothing otherwise (the command's last line says what was written)."""
    if sys.stderr.isatty() and len(items) > 1:
        from tqdm import tqdm

        return tqdm(items, desc=desc, leave=False)
    return items


def sample_std(values: np.ndarray) -> float:
    """Standard deviation over seeds with ddof=1 (the sample std); nan for fewer than two values."""
    return float(np.std(values, ddof=1)) if np.size(values) >= 2 else float("nan")


class ReportArgumentError(ValueError):
    """A report option that does not fit the runs (an unknown --baseline): exit 2, nothing written."""


def final_return(run: SavedRun, last: int) -> float:
    """The run's final return: the mean of its last `last` evaluation returns (fewer if it has fewer;
    table.final_return, the definition the sweep's table and status.json use too)."""
    return eval_table.final_return(run.returns, last)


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


DIAGNOSTICS = (
    "kl/trained_batch",
    "offpolicy/trained_batch",
    "klper/offpolicy/selected",
    "klper/offpolicy/median",
    "klper/age/selected",
    "klper/age/median",
    "klper/warmup/selected",
    "klper/warmup/median",
)


def diagnostic_curves(line: Line, edges: np.ndarray, report: Report) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """The per-update diagnostics of each finished run (each recording read once), binned on the
    evaluation grid. A recording that cannot be read is left out, said in the report's notes."""
    curves: dict[str, list] = {name: [] for name in DIAGNOSTICS}
    for r in line.finished:
        if not report.viewable(r):
            continue
        try:
            scalars = read_recording(r.recording).scalars
        except RecordingError as e:  # its returns (eval.csv) still count; its KL curves cannot be drawn
            report.unreadable_recordings.add(r.recording)
            report.notes.append(
                f"UNREADABLE: {e}; this run's KL and off-policy curves, viewer command and "
                "screenshot are left out (its returns are from eval.csv)."
            )
            continue
        for name in DIAGNOSTICS:
            series = scalars.get(name)
            if series is not None and series[0].size:
                curves[name].append(plots.binned(series[0], series[1], edges))
    return curves


def build(
    paths: list[Path],
    out: Path,
    reps: int = 2000,
    seed: int = 0,
    screenshot: bool = False,
    last: int = 3,
    baseline: str | None = None,
    normalisation: str = "fixed",
) -> Report:
    unreadable: list[str] = []
    runs = find_runs(paths, unreadable)
    if not runs:
        why = f": {unreadable[0]}" if unreadable else ""
        raise FileNotFoundError(f"no run directories (with .hydra/config.yaml) that can be read under {', '.join(map(str, paths))}{why}")
    check_out(out, [r.path for r in runs])  # before anything is written: -o must not name the runs' own folder
    lines = group(runs)
    if normalisation not in normalise.METHODS:
        raise ReportArgumentError(f"--normalise {normalisation!r} is not a method; choose one of {', '.join(normalise.METHODS)}")
    labels = sorted({l.label for l in lines})
    if baseline is not None and baseline not in labels:
        raise ReportArgumentError(f"--baseline {baseline!r} is not a line of these runs; the lines are: {', '.join(labels)}")
    out.parent.mkdir(parents=True, exist_ok=True)  # -o <new folder>/report: made, so the rename below stays on one filesystem
    tmp = Path(tempfile.mkdtemp(prefix=".report-", dir=out.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it 0700; a report is for colleagues to read
    report = Report(out, lines, reps, unreadable_configs=unreadable, last=last, baseline=baseline, normalise=normalisation)
    report.damaged_runs = [r.path for r in runs if r.status in DAMAGED]
    _notes_on_completeness(runs, lines, report.notes)
    report.notes += [n for n in (untrained_window_note(runs, last),) if n]
    report.notes += provenance_notes([r for r in runs if r.finished])
    report.notes[1:1] = [f"UNREADABLE: {said}; that run is in no line." for said in unreadable]  # after the count

    report.results = results_rows(lines, last)
    report.comparisons = comparison_rows(lines, last, baseline)
    report.success = success.success_rows(lines, last)
    report.success_comparisons = success.success_comparisons(lines, last, lambda labels: pairs(labels, baseline))
    _aggregate(report, reps, seed)
    for task in _progress(sorted({l.task for l in lines}), "figures"):
        task_lines = [l for l in lines if l.task == task and l.finished]
        if task_lines:
            _task_figures(report, task, task_lines, tmp)

    if screenshot:
        _viewer_screenshot(report, tmp)
    _write_tables(report, tmp)
    _write_index(report, tmp)
    mark(tmp)
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)  # the finished report appears at once; a crash leaves no half-written folder
    report.figures = [out / f.name for f in report.figures]
    return report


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


def _aggregate(report: Report, reps: int, seed: int) -> None:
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


def _task_figures(report: Report, task: str, task_lines: list[Line], tmp: Path) -> None:
    """Learning curves, the KL of the trained batches and the off-policy measure beside it, ablations."""
    series = {l.label: [(r.steps, r.returns) for r in l.finished] for l in task_lines}
    fig = plots.curve_figure(task, series, "evaluation return", f"{task}: learning curves")
    report.figures += plots.save(fig, tmp, f"curves_{_slug(task)}")
    rates = {l.label: [(r.steps, success.successes(r)) for r in l.finished] for l in success.with_success(task_lines)}
    if rates:
        fig = plots.curve_figure(task, rates, "evaluation success rate", f"{task}: success rate")
        fig.axes[0].set_ylim(-0.05, 1.05)  # the rate's range; a t-band at few seeds reaches past it
        report.figures += plots.save(fig, tmp, f"success_{_slug(task)}")
    edges = np.unique(np.concatenate([[0], *[r.steps for l in task_lines for r in l.finished]]))
    diagnostics = {l.label: diagnostic_curves(l, edges, report) for l in task_lines}
    kl = {label: d["kl/trained_batch"] for label, d in diagnostics.items()}
    if any(kl.values()):
        fig = plots.curve_figure(task, kl, "KL of the trained batch", f"{task}: KL score of the trained batches (binned per evaluation)")
        report.figures += plots.save(fig, tmp, f"kl_{_slug(task)}")
    offpolicy = {label: d["offpolicy/trained_batch"] for label, d in diagnostics.items()}
    if any(offpolicy.values()):  # beside the KL: a measure that grows with the mismatch (docs/strategies.md)
        fig = plots.curve_figure(
            task,
            offpolicy,
            "mean A_dot^2 / exploration variance",
            f"{task}: off-policy measure of the trained batches (1: on-policy; binned per evaluation)",
        )
        report.figures += plots.save(fig, tmp, f"offpolicy_{_slug(task)}")
    # KLPER-family lines: was the trained candidate more or less off-policy than a typical one, and what
    # else the choice reflects (the confounds docs/strategies.md names): its rows' age and warm-up share
    for key, stem, combine, ylabel, title, level in CHOICE_FIGURES:
        curves = {label: combine(d[f"{key}/selected"], d[f"{key}/median"]) for label, d in diagnostics.items()}
        if any(curves.values()):
            fig = plots.curve_figure(task, curves, ylabel, f"{task}: {title}")
            fig.axes[0].axhline(level, color="grey", linewidth=0.8, linestyle="--")
            report.figures += plots.save(fig, tmp, f"{stem}_{_slug(task)}")
    for param in ("buffer.n_candidates", "buffer.sigma"):
        _ablation(report, task_lines, task, param, tmp)


def _paired(selected: list, median: list, op) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for (s_steps, s_vals), (m_steps, m_vals) in zip(selected, median):
        common, i, j = np.intersect1d(s_steps, m_steps, return_indices=True)
        if common.size:
            out.append((common, op(s_vals[i], m_vals[j])))
    return out


def choice_ratio(selected: list, median: list) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per run, a binned measure of the chosen candidate over the candidates' median, on common bins."""
    return _paired(selected, median, np.divide)


def choice_difference(selected: list, median: list) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per run, a binned measure of the chosen candidate minus the candidates' median (for fractions,
    whose median can be 0)."""
    return _paired(selected, median, np.subtract)


# (recorded key, figure stem, chosen against median, y label, title, the level of "no difference")
CHOICE_FIGURES = (
    (
        "klper/offpolicy",
        "klper_choice",
        choice_ratio,
        "off-policy measure: chosen / median candidate",
        "chosen candidate / median of the N (below 1: less off-policy)",
        1.0,
    ),
    (
        "klper/age",
        "klper_age",
        choice_ratio,
        "mean age of the rows: chosen / median candidate",
        "age of the chosen candidate / median of the N (below 1: newer data)",
        1.0,
    ),
    (
        "klper/warmup",
        "klper_warmup",
        choice_difference,
        "warm-up fraction: chosen - median candidate",
        "random-action (warm-up) rows, chosen candidate minus the median (below 0: fewer)",
        0.0,
    ),
)


def _viewer_screenshot(report: Report, out: Path) -> None:
    """viewer.png: one run's recording in the Rerun web viewer (a KLPER run if there is one)."""
    why = viewer.available()
    if why:
        report.notes.append(f"No viewer screenshot: {why}.")
        return
    runs = [r for l in report.lines for r in l.finished if report.viewable(r)]
    if not runs:
        return
    run = next((r for r in runs if str(r.config.get("buffer.name", "")).startswith("klper")), runs[0])
    log.info("viewer screenshot of %s (about a minute)", run.path.name)
    try:
        viewer.screenshot([run.recording], out / "viewer.png")
        report.screenshot = (out / "viewer.png", run.path.name)
    except Exception as e:  # a report without the picture beats no report
        report.notes.append(f"No viewer screenshot: {type(e).__name__}: {e}")


def _ablation(report: Report, task_lines: list[Line], task: str, param: str, out: Path) -> None:
    values = {l.settings[param] for l in task_lines if l.settings.get(param) is not None}
    if len(values) < 2:
        return
    points: dict[str, dict[float, list[float]]] = {}
    for l in task_lines:
        if l.settings.get(param) is None:
            continue
        rest = {k: v for k, v in l.settings.items() if k != param}
        points.setdefault(label_of(rest), {})[float(l.settings[param])] = [r.returns[-1] for r in l.finished]
    fig = plots.ablation_figure(task, param, points)
    report.figures += plots.save(fig, out, f"ablation_{param.split('.')[-1]}_{_slug(task)}")


def _notes_on_completeness(runs: list[SavedRun], lines: list[Line], notes: list[str]) -> None:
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
    _cautions([r for r in runs if r.finished], [l for l in lines if l.finished], notes)


# Below these, intervals and spreads are computed but say little: stated next to them.
FEW_SEEDS, FEW_EPISODES, FEW_EVALUATIONS, SHORT_BUDGET = 5, 5, 5, 100_000


def _cautions(runs: list[SavedRun], lines: list[Line], notes: list[str]) -> None:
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


def _fmt(x: float, digits: int = 1) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.{digits}f}"


def _interval(row: dict) -> str:
    """'[low, high]' of a bootstrap interval, '[n/a]' where there is none (one run)."""
    if np.isnan(row["ci_low"]):
        return "[n/a]"
    return f"[{row['ci_low']:.3f}, {row['ci_high']:.3f}]"


def _write_tables(report: Report, out: Path) -> None:
    """results.csv/.md (a row per task and line), provenance.md, the comparisons, aggregate.md/.csv."""
    _write_results(report, out)
    prov = ["| task | line | precision | versions | machine |", "|---|---|---|---|---|"]
    prov += [f"| {r['task']} | {r['line']} | {r['precision']} | {r['versions']} | {r['machine']} |" for r in line_provenance(report.lines)]
    (out / "provenance.md").write_text("\n".join(prov) + "\n")
    _write_comparisons(report, out)
    if report.success:
        (out / "success.md").write_text(success.success_markdown(report.success, report.success_comparisons))
    _write_aggregate_md(report, out)
    _write_aggregate_csv(report, out)


def _write_results(report: Report, out: Path) -> None:
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(report.results[0]))
        w.writeheader()
        w.writerows(report.results)
    md = [
        "| task | line | seeds | final return (mean ± std) | mean's 95% t-interval | AUC after warm-up (mean ± std) | steps | incomplete |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in report.results:
        md.append(
            f"| {r['task']} | {r['line']} | {r['seeds']} | {_fmt(r['final_mean'])} ± {_fmt(r['final_std'])} | "
            f"[{_fmt(r['final_ci_low'])}, {_fmt(r['final_ci_high'])}] | "
            f"{_fmt(r['auc_mean'])} ± {_fmt(r['auc_std'])} | {r['steps']} | {r['incomplete']} |"
        )
    (out / "results.md").write_text("\n".join(md) + "\n")


def _write_aggregate_md(report: Report, out: Path) -> None:
    agg = ["| line | runs x tasks | IQM [95% CI] | mean | what the interval is |", "|---|---|---|---|---|"]
    for a in report.aggregate:
        agg.append(f"| {a['line']} | {a['runs']} x {a['tasks']} | {a['iqm']:.3f} {_interval(a)} | {a['mean']:.3f} | {a['note'] or '-'} |")
    if report.improvement:
        agg += [
            "",
            "| X | Y | tasks | P(X > Y) [95% CI] | X - Y, mean normalised score [Welch 95% CI] | Welch p | Holm p "
            "| detectable at these seeds (80% power) | seeds per arm for 10% / 20% of Y |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for p in report.improvement:
            agg.append(
                f"| {p['x']} | {p['y']} | {p['tasks']} | {p['p']:.3f} {_interval(p)} | {_fmt(p['difference'], 3)} "
                f"[{_fmt(p['difference_low'], 3)}, {_fmt(p['difference_high'], 3)}] | {_fmt(p['welch_p'], 4)} | {_fmt(p['holm_p'], 4)} "
                f"| {_fmt(p['mdd'], 3)} | {_seeds(p['seeds_10pct'])} / {_seeds(p['seeds_20pct'])} |"
            )
    (out / "aggregate.md").write_text("\n".join(agg) + "\n")


def _write_aggregate_csv(report: Report, out: Path) -> None:
    with open(out / "aggregate.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["kind", "x", "y", "runs", "tasks", "estimate", "ci_low", "ci_high"])
        for a in report.aggregate:
            w.writerow(["iqm", a["line"], "", a["runs"], a["tasks"], a["iqm"], a["ci_low"], a["ci_high"]])
        for p in report.improvement:
            w.writerow(["probability_of_improvement", p["x"], p["y"], "", p["tasks"], p["p"], p["ci_low"], p["ci_high"]])
            w.writerow(
                [
                    "difference_of_mean_normalised_score",
                    p["x"],
                    p["y"],
                    "",
                    p["tasks"],
                    p["difference"],
                    p["difference_low"],
                    p["difference_high"],
                ]
            )


def _seeds(n: int | None) -> str:
    return "n/a (needs 2 seeds a side for a spread)" if n is None else str(n)


def _write_comparisons(report: Report, out: Path) -> None:
    rows = report.comparisons
    md = [
        "| task | X | Y | seeds X / Y | X - Y [Welch 95% CI] | % of Y | Hedges' g | P(X > Y) | detectable at these seeds "
        "(80% power) | seeds per arm for 10% / 20% of Y | equivalence within 10% of Y: TOST p (seeds per arm to show it) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in rows:
        ref = c["reference_mean"]
        pct = "n/a" if not ref > 0 else f"{100 * c['difference'] / ref:+.1f}%"
        md.append(
            f"| {c['task']} | {c['x']} | {c['y']} | {c['n_x']} / {c['n_y']} | {_fmt(c['difference'])} "
            f"[{_fmt(c['ci_low'])}, {_fmt(c['ci_high'])}] | {pct} | {_fmt(c['hedges_g'], 2)} | {c['p']:.2f} | "
            f"{_fmt(c['mdd'])} | {_seeds(c['seeds_10pct'])} / {_seeds(c['seeds_20pct'])} | {_equivalence(c)} |"
        )
    (out / "comparisons.md").write_text("\n".join(md) + "\n" if rows else "No two lines share a task: nothing to compare.\n")
    fields = [
        "task",
        "x",
        "y",
        "n_x",
        "n_y",
        "difference",
        "ci_low",
        "ci_high",
        "hedges_g",
        "p",
        "mdd",
        "pooled_std",
        "seeds_10pct",
        "seeds_20pct",
        "tost_10pct_p",
        "seeds_equivalence_10pct",
        "reference_mean",
    ]
    with open(out / "comparisons.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows({k: c[k] for k in fields} for c in rows)


def _equivalence(c: dict) -> str:
    """'p = 0.087, not shown (17)': the TOST within +-10% of Y's mean and the seeds it would need."""
    if not np.isfinite(c["tost_10pct_p"]):
        return "n/a"
    verdict = "shown" if c["tost_10pct_p"] < 0.05 else "not shown"
    return f"p = {c['tost_10pct_p']:.3f}, {verdict} ({_seeds(c['seeds_equivalence_10pct'])})"


COMPARISONS = (
    "Each row compares the final returns of two lines on one task: the difference of their means with "
    "Welch's 95% t-interval (exact for normal returns at any seeds; an interval that holds 0 does not show "
    "the lines equal, only that these seeds cannot tell them apart), Hedges' g (the difference in pooled "
    "standard deviations), P(X > Y) (Mann-Whitney), the smallest difference a two-sided Welch test at 5% "
    "detects with 80% power at these seeds, and the seeds per arm that would detect a difference of 10% or "
    "20% of Y's mean, both from the pooled spread of these runs (itself uncertain at few seeds). The last "
    "column is the test for 'no difference': the TOST of |X - Y| < 10% of Y's mean at 5% (two one-sided "
    "Welch tests; 'not shown' says the seeds cannot tell, not that the lines differ) and the seeds per arm "
    "it needs for 80% power when the true difference is 0. {which}"
)


def _rerun_commands(report: Report) -> list[tuple[str, str]]:
    """One `rerun` command per line, its recordings named relative to the report folder."""
    import shlex

    by_label: dict[str, list[str]] = {}
    for l in report.lines:
        by_label.setdefault(l.label, []).extend(
            os.path.relpath(r.recording, report.out.resolve()) for r in l.finished if report.viewable(r)
        )
    return [(lab, "rerun " + " ".join(shlex.quote(p) for p in paths)) for lab, paths in by_label.items() if paths]


NORMALISATION = (
    "Final return: the mean of a run's last {last} evaluations. "
    "Spreads (±) are sample standard deviations over seeds (ddof=1); n/a for one seed; "
    "the curves' shading is the 95% t-interval of the mean over seeds. {scale} IQM: interquartile mean "
    "over runs x tasks; intervals: 95% stratified bootstrap (percentile), {reps} resamples. "
    "P(X > Y): probability that a run of X beats a run of Y on the same task (Mann-Whitney), averaged over tasks. "
    "An IQM over fewer than 4 scores trims nothing and is the mean; the last column says so, and what the interval covers. "
    "X - Y: the difference of each seed's mean normalised score over the tasks, with Welch's interval and "
    "p-value; Holm p: adjusted over this table's comparisons (familywise 5% where below 0.05). "
    "Detectable: the difference a two-sided 5% t-test finds with 80% power at these seeds, from the pooled "
    "spread of the per-seed scores (normal errors, that spread taken as known); seeds per arm for a "
    "difference of 10% and 20% of Y's mean normalised score, on the same assumptions."
)


def _write_index(report: Report, out: Path) -> None:
    """index.md and index.html: the same sections (a heading, its intro, its table file), the figures,
    the viewer's screenshot and the commands that open each line in the Rerun viewer."""
    commands = _rerun_commands(report)
    (out / "rerun_commands.sh").write_text(
        "#!/bin/sh\n# Open each line's runs side by side in the Rerun viewer; paths are relative to this folder.\n"
        'cd "$(dirname "$0")" || exit 1\n' + "".join(f"# {lab}\n{cmd}\n" for lab, cmd in commands)
    )
    methods = NORMALISATION.format(reps=report.reps, last=report.last, scale=normalise.describe(report.normalise, report.aggregate_tasks))
    which = f"Every line against {report.baseline}." if report.baseline else "Every pair of lines once (P(Y > X) = 1 - P(X > Y))."
    sections = [
        ("Results per task", None, "results.md"),
        ("What each line was trained with", None, "provenance.md"),
        ("Comparisons", COMPARISONS.format(which=which), "comparisons.md"),
        *([("Success rates", success.SUCCESS.format(last=report.last), "success.md")] if report.success else []),
        ("Aggregate", methods, "aggregate.md"),
    ]
    figs = [f for f in report.figures if f.suffix == ".png"]
    (out / "index.md").write_text(_index_md(report, out, sections, figs, commands))
    (out / "index.html").write_text(_index_html(report, out, sections, figs, commands))


def _index_md(report: Report, out: Path, sections: list, figs: list[Path], commands: list) -> str:
    md = ["# klperbench report", ""]
    if report.notes:
        md += ["## Completeness", ""] + [f"- {n}" for n in report.notes] + [""]
    for title, intro, table in sections:
        md += [f"## {title}", ""] + ([intro, ""] if intro else []) + [(out / table).read_text()]
    md += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs]
    if report.screenshot:
        md += ["", f"### The Rerun viewer on {report.screenshot[1]}", "", "![viewer](viewer.png)"]
    md += ["", "## Open in the Rerun viewer", "", "```sh"] + [f"# {lab}\n{cmd}" for lab, cmd in commands] + ["```", ""]
    return "\n".join(md)


def _index_html(report: Report, out: Path, sections: list, figs: list[Path], commands: list) -> str:
    body = ["<h1>klperbench report</h1>"]
    if report.notes:
        body += ["<h2>Completeness</h2><ul>"] + [f"<li>{html.escape(n)}</li>" for n in report.notes] + ["</ul>"]
    for title, intro, table in sections:
        body += [f"<h2>{title}</h2>"] + ([f"<p>{html.escape(intro)}</p>"] if intro else []) + [_md_table_html(out / table)]
    body += ["<h2>Figures</h2>"]
    body += [f'<figure><img src="{f.name}" alt="{f.stem}"><figcaption>{f.stem}</figcaption></figure>' for f in figs]
    if report.screenshot:
        body.append(
            f'<figure><img src="viewer.png" alt="Rerun viewer"><figcaption>The Rerun web viewer on '
            f"{html.escape(report.screenshot[1])} (its stored layout)</figcaption></figure>"
        )
    body += ["<h2>Open in the Rerun viewer</h2>"] + [f"<p>{html.escape(lab)}</p><pre>{html.escape(cmd)}</pre>" for lab, cmd in commands]
    return (
        "<!doctype html><html><head><meta charset='utf-8'><title>klperbench report</title>"
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:3px 6px}img{max-width:100%}</style></head><body>" + "\n".join(body) + "</body></html>"
    )


def _md_table_html(path: Path) -> str:
    rows, out = path.read_text().strip().splitlines(), []
    for block in "\n".join(rows).split("\n\n"):
        lines = [l for l in block.splitlines() if l.strip()]
        if not lines:
            continue
        cells = [[c.strip() for c in l.strip("|").split("|")] for l in lines if not set(l) <= set("|-")]
        head, *rest = cells
        out.append(
            "<table><tr>"
            + "".join(f"<th>{html.escape(c)}</th>" for c in head)
            + "</tr>"
            + "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rest)
            + "</table>"
        )
    return "\n".join(out)
