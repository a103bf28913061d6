"""`klperbench-tasks`: every offered task with its family, observation and action sizes, episode
length and observation layout, measured by making each one.

    klperbench-tasks              a plain table
    klperbench-tasks --markdown   README.md's table
    klperbench-tasks --goals      the goal tasks only (those relabel=her can relabel)
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass
from importlib import resources

from klperbench import families, registry, version_line
from klperbench.cli.compose import env_configs
from klperbench.envs.goals import goal_spec
from klperbench.envs.naming import names_itself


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
    goal_dim: int = 0  # the desired goal's size on a goal task (relabel=her), 0 without goals


def presets() -> dict[str, dict]:
    """Every env=<name> preset that names one task, with its env keys as written: conf/env/*.yaml (the
    built-in families') and each task family's own `presets()`; not the generic presets
    (env=gymnasium env.id=...), which name a task only with the user's keys."""
    import yaml

    folder = resources.files("klperbench.conf").joinpath("env")
    found = {f.name[: -len(".yaml")]: yaml.safe_load(f.read_text()) or {} for f in folder.iterdir() if f.name.endswith(".yaml")}
    for name, entry in registry.discover()["families"].items():
        if entry.error is None and entry.cls is not None:
            found.update({preset: {"name": preset, "family": name, **keys} for preset, keys in entry.cls.presets().items()})
    return {name: env for name, env in sorted(found.items()) if not names_itself(env)}


def goal_presets() -> list[str]:
    """The env presets that are goal tasks, read from their keys (with their family's defaults) without making them."""
    out = []
    for name, env in presets().items():
        family = families.family_of(env)
        if family.has_goals({**dataclasses.asdict(family.Config()), **env}):
            out.append(name)
    return out


def usages() -> dict[str, str]:
    """Each usable task family's line for a task it has no preset of."""
    found = registry.discover()["families"]
    return {name: e.cls.usage for name, e in found.items() if e.error is None and e.cls is not None and e.cls.usage}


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


def describe(name: str, cfg) -> TaskInfo:
    """What making env=NAME (its config `cfg`) gives."""
    family = families.family_of(cfg)
    env = families.make_env(cfg, seed=0)
    try:
        return TaskInfo(
            name,
            cfg.family,
            family.task(cfg),
            int(env.observation_space.shape[0]),
            int(env.action_space.shape[0]),
            float(env.action_space.low.min()),
            float(env.action_space.high.max()),
            episode_length(env),
            family.layout(env),
            goal_spec(env).goal_dim if goal_spec(env) else 0,
        )
    finally:
        env.close()


def goal_text(r: TaskInfo) -> str:
    """'3-d' for a goal task's desired goal, '-' for a task without goals."""
    return f"{r.goal_dim}-d" if r.goal_dim else "-"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        prog="klperbench-tasks", description="List the tasks klperbench offers.", formatter_class=argparse.RawDescriptionHelpFormatter
    )  # the version line unwrapped
    p.add_argument(
        "--version", action="version", version=version_line(), help="print the versions of klperbench and its libraries, and exit"
    )
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.add_argument("--goals", action="store_true", help="only the goal tasks (relabel=her relabels their goals)")
    args = p.parse_args(argv)
    rows = []
    with env_configs() as env_config:
        for name in goal_presets() if args.goals else list(presets()):
            try:
                rows.append(describe(name, env_config(name)))
            except Exception as e:  # report a task that cannot be made here instead of hiding it
                print(f"klperbench-tasks: env={name} cannot be made here: {type(e).__name__}: {e}", file=sys.stderr)
    if args.markdown:
        print("| config (`env=`) | family | task | obs | act | action range | episode steps | goal | observation |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(
                f"| `{r.name}` | {r.family} | {r.task} | {r.obs_dim} | {r.action_dim} | "
                f"[{r.action_low:g}, {r.action_high:g}] | {r.episode_steps} | {goal_text(r)} | {r.layout} |"
            )
    else:
        print(f"{'env=':20s} {'family':10s} {'task':26s} {'obs':>4s} {'act':>4s} {'steps':>6s} {'goal':>5s}  observation")
        for r in rows:
            print(
                f"{r.name:20s} {r.family:10s} {r.task:26s} {r.obs_dim:4d} {r.action_dim:4d} {r.episode_steps:6d} "
                f"{goal_text(r):>5s}  {r.layout}"
            )
    print()
    for family, usage in usages().items():
        print(f"{'' if not args.markdown else '- '}{family}: {usage}")


if __name__ == "__main__":
    main()
