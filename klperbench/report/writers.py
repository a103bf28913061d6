"""The report's files: results, provenance, comparisons, success and aggregate tables (Markdown and
CSV), rerun_commands.sh, and index.md / index.html with every table and figure."""

from __future__ import annotations

import csv
import html
import os
from pathlib import Path

import numpy as np

from klperbench.report import normalise, preregistered, success
from klperbench.report.contents import Report
from klperbench.report.provenance import line_provenance


def _fmt(x: float, digits: int = 1) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.{digits}f}"


def _interval(row: dict) -> str:
    """'[low, high]' of a bootstrap interval, '[n/a]' where there is none (one run)."""
    if np.isnan(row["ci_low"]):
        return "[n/a]"
    return f"[{row['ci_low']:.3f}, {row['ci_high']:.3f}]"


def write_tables(report: Report, out: Path) -> None:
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


def _runs_are(n: int) -> str:
    return "1 planned run is" if n == 1 else f"{n} planned runs are"


def _preregistered_md(outcome) -> list[str]:
    """The pre-registered test's table, its decision and the failed-run rule's outcome per arm."""
    if outcome.not_computed:
        shown = "; ".join(outcome.not_computed[:5]) + ("; ..." if len(outcome.not_computed) > 5 else "")
        return [
            f"Not computed: {_runs_are(len(outcome.not_computed))} neither finished nor failed ({shown}). "
            "Resume or rerun them (`klperbench resume=<sweep dir>`); the document allows no test on part of the runs.",
            "",
        ]
    md = [
        f"| X - Y | endpoint difference [Welch 95% CI] | Welch p | Holm p | TOST p (±{preregistered.MARGIN:g}) | reading |",
        "|---|---|---|---|---|---|",
    ]
    for r in outcome.rows:
        md.append(
            f"| {r['x']} - {r['y']} | {_fmt(r['difference'], 3)} [{_fmt(r['ci_low'], 3)}, {_fmt(r['ci_high'], 3)}] | "
            f"{_fmt(r['welch_p'], 4)} | {_fmt(r['holm_p'], 4)} | {_fmt(r['tost_p'], 4)} | {r['verdict']} |"
        )
    md += ["", f"**Decision**: {outcome.decision}", ""]
    md += [f"- {preregistered.failed_line(arm)}" for arm in outcome.arms.values()]
    return md + [""]


def _write_aggregate_md(report: Report, out: Path) -> None:
    agg = []
    if report.preregistered is not None:
        agg += ["The pre-registered test (docs/preregistration.md):", ""] + _preregistered_md(report.preregistered)
        (out / "preregistered.md").write_text("\n".join(_preregistered_md(report.preregistered)) + "\n")
    agg += ["| line | runs x tasks | IQM [95% CI] | mean | what the interval is |", "|---|---|---|---|---|"]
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


PREREGISTERED = (
    "As docs/preregistration.md writes it: the endpoint is each seed's mean over the six tasks of its normalised "
    "final return (the mean of its last 3 evaluations), a failed run scored 0 (a random policy's) and counted; "
    "X - Y is KLPER minus each comparator; Welch two-sided, Holm over the three at a familywise 5%; the TOST at 5% "
    f"within ±{preregistered.MARGIN:g} normalised, a margin fixed before the data. The claim holds only when all "
    "three readings are 'KLPER higher'."
)


def write_index(report: Report, out: Path) -> None:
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
        *([("The pre-registered test", PREREGISTERED, "preregistered.md")] if report.preregistered is not None else []),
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
