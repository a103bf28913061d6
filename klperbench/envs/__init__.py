"""Environments: `make_env(cfg, seed)` returns a Gymnasium env with a Box action space.

Every task family is reached through one EnvConfig, so agents and strategies never see which family a
task came from. Family 'gymnasium' covers everything registered with `gymnasium.make`
(the MuJoCo -v5 tasks, LunarLander-v3 with continuous=True, ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

import logging

import gymnasium as gym
import numpy as np

from klperbench.errors import ConfigError


@dataclass
class EnvConfig:
    name: str = "hopper"  # the config option's name, used in run directory names
    id: str = "Hopper-v5"
    family: str = "gymnasium"
    kwargs: dict[str, Any] = field(default_factory=dict)
    max_episode_steps: Optional[int] = None  # None: the task's own time limit
    start_steps: Optional[int] = None  # None: the agent's; set where a task needs its own


FAMILIES = ("gymnasium",)


def _gymnasium_ids() -> list[str]:
    return sorted(gym.registry.keys())


def _near_matches(name: str, choices: list[str], n: int = 8) -> list[str]:
    import difflib

    close = difflib.get_close_matches(name, choices, n=n, cutoff=0.5)
    return close or choices[:n]


_mujoco_warnings_seen: set[str] = set()


def route_mujoco_warnings() -> None:
    """Send MuJoCo's warnings to Python logging (the run's log file), each distinct text once.

    By default MuJoCo appends them to MUJOCO_LOG.TXT in the current directory (e.g. Hopper-v5's
    deprecated 'settotalmass' at every make), and a run must write only into its own directory.
    """
    try:
        import mujoco
    except ImportError:
        return

    def warn(message: str) -> None:
        if message not in _mujoco_warnings_seen:
            _mujoco_warnings_seen.add(message)
            logging.getLogger("klperbench.mujoco").warning("%s", message.strip())

    mujoco.set_mju_user_warning(warn)


def make_env(cfg: EnvConfig, seed: int | None = None) -> gym.Env:
    """Build the task; checks that actions are continuous (Box) and observations flat Box."""
    route_mujoco_warnings()
    if cfg.family not in FAMILIES:
        raise ConfigError(f"env.family={cfg.family!r} is not a task family; choose one of {', '.join(FAMILIES)}")
    kwargs = dict(cfg.kwargs or {})
    if cfg.max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(cfg.max_episode_steps)
    try:
        env = gym.make(cfg.id, **kwargs)
    except gym.error.Error as e:
        if cfg.id not in gym.registry:
            near = ", ".join(_near_matches(cfg.id, _gymnasium_ids()))
            raise ConfigError(f"env.id={cfg.id!r} is not a registered Gymnasium environment; near matches: {near}") from None
        raise ConfigError(f"env.id={cfg.id!r} could not be made: {e}") from None
    except TypeError as e:
        raise ConfigError(f"env.id={cfg.id!r} rejected env.kwargs={kwargs}: {e}") from None
    if not isinstance(env.action_space, gym.spaces.Box):
        space = env.action_space
        env.close()
        raise ConfigError(
            f"env.id={cfg.id!r} has action space {space}; klperbench's agents (TD3, DDPG) need a continuous "
            "Box action space"
        )
    if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        space = env.observation_space
        env.close()
        raise ConfigError(f"env.id={cfg.id!r} has observation space {space}; a flat Box is needed")
    if not (np.all(np.isfinite(env.action_space.low)) and np.all(np.isfinite(env.action_space.high))):
        env.close()
        raise ConfigError(f"env.id={cfg.id!r} has unbounded actions {env.action_space}; TD3/DDPG need finite bounds")
    if seed is not None:
        env.action_space.seed(seed)
    return env
