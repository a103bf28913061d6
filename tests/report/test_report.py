"""The report on synthetic run directories with known numbers, and end to end on a real sweep."""

import csv
import json
import re
import shlex
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY, console_script, klperbench_cli
from omegaconf import OmegaConf

from klperbench.recording.table import EvalTable
from klperbench.report import stats
from klperbench.report.build import build

STEPS = [1000, 2000, 3000, 4000]


def curve(task, buffer, seed):
    """Known evaluation returns: grow with the step; klper > per > uniform on task 'hopper'."""
    bonus = {"uniform": 0.0, "per": 10.0, "klper": 20.0}[buffer] * (1 if task == "hopper" else -0.5)
    scale = 100.0 if task == "hopper" else 1.0
    return [scale * (i + 1) + bonus + 3.0 * seed for i in range(len(STEPS))]


def make_run(root: Path, name: str, overrides: list[str], returns: list[float], status="finished", steps=STEPS, success=None):
    from klperbench.cli.compose import compose

    d = root / name
    (d / ".hydra").mkdir(parents=True)
    # the warm-up ends at step 2000, so the AUC after it spans the last three of STEPS
    (d / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(compose(["train.start_steps=2000", *overrides])))
    table = EvalTable(d / "eval.csv")
    for i, (s, r) in enumerate(zip(steps, returns)):
        table.append(
            {
                "env_step": s,
                "return_mean": r,
                "return_std": 0.0,
                "return_min": r,
                "return_max": r,
                "episodes": 5,
                "length_mean": 100.0,
                "success_rate": None if success is None else success[i],
            }
        )
    (d / "status.json").write_text(
        json.dumps(
            {
                "status": status,
                "versions": {"klperbench": "0.1.0", "torch": "2.13.0"},
                "machine": {"cpu": "AMD EPYC 9R14", "cores": 2, "gpu": None},
            }
        )
    )
    return d


@pytest.fixture
def sweep(tmp_path):
    root = tmp_path / "sweep"
    i = 0
    for task in ("hopper", "inverted_pendulum"):
        for buffer in ("uniform", "per", "klper"):
            for seed in (0, 1, 2):
                make_run(
                    root, f"{i}_{task}_{buffer}_{seed}", [f"env={task}", f"buffer={buffer}", f"seed={seed}"], curve(task, buffer, seed)
                )
                i += 1
    return root


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_tables_equal_independent_computations(sweep, tmp_path):
    from scipy import stats as scipy_stats

    report = build([sweep], tmp_path / "report", reps=300, seed=0, normalisation="minmax")
    rows = {(r["task"], r["line"]): r for r in read_csv(tmp_path / "report" / "results.csv")}
    assert len(rows) == 6
    for task in ("hopper", "inverted_pendulum"):
        for buffer in ("uniform", "per", "klper"):
            r = rows[(task, f"td3 {buffer}")]
            curves = np.array([curve(task, buffer, s) for s in (0, 1, 2)])
            finals = curves[:, -3:].mean(1)  # the final return: the mean of the last 3 evaluations
            assert int(r["seeds"]) == 3 and r["seed_ids"] == "0 1 2"
            assert float(r["final_mean"]) == pytest.approx(finals.mean())
            assert float(r["final_std"]) == pytest.approx(finals.std(ddof=1))
            half = scipy_stats.t.ppf(0.975, 2) * finals.std(ddof=1) / np.sqrt(3)
            assert (float(r["final_ci_low"]), float(r["final_ci_high"])) == pytest.approx((finals.mean() - half, finals.mean() + half))
            aucs = [np.trapezoid(c[1:], STEPS[1:]) / (STEPS[-1] - STEPS[1]) for c in curves]  # from start_steps 2000 on
            assert float(r["auc_mean"]) == pytest.approx(np.mean(aucs))
    # aggregate: min-max normalised final returns per task, IQM over 3 seeds x 2 tasks
    finals = {
        t: np.array([[np.mean(curve(t, b, s)[-3:]) for s in (0, 1, 2)] for b in ("klper", "per", "uniform")])
        for t in ("hopper", "inverted_pendulum")
    }
    norm = {t: (v - v.min()) / (v.max() - v.min()) for t, v in finals.items()}
    agg = {a["line"]: a for a in report.aggregate}
    for i, b in enumerate(("klper", "per", "uniform")):
        m = np.column_stack([norm["hopper"][i], norm["inverted_pendulum"][i]])
        assert agg[f"td3 {b}"]["iqm"] == pytest.approx(stats.iqm(m))
        assert agg[f"td3 {b}"]["ci_low"] <= agg[f"td3 {b}"]["iqm"] <= agg[f"td3 {b}"]["ci_high"]
        assert agg[f"td3 {b}"]["note"] == "3 runs per task: a percentile bootstrap interval covers less than 95%"
    poi = {(p["x"], p["y"]): p["p"] for p in report.improvement}
    x = np.column_stack([norm["hopper"][0], norm["inverted_pendulum"][0]])
    y = np.column_stack([norm["hopper"][2], norm["inverted_pendulum"][2]])
    assert poi[("td3 klper", "td3 uniform")] == pytest.approx(stats.probability_of_improvement(x, y))
    from scipy import stats as scipy_stats

    row = next(p for p in report.improvement if (p["x"], p["y"]) == ("td3 klper", "td3 uniform"))
    welch = scipy_stats.ttest_ind(x.mean(1), y.mean(1), equal_var=False)  # each seed's mean normalised score
    assert row["difference"] == pytest.approx(x.mean() - y.mean()) and row["welch_p"] == pytest.approx(welch.pvalue)
    assert (row["difference_low"], row["difference_high"]) == pytest.approx(tuple(welch.confidence_interval(0.95)))
    # its power, from the per-seed scores' pooled spread (the formula written out; seeds by counting up)
    ex, ey = x.mean(1), y.mean(1)
    s_pooled = np.sqrt(((ex.size - 1) * ex.var(ddof=1) + (ey.size - 1) * ey.var(ddof=1)) / (ex.size + ey.size - 2))

    def mdd(n, m):
        return (scipy_stats.t.ppf(0.975, n + m - 2) + scipy_stats.t.ppf(0.8, n + m - 2)) * s_pooled * np.sqrt(1 / n + 1 / m)

    assert row["mdd"] == pytest.approx(mdd(3, 3))
    assert row["seeds_10pct"] == next(n for n in range(2, 10**6) if mdd(n, n) <= 0.1 * abs(ey.mean()))
    assert row["seeds_20pct"] == next(n for n in range(2, 10**6) if mdd(n, n) <= 0.2 * abs(ey.mean()))
    from klperbench.report.compare import holm

    assert [p["holm_p"] for p in report.improvement] == pytest.approx(holm([p["welch_p"] for p in report.improvement]))
    # every pair once, whatever the strategies (a report without KLPER compares too)
    assert set(poi) == {("td3 klper", "td3 per"), ("td3 klper", "td3 uniform"), ("td3 per", "td3 uniform")}
    assert report.notes == [
        "18 of 18 runs finished, in 6 lines (2 tasks); 0 unfinished.",
        "CAUTION: a line has only 3 finished seed(s); below 5 per line a percentile bootstrap interval covers well under 95% "
        "(at 3 seeds it is the sample range, about 75%), the std is itself uncertain by a factor of about 2, and a "
        "comparison detects only large differences (comparisons.md).",
        "CAUTION: a run has only 4 evaluation(s); its curve and area under it rest on that many points.",
        "CAUTION: the shortest run trained 4000 steps (the paper: 1,000,000); differences this early need not last.",
        # the window of the final return reaches back to step 2000 = train.start_steps, before the first update
        "CAUTION: in 18 of 18 finished runs the final return (the mean of the last 3 evaluations) includes an evaluation at or "
        "before train.start_steps, of a policy that had not trained yet (e.g. 0_hopper_uniform_0, evaluated at steps 2000, "
        "3000, 4000); evaluate more often (train.eval_every) or train longer, or pass a smaller --last.",
        "Trained with klperbench 0.1.0, torch 2.13.0 on AMD EPYC 9R14, 2 cores.",
    ]
    late = build([sweep], tmp_path / "report_last2", reps=50, last=2)  # steps 3000, 4000: after the warm-up
    assert not any("had not trained yet" in n for n in late.notes)


