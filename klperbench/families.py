"""The task family of an env config (registry: entry-point group klperbench.families, chosen by
`env.family`), and what the command line and the runs ask of it: make a task and check it, say
whether a task exists or has goals, keep and restore its generators."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from klperbench import registry
from klperbench.envs import checked, route_mujoco_warnings


def family_of(env: Any) -> type:
    """The family class `env.family` names (a typed config, a DictConfig or a dict); a PluginError
    naming the valid families if there is none of that name, or it is broken."""
    name = env.get("family", "gymnasium") if hasattr(env, "get") else getattr(env, "family", "gymnasium")
    return registry.get("families", str(name))


def make_env(cfg: Any, seed: int | None = None) -> gym.Env:
    """The task of the env config `cfg`, made by its family and checked: a flat Box observation and
    bounded Box actions, its action space seeded. The config's values were checked by the family
    (`check_config`) where the run was composed: the preflight, or TrainingRun."""
    route_mujoco_warnings()
    family = family_of(cfg)
    return checked(family.make(cfg, seed), family.task(cfg), seed)


def task_exists(env: dict) -> bool:
    """Whether the task `env` (a resolved env config) names is one its family offers, without making it."""
    return family_of(env).exists(env)


def has_goals(env: dict) -> bool:
    """Whether the task `env` (a resolved env config) observes goals the replay can relabel."""
    return family_of(env).has_goals(env)


def random_state(cfg: Any, env: gym.Env) -> dict:
    """Every generator the task draws from, as plain Python values (for checkpoints)."""
    return family_of(cfg).random_state(env)


def set_random_state(cfg: Any, env: gym.Env, state: dict) -> None:
    family_of(cfg).set_random_state(env, state)
