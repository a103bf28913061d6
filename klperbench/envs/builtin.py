"""The built-in task families: gymnasium, dmc and robotics (entry points of `klperbench.families`).
Each imports its library when a task is made, not with this module: dm-control and
gymnasium-robotics take seconds to import, and a run of another family never needs them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from klperbench.envs import makeable_ids
from klperbench.envs.family import EnvConfig, TaskFamily
from klperbench.envs.naming import near_matches
from klperbench.errors import ConfigError


@dataclass
class GymnasiumConfig(EnvConfig):
    """env keys of family gymnasium: any registered Gymnasium id."""

    family: str = "gymnasium"
    id: str | None = "Hopper-v5"
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to gymnasium.make


def _make_gymnasium(cfg: GymnasiumConfig, kwargs: dict) -> gym.Env:
    if not cfg.id:
        raise ConfigError("env.id is required for family gymnasium (e.g. env.id=Hopper-v5)")
    try:
        return gym.make(cfg.id, **kwargs)
    except gym.error.Error as e:
        if cfg.id not in gym.registry:
            near = ", ".join(near_matches(cfg.id, makeable_ids()))
            raise ConfigError(f"env.id={cfg.id!r} is not a registered Gymnasium environment; near matches: {near}") from None
        raise ConfigError(f"env.id={cfg.id!r} could not be made: {e}") from None
    except TypeError as e:
        raise ConfigError(f"env.id={cfg.id!r} rejected env.kwargs={kwargs}: {e}") from None


class GymnasiumFamily(TaskFamily):
    """Gymnasium's registered tasks: MuJoCo -v5, Box2D, classic control (a Box action space is needed)."""

    Config = GymnasiumConfig
    identity = ("id",)
    usage = "env=gymnasium env.id=<any Gymnasium id with Box actions>"

    @classmethod
    def make(cls, cfg: GymnasiumConfig, seed: int | None) -> gym.Env:
        kwargs = dict(cfg.kwargs or {})
        if cfg.max_episode_steps is not None:
            kwargs["max_episode_steps"] = int(cfg.max_episode_steps)
        env = _make_gymnasium(cfg, kwargs)
        if isinstance(env.observation_space, gym.spaces.Box) and env.observation_space.dtype != np.float32:
            from klperbench.envs.spaces import Float32Observation

            env = Float32Observation(env)  # MuJoCo tasks return float64; every family gives float32
        return env

    @classmethod
    def task(cls, cfg: GymnasiumConfig) -> str:
        return str(cfg.id)

    @classmethod
    def exists(cls, env: dict) -> bool:
        return bool(env.get("id")) and env["id"] in gym.registry


@dataclass
class DMCConfig(EnvConfig):
    """env keys of family dmc: a DeepMind Control Suite domain and task."""

    family: str = "dmc"
    domain: str | None = None
    task: str | None = None
    action_repeat: int = 1  # apply each action this many times (off by default)


class DMCFamily(TaskFamily):
    """DeepMind Control Suite tasks through klperbench's adapter (envs/dmc.py): a flat observation, the
    suite's time limit as truncation."""

    Config = DMCConfig
    identity = ("domain", "task")
    usage = "env=dmc env.domain=<domain> env.task=<task> (any suite task)"

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        repeat = cfg.get("action_repeat", 1) if hasattr(cfg, "get") else cfg.action_repeat
        if not repeat >= 1:
            raise ConfigError(f"env.action_repeat must be >= 1, got {repeat}")

    @classmethod
    def make(cls, cfg: DMCConfig, seed: int | None) -> gym.Env:
        from klperbench.envs.dmc import make_dmc  # imported on use: dm_control takes seconds to import

        return make_dmc(cfg, seed)

    @classmethod
    def task(cls, cfg: DMCConfig) -> str:
        return f"{cfg.domain}-{cfg.task}"

    @classmethod
    def exists(cls, env: dict) -> bool:
        from klperbench.envs.dmc import suite_tasks

        return (env.get("domain"), env.get("task")) in suite_tasks()

    @classmethod
    def layout(cls, env: gym.Env) -> str:
        return "dict keys: " + ", ".join(env.unwrapped.observation_keys())

    @classmethod
    def random_state(cls, env: gym.Env) -> dict:
        """Gymnasium's np_random and the suite task's RandomState, which draws its initial states."""
        state = super().random_state(env)
        name, keys, pos, has_gauss, cached = env.unwrapped._env.task.random.get_state()
        state["task_random"] = [str(name), [int(k) for k in keys], int(pos), int(has_gauss), float(cached)]
        return state

    @classmethod
    def set_random_state(cls, env: gym.Env, state: dict) -> None:
        super().set_random_state(env, state)
        name, keys, pos, has_gauss, cached = state["task_random"]
        env.unwrapped._env.task.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))


@dataclass
class RoboticsConfig(EnvConfig):
    """env keys of family robotics: a gymnasium-robotics id."""

    family: str = "robotics"
    id: str | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to gymnasium.make
    # dict-observation keys concatenated, in this order, into the flat observation
    obs_keys: list[str] = field(default_factory=lambda: ["observation", "desired_goal"])


class RoboticsFamily(TaskFamily):
    """gymnasium-robotics: Fetch, the mazes, Adroit; a goal task's dict observation flattened (envs/robotics.py)."""

    Config = RoboticsConfig
    identity = ("id",)
    usage = "env=robotics env.id=<any gymnasium-robotics id>"

    @classmethod
    def make(cls, cfg: RoboticsConfig, seed: int | None) -> gym.Env:
        from klperbench.envs.robotics import make_robotics  # on use: gymnasium-robotics is slow to import

        kwargs = dict(cfg.kwargs or {})
        if cfg.max_episode_steps is not None:
            kwargs["max_episode_steps"] = int(cfg.max_episode_steps)
        return make_robotics(cfg, kwargs)

    @classmethod
    def task(cls, cfg: RoboticsConfig) -> str:
        return str(cfg.id)

    @classmethod
    def exists(cls, env: dict) -> bool:
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        return bool(env.get("id")) and env["id"] in gym.registry

    @classmethod
    def has_goals(cls, env: dict) -> bool:
        """A goal task whose flat observation holds desired_goal (env.obs_keys)."""
        if not env.get("id"):
            return False
        from klperbench.envs.robotics import is_goal_task

        return "desired_goal" in list(env.get("obs_keys") or []) and is_goal_task(str(env["id"]))

    @classmethod
    def layout(cls, env: gym.Env) -> str:
        return "dict keys: " + ", ".join(env.keys) if hasattr(env, "keys") else "flat"
