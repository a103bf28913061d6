"""Environments: `make_env(cfg, seed)` returns a Gymnasium env with a flat Box observation and a
bounded Box action space, whatever family the task comes from, so agents and strategies never see
the family.

| family     | selected by                  | made by                                              |
|------------|------------------------------|------------------------------------------------------|
| gymnasium  | env.id (any registered id)   | gymnasium.make (MuJoCo -v5, LunarLander-v3, ...)      |
| dmc        | env.domain, env.task         | dm_control.suite through klperbench's adapter (dmc.py) |
| robotics   | env.id                       | gymnasium-robotics, goal dict flattened (robotics.py)  |
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from klperbench.envs.naming import near_matches
from klperbench.errors import ConfigError

# Under MUJOCO_GL=egl or osmesa, MuJoCo's renderer imports PyOpenGL, which logs "No OpenGL_accelerate
# module loaded" at INFO into every run's log, and into a finished run's log when a resume of it is
# refused (tests/test_resume.py). It says nothing about the run; PyOpenGL's warnings still come through.
logging.getLogger("OpenGL.acceleratesupport").setLevel(logging.WARNING)


@dataclass
class EnvConfig:
    name: str = "hopper"  # the config option's name, used in run directory names
    family: str = "gymnasium"  # gymnasium, dmc or robotics
    id: str | None = "Hopper-v5"  # gymnasium and robotics
    domain: str | None = None  # dmc
    task: str | None = None  # dmc
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to gymnasium.make
    max_episode_steps: int | None = None  # None: the task's own time limit
    start_steps: int | None = None  # None: the agent's; set where a task needs its own
    action_repeat: int = 1  # dmc only: apply each action this many times (off by default)
    # robotics only: dict-observation keys concatenated, in this order, into the flat observation
    obs_keys: list[str] = field(default_factory=lambda: ["observation", "desired_goal"])


FAMILIES = ("gymnasium", "dmc", "robotics")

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


def makeable_ids() -> list[str]:
    """The registered Gymnasium ids this install can make: without the MuJoCo -v2/-v3 ids, whose
    entry point is a stub raising that they need mujoco-py (which Gymnasium 1.x no longer supports)."""
    return sorted(k for k, spec in gym.registry.items() if not getattr(spec.entry_point, "__name__", "").startswith("_raise"))


def _make_gymnasium(cfg: EnvConfig, kwargs: dict) -> gym.Env:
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


def task_exists(env: dict) -> bool:
    """Whether the task `env` (a resolved env config) names is one its family offers, found without
    making it; imports the family's library, as making the task would."""
    if env.get("family") == "dmc":
        from klperbench.envs.dmc import suite_tasks

        return (env.get("domain"), env.get("task")) in suite_tasks()
    if env.get("family") == "robotics":
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
    return bool(env.get("id")) and env["id"] in gym.registry


def has_goals(env: dict) -> bool:
    """Whether the task `env` (a resolved env config) observes goals the replay can relabel: a
    gymnasium-robotics goal task whose flat observation holds desired_goal (env.obs_keys)."""
    if env.get("family") != "robotics" or not env.get("id"):
        return False
    from klperbench.envs.robotics import is_goal_task

    return "desired_goal" in list(env.get("obs_keys") or []) and is_goal_task(str(env["id"]))


def make_env(cfg: EnvConfig, seed: int | None = None) -> gym.Env:
    """Build the task and check that it is one TD3/DDPG can learn: flat Box observations, bounded
    Box actions."""
    route_mujoco_warnings()
    if cfg.family not in FAMILIES:
        raise ConfigError(f"env.family={cfg.family!r} is not a task family; choose one of {', '.join(FAMILIES)}")
    if cfg.action_repeat != 1 and cfg.family != "dmc":
        raise ConfigError(f"env.action_repeat={cfg.action_repeat} is only offered for family dmc")
    kwargs = dict(cfg.kwargs or {})
    if cfg.family == "dmc":
        from klperbench.envs.dmc import make_dmc  # imported on use: dm_control takes seconds to import

        env = make_dmc(cfg, seed)
    else:
        if cfg.max_episode_steps is not None:
            kwargs["max_episode_steps"] = int(cfg.max_episode_steps)
        if cfg.family == "robotics":
            from klperbench.envs.robotics import make_robotics  # on use: gymnasium-robotics is slow to import

            env = make_robotics(cfg, kwargs)
        else:
            env = _make_gymnasium(cfg, kwargs)
            if isinstance(env.observation_space, gym.spaces.Box) and env.observation_space.dtype != np.float32:
                from klperbench.envs.spaces import Float32Observation

                env = Float32Observation(env)  # MuJoCo tasks return float64; every family gives float32
    where = cfg.id if cfg.family != "dmc" else f"{cfg.domain}-{cfg.task}"
    if not isinstance(env.action_space, gym.spaces.Box):
        space = env.action_space
        env.close()
        raise ConfigError(
            f"env {where!r} has action space {space}; klperbench's agents (TD3, DDPG, SAC and plugins) act in a continuous Box action space"
        )
    if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        space = env.observation_space
        env.close()
        raise ConfigError(f"env {where!r} has observation space {space}; a flat Box is needed")
    if not (np.all(np.isfinite(env.action_space.low)) and np.all(np.isfinite(env.action_space.high))):
        env.close()
        raise ConfigError(f"env {where!r} has unbounded actions {env.action_space}; TD3/DDPG need finite bounds")
    if seed is not None:
        env.action_space.seed(seed)
    return env


def random_state(env: gym.Env) -> dict:
    """Every generator the task draws from, as plain Python values (for checkpoints).

    Gymnasium tasks (MuJoCo, Box2D, gymnasium-robotics) draw initial states and goals from
    `env.unwrapped.np_random`; dm-control tasks from `task.random`. Restoring these and resetting
    reproduces the episode that followed, which the checkpoint's episode replay relies on.
    """
    u = env.unwrapped
    state: dict = {"np_random": u.np_random.bit_generator.state}
    task = getattr(getattr(u, "_env", None), "task", None)
    if task is not None and hasattr(task, "random"):
        name, keys, pos, has_gauss, cached = task.random.get_state()
        state["task_random"] = [str(name), [int(k) for k in keys], int(pos), int(has_gauss), float(cached)]
    return state


def set_random_state(env: gym.Env, state: dict) -> None:
    u = env.unwrapped
    u.np_random.bit_generator.state = state["np_random"]
    if "task_random" in state:
        name, keys, pos, has_gauss, cached = state["task_random"]
        u._env.task.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
