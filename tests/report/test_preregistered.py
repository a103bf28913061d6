"""The pre-registered test (report/preregistered.py, docs/preregistration.md) over a whole claim_klper
sweep written here with known returns: its table against an independent computation, the failed-run
rule (scored 0, counted, shown), the direction X - Y whatever --baseline says, and no test while a
planned run is missing or unfinished."""

import json
import math

import numpy as np
import pytest
from omegaconf import OmegaConf
from scipy import stats as scipy_stats

from klperbench.recording.table import EvalTable
from klperbench.report import preregistered
from klperbench.report.build import build
from klperbench.report.normalise import reference_scores

pytestmark = pytest.mark.xdist_group("claim_sweep")  # one worker: the 240 runs are written once

ARMS = {"klper": 0.9, "per": 0.5, "lap": 0.89, "uniform": 0.3}  # each arm's normalised score, before noise
FAILED = {("klper", "hopper", 3), ("uniform", "walker2d", 7)}


def score(arm: str, task: str, seed: int) -> float:
    """A known normalised final return: the arm's level plus a spread over seeds and tasks."""
    return ARMS[arm] + 0.03 * math.sin(7 * seed + 3 * len(task)) + 0.01 * seed


def write_run(root, name, config_yaml: str, seed: int, returns: list[float], status: str, overrides: list[str]):
    d = root / name
    (d / ".hydra").mkdir(parents=True)
    cfg = OmegaConf.create(config_yaml)
    cfg.seed = seed
    (d / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    (d / ".hydra" / "overrides.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(overrides)))
    table = EvalTable(d / "eval.csv")
    for step, r in zip((1000, 2000, 3000, 4000), returns):
        table.append(
            {"env_step": step, "return_mean": r, "return_std": 0.0, "return_min": r, "return_max": r, "episodes": 10, "length_mean": 1.0}
        )
    error = "DivergenceError: a NaN loss" if status == "failed" else None
    (d / "status.json").write_text(json.dumps({"status": status, "error": error}))


@pytest.fixture(scope="module")
def claim_sweep(tmp_path_factory):
    """The preset's 240 runs: 6 tasks x 4 arms x seeds 0-9, two of them failed (FAILED)."""
    from klperbench.cli.compose import compose

    root = tmp_path_factory.mktemp("claim")
    table = reference_scores()
    arms = {arm: compose(["experiment=claim_klper", f"buffer={arm}"]) for arm in ARMS}  # each composed once,
    envs = {task: compose(["experiment=claim_klper", f"env={task}"]).env for task in preregistered.TASKS}  # and each task
    for task in preregistered.TASKS:
        for arm in ARMS:
            overrides = ["experiment=claim_klper", f"env={task}", f"buffer={arm}"]
            cfg = arms[arm].copy()
            cfg.env = envs[task]
            config_yaml = OmegaConf.to_yaml(cfg)
            low, high = table[task]["random"], table[task]["reference"]
            for seed in preregistered.SEEDS:
                final = low + score(arm, task, seed) * (high - low)
                status = "failed" if (arm, task, seed) in FAILED else "finished"
                returns = [low, final, final, final] if status == "finished" else [low, final]
                write_run(root, f"{task}_{arm}_{seed}", config_yaml, seed, returns, status, [*overrides, f"seed={seed}"])
    return root


def expected_endpoints() -> dict[str, np.ndarray]:
    return {
        arm: np.array(
            [np.mean([0.0 if (arm, t, s) in FAILED else score(arm, t, s) for t in preregistered.TASKS]) for s in preregistered.SEEDS]
        )
        for arm in ARMS
    }


def welch(x, y):
    """Welch's difference, its 95% interval, two-sided p, and the TOST p within +-0.1, from the formulas."""
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    d, se = x.mean() - y.mean(), math.sqrt(vx + vy)
    df = (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1))
    half = scipy_stats.t.ppf(0.975, df) * se
    p = 2 * scipy_stats.t.sf(abs(d) / se, df)
    tost = max(scipy_stats.t.sf((d + 0.1) / se, df), scipy_stats.t.cdf((d - 0.1) / se, df))
    return d, d - half, d + half, p, tost


def table_rows(text: str) -> dict[str, list[str]]:
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| td3 klper - ")]
    return {r[0].removeprefix("td3 klper - "): r for r in rows}


def test_the_preregistered_test_is_the_documents_and_comes_first(claim_sweep, tmp_path):
    build([claim_sweep], tmp_path / "report", reps=50)
    md = (tmp_path / "report" / "preregistered.md").read_text()
    ends = expected_endpoints()
    computed = {y: welch(ends["klper"], ends[y]) for y in ("per", "lap", "uniform")}
    order = sorted(computed, key=lambda y: computed[y][3])
    holm, running = {}, 0.0
    for rank, y in enumerate(order):
        running = max(running, min(1.0, (3 - rank) * computed[y][3]))
        holm[y] = running
    rows = table_rows(md)
    assert sorted(rows) == ["td3 lap", "td3 per", "td3 uniform"]
    for y, (d, low, high, p, tost) in computed.items():
        row = rows[f"td3 {y}"]
        assert row[1] == f"{d:.3f} [{low:.3f}, {high:.3f}]"
        assert row[2:5] == [f"{p:.4f}", f"{holm[y]:.4f}", f"{tost:.4f}"]
    assert rows["td3 per"][5] == rows["td3 uniform"][5] == "KLPER higher"
    assert rows["td3 lap"][5] == "no difference larger than 0.1 (equivalent)"
    assert "**Decision**: KLPER's claim is not supported: it needs KLPER higher than all three comparators." in md
    # the failed-run rule: each failed run scored 0, counted in its arm's line
    assert "td3 klper: 59 of 60 runs finished, 1 failed and scored 0 (a random policy's) by the pre-registered rule: hopper seed 3" in md
    assert "td3 per: 60 of 60 runs finished; none scored by the failed-run rule." in md
    # its first table: of the aggregate and of the index
    aggregate = (tmp_path / "report" / "aggregate.md").read_text()
    assert aggregate.startswith("The pre-registered test") and aggregate.index("td3 klper - td3 per") < aggregate.index("| line |")
    index = (tmp_path / "report" / "index.md").read_text()
    assert index.index("## The pre-registered test") < index.index("## Results per task")
    assert "FAILED: walker2d / td3 uniform: 1 of 10 runs failed (seeds 7)" in index  # the general tables say it too


def test_the_direction_stays_klper_minus_the_comparator_under_any_baseline(claim_sweep, tmp_path):
    build([claim_sweep], tmp_path / "report", reps=50, baseline="td3 per")
    rows = table_rows((tmp_path / "report" / "preregistered.md").read_text())
    d = expected_endpoints()["klper"].mean() - expected_endpoints()["uniform"].mean()
    assert rows["td3 uniform"][1].startswith(f"{d:.3f} ") and d > 0


@pytest.mark.parametrize("change", ["missing", "running"])
def test_no_test_while_a_planned_run_is_missing_or_unfinished(claim_sweep, change):
    from klperbench.report.collect import find_runs, group
    from klperbench.report.writers import _preregistered_md

    runs = find_runs([claim_sweep], [])
    run = next(r for r in runs if r.path.name == "reacher_lap_4")
    if change == "missing":
        runs.remove(run)
    else:
        run.status = "running"
    out = preregistered.outcome(group(runs))
    said = "no run" if change == "missing" else "running"
    assert out.not_computed == [f"td3 lap / reacher / seed 4: {said}"] and out.rows == []
    assert _preregistered_md(out)[0].startswith("Not computed: 1 planned run is neither finished nor failed (td3 lap / reacher / seed 4")
    out.not_computed.append("td3 per / hopper / seed 0: no run")
    assert _preregistered_md(out)[0].startswith("Not computed: 2 planned runs are neither finished nor failed")


def test_a_report_of_other_runs_has_no_preregistered_test(tmp_path):
    from klperbench.report.collect import SavedRun

    assert not preregistered.applies([SavedRun(tmp_path, {}, "finished", overrides=("env=hopper",))])
    assert not preregistered.applies([])


def test_the_margin_per_task_is_the_endpoints_in_each_tasks_returns():
    table = reference_scores()
    for task, every, alone in preregistered.per_task_margin():
        width = table[task]["reference"] - table[task]["random"]
        assert every == pytest.approx(0.1 * width) and alone == pytest.approx(0.6 * width)
