"""Environments: the task families (family.py: what a family declares) and the checks every task
passes, a flat Box observation and a bounded Box action space, whatever family it comes from, so
agents and strategies never see the family. The built-in families (builtin.py),
entry points of `klperbench.families`:

| family     | selected by                  | made by                                              |
|------------|------------------------------|------------------------------------------------------|
| gymnasium  | env.id (any registered id)   | gymnasium.make (MuJoCo -v5, LunarLander-v3, ...)      |
| dmc        | env.domain, env.task         | dm_control.suite through klperbench's adapter (dmc.py) |
| robotics   | env.id                       | gymnasium-robotics, goal dict flattened (robotics.py)  |
"""

from __future__ import annotations

import logging

import gymnasium as gym
import numpy as np

from klperbench.envs.family import EnvConfig, TaskFamily
from klperbench.errors import ConfigError

# Under MUJOCO_GL=egl or osmesa, MuJoCo's renderer imports PyOpenGL, which logs "No OpenGL_accelerate
# module loaded" at INFO into every run's log, and into a finished run's log when a resume of it is
# refused (tests/run/test_resume.py). It says nothing about the run; PyOpenGL's warnings still come through.
logging.getLogger("OpenGL.acceleratesupport").setLevel(logging.WARNING)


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


def checked(env: gym.Env, where: str, seed: int | None) -> gym.Env:
    """`env` if it is one the agents can learn, a flat Box observation and bounded Box actions, its
    action space seeded; else a ConfigError naming the task (and `env` closed)."""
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


__all__ = ["EnvConfig", "TaskFamily", "checked", "makeable_ids", "route_mujoco_warnings"]