def test_fixed_normalisation_uses_the_stored_scores_and_a_new_line_changes_no_other(sweep, tmp_path):
    """(x - random) / (reference - random) with the package's table: a collapsing line added to the
    report leaves every other line's IQM as it was (min-max would rescale them all)."""
    from klperbench.report.normalise import reference_scores

    before = {a["line"]: a["iqm"] for a in build([sweep], tmp_path / "r1", reps=50).aggregate}
    minmax_before = {a["line"]: a["iqm"] for a in build([sweep], tmp_path / "r0", reps=50, normalisation="minmax").aggregate}
    table = reference_scores()
    for b in ("klper", "per", "uniform"):
        m = np.column_stack(
            [
                [(np.mean(curve(t, b, s)[-3:]) - table[t]["random"]) / (table[t]["reference"] - table[t]["random"]) for s in (0, 1, 2)]
                for t in ("hopper", "inverted_pendulum")
            ]
        )
        assert before[f"td3 {b}"] == pytest.approx(stats.iqm(m))
    for seed in (0, 1, 2):
        make_run(sweep, f"collapse_{seed}", ["env=hopper", "buffer=cer", f"seed={seed}"], [-500.0] * 4)
        make_run(sweep, f"collapse_ip_{seed}", ["env=inverted_pendulum", "buffer=cer", f"seed={seed}"], [0.0] * 4)
    after = {a["line"]: a["iqm"] for a in build([sweep], tmp_path / "r2", reps=50).aggregate}
    assert {k: after[k] for k in before} == before and "td3 cer" in after
    minmax_after = {a["line"]: a["iqm"] for a in build([sweep], tmp_path / "r3", reps=50, normalisation="minmax").aggregate}
    assert minmax_after["td3 uniform"] != pytest.approx(minmax_before["td3 uniform"])  # what fixed scores avoid
    assert "fixed scores stored with klperbench" in (tmp_path / "r2" / "index.md").read_text()
    assert "hopper: random 16.999, reference 3800 (Gymnasium 1.4" in (tmp_path / "r2" / "index.md").read_text()


def test_a_task_without_a_reference_is_left_out_of_the_fixed_aggregate_and_said(tmp_path):
    root = tmp_path / "runs"
    for b in ("uniform", "per"):
        for seed in (0, 1):
            make_run(root, f"{b}_{seed}", ["env=adroit-door", f"buffer={b}", f"seed={seed}"], curve("hopper", b, seed))
    report = build([root], tmp_path / "report", reps=50)
    assert report.aggregate == []
    assert any("Tasks left out of the aggregate: adroit-door (no stored reference return" in n for n in report.notes)
    assert len(build([root], tmp_path / "mm", reps=50, normalisation="minmax").aggregate) == 2


