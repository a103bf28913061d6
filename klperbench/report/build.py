"""Assemble a report folder from runs: the numbers (statistics.py), the notes on what they cover
(notes.py), the figures (figures.py) and the files (writers.py), built in a temporary folder that
replaces the output folder only when complete.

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
    <path>_<task>.png/.svg     each series and histogram the lines' strategies declare (figures.py)
    ablation_<param>_<task>.png/.svg  final return against N or sigma, when runs differ in those
    rerun_commands.sh         one `rerun` command per line, opening its runs side by side
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

from klperbench.report import normalise
from klperbench.report.collect import DAMAGED, find_runs, group
from klperbench.report.contents import Report, ReportArgumentError
from klperbench.report.folder import check_out, mark
from klperbench.report.provenance import provenance_notes

__all__ = ["Report", "ReportArgumentError", "build"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _progress(items, desc: str):
    """A bar on a terminal; nothing otherwise (the command's last line says what was written)."""
    if sys.stderr.isatty() and len(items) > 1:
        from tqdm import tqdm

        return tqdm(items, desc=desc, leave=False)
    return items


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
    # only now the numbers' and figures' modules (SciPy, matplotlib: seconds to import): a refused command answers without them
    from klperbench.report import figures, notes, preregistered, statistics, success, writers

    out.parent.mkdir(parents=True, exist_ok=True)  # -o <new folder>/report: made, so the rename below stays on one filesystem
    tmp = Path(tempfile.mkdtemp(prefix=".report-", dir=out.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it 0700; a report is for colleagues to read
    report = Report(out, lines, reps, unreadable_configs=unreadable, last=last, baseline=baseline, normalise=normalisation)
    report.damaged_runs = [r.path for r in runs if r.status in DAMAGED]
    notes.completeness(runs, lines, report.notes)
    report.notes += [n for n in (notes.untrained_window_note(runs, last),) if n]
    report.notes += provenance_notes([r for r in runs if r.finished])
    report.notes[1:1] = [f"UNREADABLE: {said}; that run is in no line." for said in unreadable]  # after the count

    report.results = statistics.results_rows(lines, last)
    report.comparisons = statistics.comparison_rows(lines, last, baseline)
    report.success = success.success_rows(lines, last)
    report.success_comparisons = success.success_comparisons(lines, last, lambda labels: statistics.pairs(labels, baseline))
    statistics.aggregate(report, reps, seed)
    if preregistered.applies(runs):  # experiment=claim_klper: its test as the document writes it, first
        report.preregistered = preregistered.outcome(lines)
    for task in _progress(sorted({l.task for l in lines}), "figures"):
        task_lines = [l for l in lines if l.task == task and l.finished]
        if task_lines:
            figures.task_figures(report, task, task_lines, tmp)

    if screenshot:
        figures.viewer_screenshot(report, tmp)
    writers.write_tables(report, tmp)
    writers.write_index(report, tmp)
    mark(tmp)
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)  # the finished report appears at once; a crash leaves no half-written folder
    report.figures = [out / f.name for f in report.figures]
    return report
