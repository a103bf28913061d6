"""The seeds a test of KLPER's claim needs, and what it costs: the power plan of docs/preregistration.md.

    python benchmarks/power_plan.py                          # the plan with the stated spreads
    python benchmarks/power_plan.py --effect 0.2             # for a 20% difference
    python benchmarks/power_plan.py --spread lunarlander=0.1  # a pilot's spread for one task

The claim: KLPER's final return beats PER's, LAP's and uniform replay's under TD3 on the paper's six
tasks at 1M steps. One primary endpoint per seed, the mean over the six tasks of the normalised final
return (klperbench-report's fixed normalisation, (x - random) / (reference - random), final return =
the mean of the last 3 evaluations); three comparisons (KLPER against each), Holm-Bonferroni at a
familywise 5%, so the first is tested at 5% / 3 and planned for at that level (conservative for the
other two). The effect worth detecting is `--effect` (default 10%) of the uniform arm's endpoint.

The spread of the endpoint is sqrt(sum of the per-task variances) / 6 for independent tasks, each task's
standard deviation in normalised units. Those are assumptions, stated below with their sources: the TD3
paper's Table 1 (Fujimoto et al. 2018, 10 seeds at 1M steps, -v1 tasks) where it has the task, else a
stated guess. A pilot (a few seeds of every arm) gives better ones: `--spread task=std` per task.
Per-task seeds are printed too, for anyone who wants the claim per task (six more tests, each then at
5% / 18 under Bonferroni).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# (final return mean, std over seeds, source) at 1M steps under TD3
TD3_AT_1M = {
    "halfcheetah": (9636.95, 859.07, "TD3 paper, Table 1 (HalfCheetah-v1: max average return +- std over 10 seeds)"),
    "hopper": (3564.07, 114.74, "TD3 paper, Table 1 (Hopper-v1: max average return +- std over 10 seeds)"),
    "walker2d": (4682.82, 539.64, "TD3 paper, Table 1 (Walker2d-v1: max average return +- std over 10 seeds)"),
    "inverted_pendulum": (1000.0, 0.0, "TD3 paper, Table 1 (InvertedPendulum-v1: max average return +- std over 10 seeds)"),
    "reacher": (-3.60, 0.56, "TD3 paper, Table 1 (Reacher-v1: max average return +- std over 10 seeds)"),
    "lunarlander": (250.0, 40.0, "a guess (no published TD3 figure at 1M steps): mean 250, std 40"),
}
TASKS = tuple(TD3_AT_1M)
ARMS = ("klper", "per", "lap", "uniform")
# Measured throughput (benchmarks/README.md): the ensemble launcher's fp32 aggregate on 2 cores for the
# mission sweep's TD3 jobs (Zen 4: 1.33-1.35x joblib, about 250 env steps/s), and one TD3 job per core
# (solo uniform, about 110 steps/s; KLPER 0.6-0.65 of it).
TWO_CORES_STEPS_PER_S = 250.0
ONE_CORE_STEPS_PER_S = 100.0


def normalised_std(task: str, std: float) -> float:
    from klperbench.report.normalise import reference_scores

    row = reference_scores()[task]
    return std / (row["reference"] - row["random"])


def normalised_mean(task: str, mean: float) -> float:
    from klperbench.report.normalise import reference_scores

    row = reference_scores()[task]
    return (mean - row["random"]) / (row["reference"] - row["random"])


def plan(effect: float, spreads: dict[str, float], comparisons: int = 3, alpha: float = 0.05, power: float = 0.8) -> dict:
    """Seeds per arm for the primary endpoint and per task, from normalised spreads."""
    from klperbench.report.compare import seeds_needed

    level = alpha / comparisons
    endpoint_std = math.sqrt(sum(s * s for s in spreads.values())) / len(spreads)
    uniform_endpoint = sum(normalised_mean(t, TD3_AT_1M[t][0]) for t in spreads) / len(spreads)
    primary = seeds_needed(endpoint_std, effect * uniform_endpoint, alpha=level, power=power)
    per_task = {
        t: seeds_needed(
            spreads[t], effect * abs(normalised_mean(t, TD3_AT_1M[t][0])), alpha=alpha / (comparisons * len(spreads)), power=power
        )
        for t in spreads
    }
    return {"level": level, "endpoint_std": endpoint_std, "uniform_endpoint": uniform_endpoint, "primary": primary, "per_task": per_task}


def cost_lines(seeds: int, steps: int = 1_000_000) -> list[str]:
    runs = seeds * len(ARMS) * len(TASKS)
    total = runs * steps
    return [
        f"{runs} runs ({len(TASKS)} tasks x {len(ARMS)} arms x {seeds} seeds) x {steps:,} steps = {total / 1e6:,.0f}M env steps",
        f"  2 cores, ensemble launcher, fp32, about {TWO_CORES_STEPS_PER_S:.0f} steps/s: {total / TWO_CORES_STEPS_PER_S / 86400:,.1f} days",
        f"  SLURM, one job per core at about {ONE_CORE_STEPS_PER_S:.0f} steps/s: {steps / ONE_CORE_STEPS_PER_S / 3600:.1f} h per job, "
        f"{total / ONE_CORE_STEPS_PER_S / 3600:,.0f} core-hours; on 100 cores {total / ONE_CORE_STEPS_PER_S / 3600 / 100:,.0f} h",
        "  one GPU: not measured (no GPU has been lent to this project); `device=cuda` runs but its speed is unknown",
    ]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--effect", type=float, default=0.10, help="the difference worth detecting, a fraction of uniform's (default 0.10)")
    p.add_argument(
        "--spread",
        action="append",
        default=[],
        metavar="TASK=STD",
        help="a task's std over seeds in return units (from a pilot), replacing the stated assumption",
    )
    args = p.parse_args()
    if not 0 < args.effect < 1:
        p.error(f"--effect must be in (0, 1), got {args.effect}")
    raw = {t: TD3_AT_1M[t][1] for t in TASKS}
    for item in args.spread:
        task, _, value = item.partition("=")
        if task not in raw:
            p.error(f"--spread {item}: unknown task {task!r}; the tasks are {', '.join(TASKS)}")
        try:
            raw[task] = float(value)
        except ValueError:
            p.error(f"--spread {item}: {value!r} is not a number")
        if raw[task] < 0:
            p.error(f"--spread {item}: a standard deviation must be >= 0")
    spreads = {t: normalised_std(t, s) for t, s in raw.items()}
    result = plan(args.effect, spreads)
    print("assumed spread at 1M steps (std over seeds; normalised by klperbench's fixed scores):")
    for t in TASKS:
        source = "a pilot (--spread)" if any(i.startswith(f"{t}=") for i in args.spread) else TD3_AT_1M[t][2]
        print(f"  {t:18s} std {raw[t]:8.2f} = {spreads[t]:.3f} normalised   ({source})")
    print(
        f"primary endpoint: mean normalised final return over the 6 tasks; uniform's about {result['uniform_endpoint']:.3f}, "
        f"its std over seeds about {result['endpoint_std']:.4f}"
    )
    print(
        f"effect: {100 * args.effect:.0f}% of uniform's = {args.effect * result['uniform_endpoint']:.3f}; Welch test at "
        f"{result['level']:.4f} (Holm's first step over 3 comparisons), 80% power"
    )
    print(f"seeds per arm for the primary endpoint: {result['primary']}")
    print(
        "seeds per arm for the same effect per task (Bonferroni over 18 tests): "
        + ", ".join(f"{t} {n}" for t, n in result["per_task"].items())
    )
    seeds = max(result["primary"], 10)  # at least 10: the per-task estimates stay readable
    print(f"plan: {seeds} seeds per arm (the primary endpoint's {result['primary']}, at least 10)")
    for line in cost_lines(seeds):
        print(line)


if __name__ == "__main__":
    main()