def test_comparisons_equal_welch_hedges_and_the_power_formula(sweep, tmp_path):
    """Every pair of lines per task, against formulas written out here: Welch's interval, Hedges' g,
    the minimum detectable difference and the seeds for 10% and 20% of Y (found by brute force)."""
    from scipy import stats as scipy_stats

    report = build([sweep], tmp_path / "report", reps=200, seed=0)
    rows = {(c["task"], c["x"], c["y"]): c for c in report.comparisons}
    assert len(rows) == 6  # 3 pairs x 2 tasks
    x = np.array([np.mean(curve("hopper", "klper", s)[-3:]) for s in (0, 1, 2)])
    y = np.array([np.mean(curve("hopper", "uniform", s)[-3:]) for s in (0, 1, 2)])
    c = rows[("hopper", "td3 klper", "td3 uniform")]
    vx, vy = x.var(ddof=1) / 3, y.var(ddof=1) / 3
    df = (vx + vy) ** 2 / (vx**2 / 2 + vy**2 / 2)
    half = scipy_stats.t.ppf(0.975, df) * np.sqrt(vx + vy)
    d = x.mean() - y.mean()
    assert (c["difference"], c["ci_low"], c["ci_high"]) == pytest.approx((d, d - half, d + half))
    sp = np.sqrt((2 * x.var(ddof=1) + 2 * y.var(ddof=1)) / 4)
    assert c["hedges_g"] == pytest.approx(d / sp * (1 - 3 / (4 * 6 - 9)))
    t = lambda q, df: scipy_stats.t.ppf(q, df)  # noqa: E731
    assert c["mdd"] == pytest.approx((t(0.975, 4) + t(0.8, 4)) * sp * np.sqrt(2 / 3))
    for key, frac in (("seeds_10pct", 0.1), ("seeds_20pct", 0.2)):
        delta = frac * abs(y.mean())
        n = next(n for n in range(2, 10_000) if (t(0.975, 2 * n - 2) + t(0.8, 2 * n - 2)) * sp * np.sqrt(2 / n) <= delta)
        assert c[key] == n, key
    margin = 0.1 * abs(y.mean())  # the TOST: both one-sided Welch tests, written out
    below = scipy_stats.t.sf((d + margin) / np.sqrt(vx + vy), df)
    above = scipy_stats.t.cdf((d - margin) / np.sqrt(vx + vy), df)
    assert c["tost_10pct_p"] == pytest.approx(max(below, above))
    n = next(n for n in range(2, 100_000) if (t(0.95, 2 * n - 2) + t(0.9, 2 * n - 2)) * sp * np.sqrt(2 / n) <= margin)
    assert c["seeds_equivalence_10pct"] == n
    text = (tmp_path / "report" / "comparisons.md").read_text()
    assert "| hopper | td3 klper | td3 uniform | 3 / 3 |" in text
    shown = "shown" if max(below, above) < 0.05 else "not shown"
    assert f"| p = {max(below, above):.3f}, {shown} ({n}) |" in text
    assert "## Comparisons" in (tmp_path / "report" / "index.md").read_text()


def test_a_baseline_compares_every_line_with_it_and_an_unknown_one_is_refused(sweep, tmp_path):

    report = build([sweep], tmp_path / "report", reps=100, seed=0, baseline="td3 uniform")
    assert {(c["x"], c["y"]) for c in report.comparisons} == {("td3 klper", "td3 uniform"), ("td3 per", "td3 uniform")}
    assert {(p["x"], p["y"]) for p in report.improvement} == {("td3 klper", "td3 uniform"), ("td3 per", "td3 uniform")}
    r = console_script("klperbench-report", [str(sweep), "-o", str(tmp_path / "other"), "--baseline", "td3 unifrom", "--no-screenshot"])
    assert r.returncode == 2
    assert "--baseline 'td3 unifrom' is not a line of these runs; the lines are: td3 klper, td3 per, td3 uniform" in r.stderr
    assert not (tmp_path / "other").exists()
    r = console_script("klperbench-report", [str(sweep), "-o", str(tmp_path / "other"), "--last", "0"])
    assert r.returncode == 2 and "--last must be >= 1" in r.stderr and not (tmp_path / "other").exists()


def test_three_runs_on_one_task_give_the_sample_range_and_the_report_says_so():
    """The claim the report makes: at n = 3 the percentile bootstrap interval of the mean is exactly
    [min, max], whose coverage of the median is 1 - 2 (1/2)^3 = 0.75; and an IQM of 3 trims nothing."""
    from klperbench.report.statistics import interval_note

    m = np.array([[1.0], [4.0], [9.0]])
    point, lo, hi = stats.iqm_with_ci(m, reps=4000, seed=1)
    assert (point, lo, hi) == (pytest.approx(m.mean()), 1.0, 9.0)
    assert interval_note(m) == (
        "IQM = mean: 3 scores, nothing trimmed; interval = the sample range (min, max), which covers "
        "the median with probability 0.75, not 0.95"
    )
    rng = np.random.default_rng(0)  # the coverage of [min, max] of 3 draws, by simulation
    draws = rng.normal(size=(20_000, 3))
    assert ((draws.min(1) < 0) & (draws.max(1) > 0)).mean() == pytest.approx(0.75, abs=0.01)
    assert interval_note(np.zeros((8, 2))) == ""


def test_one_seed_a_side_says_why_no_power_can_be_estimated(tmp_path):
    root = tmp_path / "runs"
    for b in ("uniform", "per"):
        make_run(root, b, ["env=hopper", f"buffer={b}", "seed=0"], curve("hopper", b, 0))
    report = build([root], tmp_path / "report", reps=50, seed=0)
    (c,) = report.comparisons
    assert c["seeds_10pct"] is None and np.isnan(c["mdd"]) and np.isnan(c["ci_low"])
    assert (
        "n/a (needs 2 seeds a side for a spread) / n/a (needs 2 seeds a side for a spread)"
        in (tmp_path / "report" / "comparisons.md").read_text()
    )


def test_lines_that_differ_in_more_than_their_strategy_get_one_caution_naming_what(tmp_path):
    root = tmp_path / "runs"
    for i, extra in enumerate([["buffer=uniform"], ["buffer=per", "precision=fp64"]]):
        for seed in (0, 1):
            make_run(root, f"{i}_{seed}", ["env=hopper", f"seed={seed}", *extra], curve("hopper", "uniform", seed))
    report = build([root], tmp_path / "report", reps=50, seed=0)
    cautions = [n for n in report.notes if "as well as in their replay strategy" in n]
    assert cautions == [
        "CAUTION: the lines differ in precision as well as in their replay strategy: a difference between "
        "two lines that differ in these comes from them too, not from the strategy alone."
    ]


def test_figures_are_valid_images(sweep, tmp_path):
    report = build([sweep], tmp_path / "report", reps=50)
    out = tmp_path / "report"
    for task in ("hopper", "inverted_pendulum"):
        assert png_size(out / f"curves_{task}.png") == (800, 500)
        assert ET.parse(out / f"curves_{task}.svg").getroot().tag.endswith("svg")
    index = (out / "index.html").read_text()
    assert "curves_hopper.png" in index and "IQM" in index
    assert (out / "index.md").exists() and (out / "aggregate.md").exists()
    assert {f.name for f in report.figures} >= {"curves_hopper.png", "curves_hopper.svg"}


