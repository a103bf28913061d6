"""A task family: the tasks of one library (Gymnasium, dm-control, gymnasium-robotics, a plugin's),
as klperbench makes, names, lists and seeds them. Families are entry points of the group
`klperbench.families` (pyproject.toml), chosen by `env.family`; agents and strategies never see one.

A family declares:
    Config      its env keys: a dataclass subclassing EnvConfig (the keys every family has), with
                `family` defaulting to its entry-point name; `klperbench` refuses any other key
    identity    the keys that say which task a preset trains (`("id",)`, `("domain", "task")`)
    usage       klperbench-tasks' line for a task of the family that has no preset
    make        the task as a Gymnasium env with a flat float32 Box observation and a bounded Box
                action space (klperbench checks both after `make`), its generators seeded by `seed`
    task        the task's own name (`Hopper-v5`, `cheetah-run`), for messages and klperbench-tasks
and may declare `check_config`, `exists` (without making it), `has_goals` (relabel=her can relabel
it), `layout` (its observation, for klperbench-tasks), `presets` (env=<name> options a plugin adds;
the built-in families' are conf/env/*.yaml) and `random_state`/`set_random_state` (every generator
its tasks draw from, which a checkpoint keeps).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym

REQUIRED_METHODS = ("make", "task")


@dataclass
class EnvConfig:
    """The env keys of every family."""

    name: str = "hopper"  # the config option's name, used in run directory names and reports
    family: str = "gymnasium"  # the task family (entry-point group klperbench.families)
    max_episode_steps: int | None = None  # None: the task's own time limit
    start_steps: int | None = None  # None: the agent's; set where a task needs its own


class TaskFamily:
    """Base class of task families; subclasses implement `make` and `task`."""

    Config: ClassVar[type] = EnvConfig
    identity: ClassVar[tuple[str, ...]] = ()
    usage: ClassVar[str] = ""

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """Raise klperbench.errors.ConfigError for impossible values (default: none); called once by the
        command line's preflight for every job before any run starts, and once by TrainingRun."""

    @classmethod
    def make(cls, cfg: Any, seed: int | None) -> gym.Env:
        raise NotImplementedError

    @classmethod
    def task(cls, cfg: Any) -> str:
        raise NotImplementedError

    @classmethod
    def exists(cls, env: dict) -> bool:
        """Whether the task `env` (a resolved env config) names is one the family offers, found without
        making it (default: yes, and making it says otherwise)."""
        return True

    @classmethod
    def has_goals(cls, env: dict) -> bool:
        """Whether the task observes goals that the replay can relabel (replay/her.py; default: no)."""
        return False

    @classmethod
    def layout(cls, env: gym.Env) -> str:
        """The observation's layout, for klperbench-tasks (default: flat)."""
        return "flat"

    @classmethod
    def presets(cls) -> dict[str, dict]:
        """env=<name> presets the family adds, each its env keys (default: none)."""
        return {}

    @classmethod
    def random_state(cls, env: gym.Env) -> dict:
        """Every generator the task draws from, as plain Python values (for checkpoints): Gymnasium's
        `np_random`, from which its tasks draw initial states and goals."""
        return {"np_random": env.unwrapped.np_random.bit_generator.state}

    @classmethod
    def set_random_state(cls, env: gym.Env, state: dict) -> None:
        env.unwrapped.np_random.bit_generator.state = state["np_random"]
