"""Measure every offered task's random-policy return and write the report's fixed normalisation table.

    python benchmarks/reference_scores.py                 # print the table
    python benchmarks/reference_scores.py --write         # and write klperbench/report/reference_scores.yaml

The random policy draws each action uniformly from the action box (`env.action_space.sample()`, the
space seeded with the episode's seed); its score is the mean undiscounted return over `--episodes`
episodes reset with seeds 0, 1, ... under the task's own time limit (klperbench's `make_env`, so
dm-control's action repeat and the robotics tasks' flattened observations are as in training).
The reference return of each task and its source are `REFERENCES` below: Gymnasium's registered
`reward_threshold` where it has one, else a published expert score or the task's maximum return.
A task with neither has no reference, and the report leaves it out of the aggregate unless
`--normalise minmax` is asked for.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "klperbench" / "report" / "reference_scores.yaml"
GYM = "Gymnasium 1.4's registered reward_threshold (the return at which the task counts as solved)"
DMC = "the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode"
REFERENCES = {
    "hopper": (3800.0, GYM),
    "halfcheetah": (4800.0, GYM),
    "inverted_pendulum": (950.0, GYM),
    "reacher": (-3.75, GYM),
    "lunarlander": (200.0, GYM),
    "walker2d": (4592.3, "D4RL's expert reference return for Walker2d (Fu et al. 2020); Gymnasium registers no threshold"),
    "pendulum": (0.0, "the maximum: Pendulum's reward is at most 0, reached upright at rest"),
    "fetch-reach": (0.0, "the maximum: the dense reward is minus the distance to the goal"),
    "fetch-push": (0.0, "the maximum: the dense reward is minus the distance to the goal"),
    "point-maze": (300.0, "the maximum: the dense reward exp(-distance) is at most 1 per step over 300 steps"),
    "ant-maze": (700.0, "the maximum: the dense reward exp(-distance) is at most 1 per step over 700 steps"),
}
DMC_TASKS = (
    "ball_in_cup-catch",
    "cartpole-swingup",
    "cheetah-run",
    "finger-spin",
    "hopper-hop",
    "hopper-stand",
    "humanoid-walk",
    "quadruped-run",
    "reacher-easy",
    "reacher-hard",
    "walker-run",
    "walker-walk",
)


def tasks() -> list[str]:
    """Every env option in conf/env that names one task (not the family bases)."""
    return sorted(p.stem for p in (ROOT / "conf" / "env").glob("*.yaml") if p.stem not in ("dmc", "gymnasium", "robotics"))


def random_return(task: str, episodes: int) -> float:
    from klperbench.cli.compose import compose
    from klperbench.families import make_env

    env = make_env(compose([f"env={task}"]).env, seed=0)
    returns = []
    for i in range(episodes):
        env.reset(seed=i)
        env.action_space.seed(i)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return float(np.mean(returns))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--write", action="store_true", help=f"write {OUT.relative_to(ROOT)}")
    args = p.parse_args()
    from machine import cpu_model

    print(f"CPU: {cpu_model()}; random policy, {args.episodes} episodes per task", flush=True)
    table = {}
    for task in tasks():
        rnd = random_return(task, args.episodes)
        ref, source = REFERENCES.get(task, (1000.0, DMC) if task in DMC_TASKS else (None, None))
        table[task] = {"random": round(rnd, 3), "reference": ref, "reference_source": source}
        print(f"  {task:20s} random {rnd:10.2f}   reference {ref}", flush=True)
    if args.write:
        header = (
            "# Fixed per-task normalisation of klperbench-report: (return - random) / (reference - random).\n"
            f"# Written by benchmarks/reference_scores.py ({args.episodes} random-policy episodes per task,\n"
            "# seeds 0, 1, ...); reference: null where no published reference or known maximum exists.\n"
        )
        OUT.write_text(header + yaml.safe_dump(table, sort_keys=True, width=120))
        print(f"wrote {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