def test_incomplete_sweep_is_reported_as_incomplete(sweep, tmp_path):
    # a seed still running (fewer evaluations) and a job that crashed
    make_run(sweep, "90_running", ["env=hopper", "buffer=klper", "seed=3"], [1.0, 2.0], status="running", steps=STEPS[:2])
    make_run(sweep, "91_failed", ["env=hopper", "buffer=per", "seed=3"], [], status="failed")
    report = build([sweep], tmp_path / "report", reps=50)
    text = " ".join(report.notes)
    assert "INCOMPLETE: 90_running (running, evaluated up to step 2000" in text
    assert "INCOMPLETE: 91_failed (failed" in text
    assert "MISSING: hopper / td3 klper: seeds [3]" in text and "MISSING: hopper / td3 uniform: seeds [3]" in text
    rows = {(r["task"], r["line"]): r for r in read_csv(tmp_path / "report" / "results.csv")}
    assert rows[("hopper", "td3 klper")]["seeds"] == "3" and rows[("hopper", "td3 klper")]["incomplete"] == "1"
    assert "INCOMPLETE" in (tmp_path / "report" / "index.md").read_text()


def test_runs_with_different_budgets_are_never_averaged(tmp_path):
    root = tmp_path / "sweep"
    for seed in (0, 1):
        make_run(root, f"a{seed}", ["env=hopper", "buffer=klper", f"seed={seed}", "train.total_steps=4000"], [1, 2, 3, 4])
        make_run(root, f"b{seed}", ["env=hopper", "buffer=klper", f"seed={seed}", "train.total_steps=8000"], [10, 20, 30, 40])
    report = build([root], tmp_path / "report", reps=50)
    labels = sorted(l.label for l in report.lines)
    assert labels == ["td3 klper train.total_steps=4000", "td3 klper train.total_steps=8000"]
    assert any("different budgets" in n for n in report.notes)


def test_runs_that_differ_only_in_checkpoint_cadence_are_one_line(tmp_path):
    """Checkpoints never change a run (exact resume), so a sweep checkpointing every 10k steps and
    runs with the default (stable-baselines3's in parity_sb3.py) are one line, labelled by what differs."""
    root = tmp_path / "sweep"
    for seed in (0, 1):
        make_run(root, f"a{seed}", ["env=hopper", "buffer=uniform", f"seed={seed}", "train.checkpoint_every=10000"], [1, 2, 3, 4])
        make_run(root, f"b{seed}", ["env=hopper", "buffer=klper", f"seed={seed}", "train.checkpoint_every_minutes=5"], [1, 2, 3, 5])
    report = build([root], tmp_path / "report", reps=50)
    assert sorted(l.label for l in report.lines) == ["td3 klper", "td3 uniform"]


def test_env_settings_that_differ_within_a_task_are_separate_lines_and_tasks_stay_one_line_each(tmp_path):
    """walker-walk at action_repeat 1 and 2 is two lines, never one average; the env keys that differ
    between tasks (id, domain, family) say which task, and label no line."""
    root = tmp_path / "sweep"
    for seed in (0, 1):
        make_run(root, f"r1_{seed}", ["env=walker-walk", "buffer=uniform", f"seed={seed}"], [1, 2, 3, 4])
        make_run(root, f"r2_{seed}", ["env=walker-walk", "buffer=uniform", f"seed={seed}", "env.action_repeat=2"], [10, 20, 30, 40])
        make_run(root, f"h_{seed}", ["env=hopper", "buffer=uniform", f"seed={seed}"], [5, 6, 7, 8 + seed])
    report = build([root], tmp_path / "report", reps=50)
    lines = {(l.task, l.label): [r.path.name for r in l.runs] for l in report.lines}
    assert lines == {
        ("hopper", "td3 uniform"): ["h_0", "h_1"],
        ("walker-walk", "td3 uniform env.action_repeat=1"): ["r1_0", "r1_1"],
        ("walker-walk", "td3 uniform env.action_repeat=2"): ["r2_0", "r2_1"],
    }
    rows = {(r["task"], r["line"]): r for r in read_csv(tmp_path / "report" / "results.csv")}
    assert float(rows[("walker-walk", "td3 uniform env.action_repeat=2")]["final_mean"]) == 30.0  # the last 3 evaluations


def test_a_seed_run_twice_counts_once_per_line_and_the_report_names_the_repeat(tmp_path):
    """The same sweep reported from two directories (or runs that differ only in threads) would count
    seed 0 twice: every std and interval would narrow. A line keeps one run per seed, the first
    finished one by path, and a REPEATED note names the one left out."""
    first, again = tmp_path / "a_sweep", tmp_path / "b_sweep"
    for seed, returns in ((0, [1, 2, 3, 4]), (1, [1, 2, 3, 10])):
        make_run(first, f"uniform_{seed}", ["env=hopper", "buffer=uniform", f"seed={seed}"], returns)
    make_run(again, "uniform_0", ["env=hopper", "buffer=uniform", "seed=0", "threads=2"], [1, 2, 3, 100])
    make_run(again, "uniform_0_unfinished", ["env=hopper", "buffer=uniform", "seed=0"], [1, 2], status="running")
    report = build([again, first], tmp_path / "report", reps=50)
    (line,) = report.lines
    assert [r.path for r in line.runs] == [first / "uniform_0", first / "uniform_1"]  # finished first, then by path
    assert [r.path for r in line.repeats] == [again / "uniform_0", again / "uniform_0_unfinished"]
    (row,) = read_csv(tmp_path / "report" / "results.csv")
    assert (row["seeds"], row["seed_ids"], float(row["final_mean"])) == ("2", "0 1", 4.0)  # finals 3 and 5
    assert float(row["final_std"]) == pytest.approx(np.std([3, 5], ddof=1))
    repeated = sorted(n for n in report.notes if n.startswith("REPEATED:"))
    assert repeated == [
        f"REPEATED: hopper / td3 uniform: seed 0 again in {again / 'uniform_0'}; a seed counts once per line, "
        f"so only {first / 'uniform_0'} is in its numbers.",
        f"REPEATED: hopper / td3 uniform: seed 0 again in {again / 'uniform_0_unfinished'}; a seed counts once "
        f"per line, so only {first / 'uniform_0'} is in its numbers.",
    ]
    from klperbench.launch.sweep import results_table  # a sweep's own summary counts each seed once too

    # its final return, the mean of the last 3 evaluations (2, 3, 100), as in the report
    assert results_table(again)[1].split() == "hopper td3 uniform 35.0 (1 seed, 1 repeated seed(s) not counted)".split()


