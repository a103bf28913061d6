"""The report's figures, per task, each as PNG and SVG with its seed spread:

    curves_<task>       evaluation return (the paper's Figs. 1 and 3); success_<task> on goal tasks
    kl_<task>           the KL of the trained batches (Figs. 2 and 4), which every run records
    offpolicy_<task>    the off-policy measure of the trained batches, beside the KL
    <path>_<task>       every Series and Histogram the strategies of the task's lines declare
                        (`Strategy.diagnostics`, plugins' too): klper_offpolicy, klper_age, per, ...
    ablation_<param>_<task>  final return against N or sigma, where lines differ in those

A declaration names what the report draws, so a strategy's own numbers reach its report with no
name of it here (replay/base.py: Series, Histogram).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from klperbench import capabilities, registry
from klperbench.errors import RecordingError
from klperbench.recording.read import read_recording
from klperbench.report import plots, success, viewer
from klperbench.report.collect import Line, label_of
from klperbench.report.contents import Report, slug

log = logging.getLogger("klperbench.report")

# Recorded for every strategy by the RL step (rl.diagnostics_of): (key, stem, y label, title).
TRAINED_BATCH = (
    ("kl/trained_batch", "kl", "KL of the trained batch", "KL score of the trained batches (binned per evaluation)"),
    (
        "offpolicy/trained_batch",
        "offpolicy",
        "mean A_dot^2 / exploration variance",
        "off-policy measure of the trained batches (1: on-policy; binned per evaluation)",
    ),
)
LEVELS = {"ratio": 1.0, "difference": 0.0}  # a chosen-against-median figure's level of "no difference"
ABLATED = ("buffer.n_candidates", "buffer.sigma")


@dataclass(frozen=True)
class Declared:
    """One declared figure: the recorded keys under `path`, or `<path>/selected` against `<path>/median`."""

    path: str
    title: str
    against_median: str | None = None
    reading: str = ""

    def holds(self, key: str) -> bool:
        return key == self.path or key.startswith(self.path + "/")


def declared(report: Report, lines: list[Line]) -> list[Declared]:
    """The figures the strategies of `lines` declare, each path once, in the strategies' order. A
    strategy not installed here (a plugin's runs, reported elsewhere) is said in the notes."""
    out: dict[str, Declared] = {}
    for name in sorted({str(r.config.get("buffer.name")) for l in lines for r in l.finished}):
        entry = registry.discover()["strategies"].get(name)
        if entry is None or entry.error is not None or entry.cls is None:
            note = f"buffer={name} is not installed here (or is broken), so its declared diagnostics are not drawn."
            if note not in report.notes:
                report.notes.append(note)
            continue
        for d in capabilities.of_strategy(entry.cls).diagnostics:
            if hasattr(d, "quantiles_title"):  # a Histogram: its quantiles, recorded as series
                out.setdefault(f"{d.key}_quantiles", Declared(f"{d.key}_quantiles", d.quantiles_title))
            else:
                out.setdefault(d.path, Declared(d.path, d.title, d.against_median, d.reading))
    return list(out.values())


def recorded(line: Line, edges: np.ndarray, report: Report, wanted) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """Every recorded series `wanted(key)` accepts, per finished run (each recording read once), binned
    on the evaluation grid. A recording that cannot be read is left out, said in the report's notes."""
    curves: dict[str, list] = {}
    for r in line.finished:
        if not report.viewable(r):
            continue
        try:
            scalars = read_recording(r.recording).scalars
        except RecordingError as e:  # its returns (eval.csv) still count; its recorded curves cannot be drawn
            report.unreadable_recordings.add(r.recording)
            report.notes.append(
                f"UNREADABLE: {e}; this run's KL, off-policy and declared curves, viewer command and "
                "screenshot are left out (its returns are from eval.csv)."
            )
            continue
        for key, (steps, values) in scalars.items():
            if steps.size and wanted(key):
                curves.setdefault(key, []).append(plots.binned(steps, values, edges))
    return curves


def task_figures(report: Report, task: str, task_lines: list[Line], out: Path) -> None:
    """Every figure of one task (the module's list), into `out`."""
    _returns(report, task, task_lines, out)
    figures = declared(report, task_lines)
    trained = {key for key, *_ in TRAINED_BATCH}
    edges = np.unique(np.concatenate([[0], *[r.steps for l in task_lines for r in l.finished]]))
    wanted = lambda key: key in trained or any(d.holds(key) for d in figures)  # noqa: E731
    series = {l.label: recorded(l, edges, report, wanted) for l in task_lines}
    for key, stem, ylabel, title in TRAINED_BATCH:
        curves = {label: got.get(key, []) for label, got in series.items()}
        if any(curves.values()):
            report.figures += plots.save(plots.curve_figure(task, curves, ylabel, f"{task}: {title}"), out, f"{stem}_{slug(task)}")
    for d in figures:
        fig = _against_median(task, d, series) if d.against_median else _panels(task, d, series)
        if fig is not None:
            report.figures += plots.save(fig, out, f"{slug(d.path)}_{slug(task)}")
    for param in ABLATED:
        _ablation(report, task_lines, task, param, out)


def _returns(report: Report, task: str, task_lines: list[Line], out: Path) -> None:
    series = {l.label: [(r.steps, r.returns) for r in l.finished] for l in task_lines}
    fig = plots.curve_figure(task, series, "evaluation return", f"{task}: learning curves")
    report.figures += plots.save(fig, out, f"curves_{slug(task)}")
    rates = {l.label: [(r.steps, success.successes(r)) for r in l.finished] for l in success.with_success(task_lines)}
    if rates:
        fig = plots.curve_figure(task, rates, "evaluation success rate", f"{task}: success rate")
        fig.axes[0].set_ylim(-0.05, 1.05)  # the rate's range; a t-band at few seeds reaches past it
        report.figures += plots.save(fig, out, f"success_{slug(task)}")


def _panels(task: str, d: Declared, series: dict[str, dict[str, list]]):
    """One panel per recorded key under the declared path, a line per report line that recorded it."""
    keys = sorted({key for got in series.values() for key in got if d.holds(key)})
    if not keys:
        return None
    panels = {key: {label: got.get(key, []) for label, got in series.items()} for key in keys}
    return plots.panels_figure(task, panels, f"{task}: {d.title} (binned per evaluation)")


def _against_median(task: str, d: Declared, series: dict[str, dict[str, list]]):
    """`<path>/selected` against `<path>/median` per run, on their common bins: a ratio or a difference."""
    combine = choice_ratio if d.against_median == "ratio" else choice_difference
    curves = {label: combine(got.get(f"{d.path}/selected", []), got.get(f"{d.path}/median", [])) for label, got in series.items()}
    if not any(curves.values()):
        return None
    word = "/" if d.against_median == "ratio" else "-"
    title = f"{task}: {d.title}, chosen {word} median" + (f" ({d.reading})" if d.reading else "")
    fig = plots.curve_figure(task, curves, f"{d.path}: chosen {word} median candidate", title)
    fig.axes[0].axhline(LEVELS[d.against_median], color="grey", linewidth=0.8, linestyle="--")
    return fig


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
    report.figures += plots.save(fig, out, f"ablation_{param.split('.')[-1]}_{slug(task)}")


def viewer_screenshot(report: Report, out: Path) -> None:
    """viewer.png: one run's recording in the Rerun web viewer: the first run of the strategy that
    declares the most diagnostics of its own, so that the picture shows them."""
    why = viewer.available()
    if why:
        report.notes.append(f"No viewer screenshot: {why}.")
        return
    runs = [r for l in report.lines for r in l.finished if report.viewable(r)]
    if not runs:
        return
    run = max(runs, key=lambda r: _declared_count(str(r.config.get("buffer.name", ""))))  # the first of the most
    log.info("viewer screenshot of %s (once its views are laid out: tens of seconds)", run.path.name)
    try:
        viewer.screenshot([run.recording], out / "viewer.png")
        report.screenshot = (out / "viewer.png", run.path.name)
    except Exception as e:  # a report without the picture beats no report
        report.notes.append(f"No viewer screenshot: {type(e).__name__}: {e}")


def _declared_count(name: str) -> int:
    entry = registry.discover()["strategies"].get(name)
    return 0 if entry is None or entry.error is not None or entry.cls is None else len(capabilities.of_strategy(entry.cls).diagnostics)
