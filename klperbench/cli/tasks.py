"""`klperbench-tasks`: every offered task with its family, observation and action sizes, episode
length and observation layout, measured by making each one.

    klperbench-tasks              a plain table
    klperbench-tasks --markdown   the README's table
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from importlib import resources

from klperbench import version_line
from klperbench.cli.compose import compose
from klperbench.envs import make_env


@dataclass
class TaskInfo:
    name: str
    family: str
    task: str
    obs_dim: int
    action_dim: int
    action_low: float
    action_high: float
    episode_steps: int
    layout: str


GENERIC = {
    "gymnasium": "env=gymnasium env.id=<any Gymnasium id with Box actions>",
    "dmc": "env=dmc env.domain=<domain> env.task=<task> (any suite task)",
    "robotics": "env=robotics env.id=<any gymnasium-robotics id>",
}


def config_names() -> list[str]:
    files = resources.files("klperbench.conf").joinpath("env").iterdir()
    return sorted(f.name[: -len(".yaml")] for f in files if f.name.endswith(".yaml") and f.name[:-5] not in GENERIC)


def episode_length(env) -> int:
    """Steps until the time limit, measured: random actions from a seeded reset until truncation
    (or termination, in which case the registered limit is reported)."""
    limit = getattr(env.spec, "max_episode_steps", None) if env.spec else None
    if limit:
        return int(limit)
    env.reset(seed=0)
    env.action_space.seed(0)
    n = 0
    while True:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        n += 1
        if truncated or terminated or n >= 100_000:
            return n


def describe(name: str) -> TaskInfo:
    cfg = compose([f"env={name}"]).env
    env = make_env(cfg, seed=0)
    try:
        base = env.unwrapped
        if cfg.family == "dmc":
            task, layout = f"{cfg.domain}-{cfg.task}", "dict keys: " + ", ".join(base.observation_keys())
        elif hasattr(env, "keys"):
            task, layout = cfg.id, "dict keys: " + ", ".join(env.keys)
        else:
            task, layout = cfg.id, "flat"
        return TaskInfo(
            name,
            cfg.family,
            task,
            int(env.observation_space.shape[0]),
            int(env.action_space.shape[0]),
            float(env.action_space.low.min()),
            float(env.action_space.high.max()),
            episode_length(env),
            layout,
        )
    finally:
        env.close()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        prog="klperbench-tasks", description="List the tasks klperbench offers.", formatter_class=argparse.RawDescriptionHelpFormatter
    )  # the version line unwrapped
    p.add_argument(
        "--version", action="version", version=version_line(), help="print the versions of klperbench and its libraries, and exit"
    )
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = p.parse_args(argv)
    rows = []
    for name in config_names():
        try:
            rows.append(describe(name))
        except Exception as e:  # report a task that cannot be made here instead of hiding it
            print(f"klperbench-tasks: env={name} cannot be made here: {type(e).__name__}: {e}", file=sys.stderr)
    if args.markdown:
        print("| config (`env=`) | family | task | obs | act | action range | episode steps | observation |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(
                f"| `{r.name}` | {r.family} | {r.task} | {r.obs_dim} | {r.action_dim} | "
                f"[{r.action_low:g}, {r.action_high:g}] | {r.episode_steps} | {r.layout} |"
            )
    else:
        print(f"{'env=':20s} {'family':10s} {'task':26s} {'obs':>4s} {'act':>4s} {'steps':>6s}  observation")
        for r in rows:
            print(f"{r.name:20s} {r.family:10s} {r.task:26s} {r.obs_dim:4d} {r.action_dim:4d} {r.episode_steps:6d}  {r.layout}")
    print()
    for family, usage in GENERIC.items():
        print(f"{'' if not args.markdown else '- '}{family}: {usage}")


if __name__ == "__main__":
    main()