def test_ablation_plot_when_runs_differ_in_n(tmp_path):
    root = tmp_path / "sweep"
    for n in (1, 4, 16):
        for seed in (0, 1):
            make_run(root, f"n{n}_{seed}", ["env=hopper", "buffer=klper", f"buffer.n_candidates={n}", f"seed={seed}"], [n, n, n, n + seed])
    build([root], tmp_path / "report", reps=50)
    assert png_size(tmp_path / "report" / "ablation_n_candidates_hopper.png") == (800, 500)


def current_umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_one_run_report_says_why_there_is_no_aggregate(tmp_path):
    root = tmp_path / "sweep"
    make_run(root, "only", ["env=hopper", "buffer=klper", "seed=0", "train.eval_episodes=1"], [10.0, 48.0], steps=[1000, 2000])
    report = build([root], tmp_path / "report", reps=50, normalisation="minmax")
    assert report.aggregate == [] and report.improvement == []
    text = " ".join(report.notes)
    assert "1 of 1 runs finished, in 1 line (1 task)" in text
    assert "No aggregate score for hopper: all 1 of its final returns equal 29.0, so (x - min) / (max - min) is 0/0" in text
    assert "CAUTION: a line has only 1 finished seed(s)" in text
    assert "CAUTION: evaluations average only 1 episode(s)" in text
    assert "CAUTION: a run has only 2 evaluation(s)" in text
    (row,) = read_csv(tmp_path / "report" / "results.csv")
    assert row["final_mean"] == "29.0" and row["final_std"] == "nan"
    md = (tmp_path / "report" / "results.md").read_text()
    assert "29.0 ± n/a" in md and "0.500" not in (tmp_path / "report" / "aggregate.md").read_text()


def test_few_points_are_drawn_with_markers():
    from klperbench.report import plots

    few = plots.curve_figure("t", {"a": [(np.array([1, 2]), np.array([1.0, 2.0]))]}, "y", "title")
    many = plots.curve_figure("t", {"a": [(np.arange(50), np.arange(50.0))]}, "y", "title")
    assert few.axes[0].lines[0].get_marker() == "o"
    assert many.axes[0].lines[0].get_marker() in ("None", None, "")


def test_every_figure_title_fits_inside_its_figure():
    """The longest title any registered strategy's declared figures get (read from the registry, so a
    new strategy is checked too), drawn at the figure's size, stays inside it, in both kinds of figure."""
    from klperbench import capabilities, registry
    from klperbench.report import figures, plots

    declared = [d for e in registry.discover()["strategies"].values() if e.cls for d in capabilities.of_strategy(e.cls).diagnostics]
    assert len(declared) >= 8  # KLPER's five, PER's, LAP's, ...
    titles = [
        f"halfcheetah_expert_v5: {getattr(d, 'quantiles_title', None) or d.title}, chosen / median ({getattr(d, 'reading', '')})"
        for d in declared
    ]
    longest = max([*titles, *(f"halfcheetah_expert_v5: {t}" for *_, t in figures.TRAINED_BATCH)], key=len)
    curve = plots.curve_figure("t", {"a": [(np.arange(5), np.arange(5.0))]}, "y", longest)
    panels = plots.panels_figure("t", {k: {"a": [(np.arange(5), np.arange(5.0))]} for k in "abc"}, longest)
    for fig, title in ((curve, curve.axes[0].title), (panels, panels._suptitle)):
        fig.canvas.draw()
        box = title.get_window_extent()
        assert box.x0 >= 0 and box.x1 <= fig.bbox.width, (box, fig.bbox.width)


def test_shading_is_the_means_95_percent_t_interval():
    from klperbench.report import plots

    curves = [(np.array([1, 2]), np.array([1.0, 4.0])), (np.array([1, 2]), np.array([3.0, 8.0]))]
    steps, mean, half = plots.mean_and_interval(curves)
    assert mean.tolist() == [2.0, 6.0]
    t_975_1 = 12.706204736174707  # Student t, 1 degree of freedom, 97.5% (tables)
    np.testing.assert_allclose(half, t_975_1 * np.array([np.sqrt(2.0), np.sqrt(8.0)]) / np.sqrt(2))  # ddof=1 by hand


def test_report_command_errors(tmp_path):

    r = console_script("klperbench-report", [str(tmp_path / "nowhere")])
    assert r.returncode == 2 and "does not exist" in r.stderr
    (tmp_path / "empty").mkdir()
    r = console_script("klperbench-report", [str(tmp_path / "empty")])
    assert r.returncode == 2 and "no run directories" in r.stderr
    (tmp_path / "run" / ".hydra").mkdir(parents=True)  # a file of a run, given for the run
    (tmp_path / "run" / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (tmp_path / "run" / "eval.csv").write_text("env_step,return_mean\n")
    r = console_script("klperbench-report", [str(tmp_path / "run" / "eval.csv")])
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        f"klperbench-report: error: {tmp_path / 'run' / 'eval.csv'} is a file; name a run directory (with .hydra/) "
        f"or a folder of runs (a sweep): {tmp_path / 'run'}"
    ]


def tree(folder: Path) -> dict[str, bytes]:
    return {str(f.relative_to(folder)): f.read_bytes() for f in sorted(folder.rglob("*")) if f.is_file()}


def test_the_report_never_replaces_a_folder_of_runs_or_anything_but_a_report(tmp_path):
    """A report is renamed onto -o OUT after removing what is there, so OUT naming a run, the sweep that
    holds the runs, or any other folder would delete results: refused (exit 2, one line, every file as it
    was). A new folder, an empty one, an earlier report, or one from before reports carried their
    marker (its files only) is written."""

    root = tmp_path / "sweep"
    for seed in (0, 1):
        make_run(root, f"run_{seed}", ["env=hopper", "buffer=uniform", f"seed={seed}"], [1, 2, 3, 4 + seed])
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "plan.txt").write_text("mine")
    before = tree(tmp_path)
    for out, said in (
        (root / "run_0", "holds the run"),
        (root, "holds the run"),
        (tmp_path, "holds the run"),
        (tmp_path / "notes", "is a folder but not a klperbench report"),
        (tmp_path / "notes" / "plan.txt", "is a file"),
    ):
        r = console_script("klperbench-report", [str(root), "-o", str(out), "--no-screenshot"])
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and said in r.stderr, (out, r.stderr)
        assert r.stderr.startswith(f"klperbench-report: error: -o {out.resolve()} "), r.stderr
        assert tree(tmp_path) == before and not list(tmp_path.rglob(".report-*")), out
    (tmp_path / "empty").mkdir()
    for out in (tmp_path / "new" / "report", tmp_path / "empty"):
        build([root], out, reps=20)
        assert (out / ".klperbench-report").is_file() and (out / "index.html").is_file()
    build([root], tmp_path / "empty", reps=20)  # an earlier report is replaced
    (tmp_path / "empty" / ".klperbench-report").unlink()  # as reports were before the marker
    build([root], tmp_path / "empty", reps=20)
    (tmp_path / "empty" / ".klperbench-report").unlink()
    (tmp_path / "empty" / "mine.txt").write_text("a file no report writes")  # then no longer only a report's files
    with pytest.raises(FileExistsError, match="not a klperbench report"):
        build([root], tmp_path / "empty", reps=20)
    assert {k: v for k, v in tree(tmp_path).items() if k.startswith(("sweep", "notes"))} == before


@pytest.mark.minutes
@pytest.mark.slow
def test_end_to_end_multirun_then_report(tmp_path):
    r = klperbench_cli(["-m", "buffer=klper,uniform", "seed=0-1", *TINY, "train.total_steps=400", "train.eval_every=200"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    (sweep,) = tmp_path.glob("outputs/multirun/*")
    import subprocess

    # a machine's first report: matplotlib builds its font cache (and says so at INFO, which is not klperbench's to print)
    rep = console_script("klperbench-report", [str(sweep), "--no-screenshot"], env={"MPLCONFIGDIR": str(tmp_path / "mpl")})
    assert rep.returncode == 0, rep.stderr
    out = sweep / "report"
    assert png_size(out / "curves_inverted_pendulum.png") == (800, 500)
    assert png_size(out / "kl_inverted_pendulum.png") == (800, 500)
    assert png_size(out / "offpolicy_inverted_pendulum.png") == (800, 500)
    assert png_size(out / "klper_offpolicy_inverted_pendulum.png") == (800, 500)  # KLPER's chosen / median candidate
    assert png_size(out / "klper_age_inverted_pendulum.png") == (800, 500)  # and its rows' age and warm-up share
    assert png_size(out / "klper_warmup_inverted_pendulum.png") == (800, 500)
    # and every other series and histogram KLPER declares (uniform declares none), read from its declarations
    from klperbench.replay.klper import KLPER

    declared = {getattr(d, "path", None) or f"{d.key}_quantiles" for d in KLPER.diagnostics()}
    drawn = {f.name.removesuffix("_inverted_pendulum.png") for f in out.glob("*.png")}
    assert drawn == {"curves", "kl", "offpolicy"} | {p.replace("/", "_") for p in declared}, drawn
    assert "comparisons.md" in {f.name for f in out.iterdir()}
    rows = read_csv(out / "results.csv")
    assert sorted(r["line"] for r in rows) == ["td3 klper", "td3 uniform"] and all(r["seeds"] == "2" for r in rows)
    # the four runs' versions and machine, as one note (this one process's versions and CPU)
    from klperbench import library_versions

    trained = "Trained with " + ", ".join(f"{k} {v}" for k, v in library_versions().items())
    assert f"  note: {trained} on " in rep.stdout and f"- {trained} on " in (out / "index.md").read_text()
    # the commands name the recordings relative to the report folder, and work from anywhere
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "rerun").write_text('#!/bin/sh\nfor f in "$@"; do test -f "$f" || { echo "missing $f"; exit 1; }; done\necho ok $#\n')
    (bin_dir / "rerun").chmod(0o755)
    cmds = (out / "rerun_commands.sh").read_text()
    # (shell-quoted: TINY's run names hold the brackets of agent.hidden=[64,64])
    assert [shlex.split(line)[1].startswith("../") for line in cmds.splitlines() if line.startswith("rerun")] == [True, True]
    ran = subprocess.run(
        ["sh", str(out / "rerun_commands.sh")], cwd="/", capture_output=True, text=True, env={"PATH": f"{bin_dir}:/usr/bin:/bin"}
    )
    assert ran.returncode == 0 and ran.stdout.split() == ["ok", "2", "ok", "2"], ran.stdout + ran.stderr
    # nothing on stderr but what matters, and a report others can read
    assert rep.stderr == ""
    assert (out.stat().st_mode & 0o777) == 0o777 & ~current_umask()


def test_klper_choice_ratio_is_chosen_over_median_on_common_bins():
    from klperbench.report.figures import choice_ratio

    selected = [(np.array([200.0, 400.0, 600.0]), np.array([1.0, 3.0, 2.0]))]
    median = [(np.array([400.0, 600.0, 800.0]), np.array([6.0, 8.0, 1.0]))]
    ((steps, ratio),) = choice_ratio(selected, median)
    np.testing.assert_array_equal(steps, [400.0, 600.0])
    np.testing.assert_allclose(ratio, [3.0 / 6.0, 2.0 / 8.0])
    assert choice_ratio([(np.array([1.0]), np.array([1.0]))], [(np.array([2.0]), np.array([1.0]))]) == []


def test_corrupt_files_are_named_and_left_out_never_averaged(sweep, tmp_path):
    """A truncated eval.csv, a corrupt saved config and a recording that is not one: each named in a
    note, and the report's numbers are those of the intact runs alone."""
    truncated = sweep / "0_hopper_uniform_0" / "eval.csv"
    text = truncated.read_text()
    truncated.write_text(text[: text.index("\n") + 12])  # the header and part of the first row
    (sweep / "1_hopper_uniform_1" / ".hydra" / "config.yaml").write_text("seed: [1, 2\n")
    (sweep / "2_hopper_uniform_2" / "recording.rrd").write_bytes(b"hello, not an rrd")
    foreign = sweep / "3_hopper_per_0" / "eval.csv"
    foreign.write_text("step,reward\n1000,3.0\n")
    report = build([sweep], tmp_path / "report", reps=50)
    notes = "\n".join(report.notes)
    assert (
        f"INCOMPLETE: 0_hopper_uniform_0 (unreadable eval.csv, evaluated up to step 0: {truncated}, line 2: 3 cells where the header has 8)"
        in notes
    )
    assert (
        f"UNREADABLE: {sweep.resolve() / '1_hopper_uniform_1' / '.hydra' / 'config.yaml'} cannot be read: while parsing a flow sequence"
        in notes
    )
    assert f"UNREADABLE: {sweep.resolve() / '2_hopper_uniform_2' / 'recording.rrd'} cannot be read: Not an RRD file" in notes
    assert f"{foreign} is not an eval.csv: its header ['step', 'reward'] has no env_step or return_mean column" in notes
    assert report.notes[0] == "15 of 17 runs finished, in 6 lines (2 tasks); 2 unfinished."  # 18 made, 1 unreadable
    rows = {(r["task"], r["line"]): r for r in read_csv(tmp_path / "report" / "results.csv")}
    only_seed2 = rows[("hopper", "td3 uniform")]
    assert only_seed2["seeds"] == "1" and float(only_seed2["final_mean"]) == np.mean(curve("hopper", "uniform", 2)[-3:])
    assert rows[("hopper", "td3 per")]["seeds"] == "2"
    assert "2_hopper_uniform_2" not in (tmp_path / "report" / "rerun_commands.sh").read_text()
    # uniform kept one seed on both tasks: its IQM stands, with no bootstrap interval (scipy refuses one sample)
    assert "CAUTION: td3 uniform: one run per task in the aggregate, so no bootstrap interval (n/a)" in notes
    (uniform,) = [a for a in report.aggregate if a["line"] == "td3 uniform"]
    assert uniform["runs"] == 1 and np.isnan(uniform["ci_low"]) and np.isnan(uniform["ci_high"])
    assert "| td3 uniform | 1 x 2 | " in (tmp_path / "report" / "aggregate.md").read_text()
    assert "[n/a]" in (tmp_path / "report" / "aggregate.md").read_text()
    assert report.damaged == 4  # two eval.csv, one config.yaml, one recording


def test_the_report_command_exits_1_when_it_left_damaged_files_out(sweep, tmp_path, capsys):
    from klperbench.report.command import main

    main([str(sweep), "-o", str(tmp_path / "intact"), "--bootstrap", "50", "--no-screenshot"])  # returns: exit 0
    assert "error" not in capsys.readouterr().err
    (sweep / "2_hopper_uniform_2" / "recording.rrd").write_bytes(b"hello, not an rrd")
    with pytest.raises(SystemExit) as exit_:
        main([str(sweep), "-o", str(tmp_path / "report"), "--bootstrap", "50", "--no-screenshot"])
    out, err = capsys.readouterr()
    assert exit_.value.code == 1
    assert "note: UNREADABLE: " in out and "recording.rrd cannot be read: Not an RRD file" in out
    assert err.splitlines()[-1] == (
        f"klperbench-report: error: 1 damaged file, each named in a note above and left out of every "
        f"number and figure; the report at {tmp_path / 'report' / 'index.html'} covers the intact runs only"
    )
    assert (tmp_path / "report" / "index.html").exists()  # written, and the exit says what it lacks


@pytest.mark.parametrize("damaged", ['{"status": "fini', '["finished"]', '"finished"'])
def test_a_status_that_is_not_a_json_object_is_damaged_not_a_traceback(sweep, damaged):
    from klperbench.report.collect import UNREADABLE_STATUS, load_run

    (sweep / "0_hopper_uniform_0" / "status.json").write_text(damaged)  # the last two: AttributeError before
    run = load_run(sweep / "0_hopper_uniform_0")
    assert (run.status, run.error) == (UNREADABLE_STATUS, f"{sweep / '0_hopper_uniform_0' / 'status.json'} is not a JSON object")
    assert not run.finished


@pytest.mark.parametrize(
    "content,why",
    [
        ("env_step,return_mean\n1000,abc\n", "line 2: could not convert string to float: 'abc'"),
        ("env_step,return_mean\n1000,\n", "line 2: no return_mean"),
        ("env_step,return_mean\n1000,1.0,2.0\n", "line 2: 3 cells where the header has 2"),
        ("env_step,return_mean,return_s", "has return_s, which eval.csv has not"),
        ("", "its header [] has no env_step or return_mean column"),
    ],
)
def test_an_eval_table_that_is_not_one_is_refused_naming_the_line(tmp_path, content, why):
    from klperbench.recording.table import read_eval_table

    path = tmp_path / "eval.csv"
    path.write_text(content)
    with pytest.raises(ValueError, match=re.escape(why)):
        read_eval_table(path)


def test_an_eval_table_reads_back_what_was_written(tmp_path):
    from klperbench.recording.table import read_eval_table

    table = EvalTable(tmp_path / "eval.csv")
    rows = [
        {
            "env_step": 0,
            "return_mean": 0.1 + 0.2,
            "return_std": 1e-300,
            "return_min": -3.5,
            "return_max": 2.0,
            "episodes": 5,
            "length_mean": 1000.0,
            "success_rate": None,
        }
    ]
    table.append(rows[0])
    (tmp_path / "eval.csv").write_text((tmp_path / "eval.csv").read_text() + "\n")  # a blank line is no row
    assert read_eval_table(tmp_path / "eval.csv") == rows  # floats bit-exact (repr), '' as None


def test_provenance_notes_say_what_the_runs_were_trained_with_and_where_they_differ():
    from klperbench.report.collect import SavedRun
    from klperbench.report.provenance import provenance_notes

    def run(name, torch="2.13.0", cpu="AMD EPYC 9R14", versions=True):
        prov = {"versions": {"klperbench": "0.1.0", "torch": torch}, "machine": {"cpu": cpu, "cores": 2, "gpu": None}}
        return SavedRun(Path(name), {}, "finished", provenance=prov if versions else {})

    assert provenance_notes([run("a"), run("b")]) == ["Trained with klperbench 0.1.0, torch 2.13.0 on AMD EPYC 9R14, 2 cores."]
    assert provenance_notes([run("a"), run("b", torch="2.12.1"), run("c"), run("d", cpu="Intel Xeon 8488C")]) == [
        "Trained with klperbench 0.1.0.",
        "CAUTION: the runs were trained with different versions: torch 2.13.0 (3 runs), 2.12.1 (1 run). A difference "
        "between lines may then come from the code, not the strategy.",
        "The runs come from 2 machines: AMD EPYC 9R14, 2 cores (3 runs), Intel Xeon 8488C, 2 cores (1 run); steps/s "
        "compare only within one.",
    ]
    assert provenance_notes([run("a"), run("old", versions=False)]) == [
        "1 of 2 finished runs recorded no versions or machine (trained before klperbench wrote them into status.json).",
        "Trained with klperbench 0.1.0, torch 2.13.0 on AMD EPYC 9R14, 2 cores.",
    ]
    assert provenance_notes([]) == []


def test_each_line_says_its_precision_versions_and_machine(sweep, tmp_path):
    make_run(sweep, "bf16_0", ["env=hopper", "buffer=uniform", "seed=0", "precision=bf16"], curve("hopper", "uniform", 0))
    build([sweep], tmp_path / "report", reps=50)
    text = (tmp_path / "report" / "provenance.md").read_text()
    assert (
        "| hopper | td3 uniform precision=fp32 | fp32 (3 runs) | klperbench 0.1.0, torch 2.13.0 (3 runs) | "
        "AMD EPYC 9R14, 2 cores (3 runs) |" in text
    )
    assert "| hopper | td3 uniform precision=bf16 | bf16 (1 run) |" in text
    assert "## What each line was trained with" in (tmp_path / "report" / "index.md").read_text()


def test_goal_tasks_get_success_curves_and_comparisons_in_points(tmp_path):
    """Final success rates (mean of the last 3) and X - Y in points of the rate with Welch's interval,
    against scipy; the TOST margin is 0.1 absolute; a success figure beside the return's."""
    from scipy import stats as scipy_stats

    rates = {
        "uniform": [[0, 0.2, 0.4, 0.6], [0, 0.0, 0.2, 0.4], [0, 0.4, 0.6, 0.8]],
        "klper": [[0, 0.6, 0.8, 1.0], [0, 0.4, 0.9, 1.0], [0, 0.8, 1.0, 1.0]],
    }
    root = tmp_path / "goals"
    for buffer, runs in rates.items():
        for seed, success in enumerate(runs):
            overrides = ["env=fetch-reach-sparse", "relabel=her", f"buffer={buffer}", f"seed={seed}"]
            make_run(root, f"{buffer}_{seed}", overrides, [-50.0 + 40 * x for x in success], success=success)
    make_run(root, "hopper_0", ["env=hopper", "buffer=uniform"], [1.0, 2.0, 3.0, 4.0])  # no success rates: no rows
    report = build([root], tmp_path / "report")
    finals = {b: np.array([np.mean(r[-3:]) for r in runs]) for b, runs in rates.items()}
    got = {r["line"]: r for r in report.success}
    assert sorted(got) == ["td3 klper her", "td3 uniform her"]  # the relabeller in the label; none is not said
    for b in rates:
        line = got[f"td3 {b} her"]
        assert line["mean"] == pytest.approx(finals[b].mean()) and line["std"] == pytest.approx(finals[b].std(ddof=1))
    (c,) = report.success_comparisons
    x, y = finals[c["x"].split()[1]], finals[c["y"].split()[1]]
    welch = scipy_stats.ttest_ind(x, y, equal_var=False)
    lo, hi = welch.confidence_interval(0.95)
    assert (c["difference"], c["ci_low"], c["ci_high"]) == pytest.approx((x.mean() - y.mean(), lo, hi))
    tost = max(
        scipy_stats.ttest_ind(x + 0.1, y, equal_var=False, alternative="greater").pvalue,
        scipy_stats.ttest_ind(x - 0.1, y, equal_var=False, alternative="less").pvalue,
    )
    assert c["tost_10pct_p"] == pytest.approx(tost)
    text = (tmp_path / "report" / "index.md").read_text()
    assert "## Success rates" in text and "points of the rate" in text
    assert (tmp_path / "report" / "success_fetch-reach-sparse.png").exists()
    assert not (tmp_path / "report" / "success_hopper.png").exists()


def test_a_line_keeps_its_name_when_a_report_gains_lines(sweep, tmp_path):
    """LAP and KLPER-max have parameters the others share (alpha, select): adding their lines renames no
    other line, so --baseline "td3 klper" names the same line in both reports. Two lines of one agent and
    strategy are told apart by what differs between them alone."""
    before = build([sweep], tmp_path / "r1", reps=50, baseline="td3 klper")
    labels = {l.label for l in before.lines}
    assert labels == {"td3 uniform", "td3 per", "td3 klper"}
    for seed in range(3):
        make_run(sweep, f"lap_{seed}", ["env=hopper", "buffer=lap", f"seed={seed}"], curve("hopper", "per", seed))
        make_run(sweep, f"klper_max_{seed}", ["env=hopper", "buffer=klper_max", f"seed={seed}"], curve("hopper", "per", seed))
        for n in (4, 16):
            make_run(
                sweep,
                f"plain_n{n}_{seed}",
                ["env=hopper", "agent=ddpg", "buffer=klper", f"buffer.n_candidates={n}", f"seed={seed}"],
                curve("hopper", "per", seed),
            )
    after = build([sweep], tmp_path / "r2", reps=50, baseline="td3 klper")
    assert {l.label for l in after.lines} == labels | {
        "td3 lap",
        "td3 klper_max",
        "ddpg klper n_candidates=4",
        "ddpg klper n_candidates=16",
    }
    assert [c for c in before.comparisons if c["task"] == "hopper"] == [
        c for c in after.comparisons if c["task"] == "hopper" and c["x"] in labels and c["y"] in labels
    ]
