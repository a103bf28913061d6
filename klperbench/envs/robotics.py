"""gymnasium-robotics goal tasks, sparse (with hindsight relabelling, `relabel=her`) or dense.

A dict observation {observation, achieved_goal, desired_goal} is flattened into one float32 vector
of the keys in `env.obs_keys`, in that order (default: observation, desired_goal; the achieved goal
is left out because it is a function of the observation: the gripper or object position for Fetch,
the first two entries of the observation for the mazes). `info["is_success"]` passes through, and
the training loop logs the success rate beside the return. The wrapper keeps the achieved goal of
the latest observation and the desired goal's place in the flat vector (`goal_spec`, envs/goals.py)
for the replay's relabelling.

Fetch under mujoco >= 3.17: gymnasium-robotics 1.4.2's `mujoco_utils.set_joint_qpos` (and its three
siblings) test `model.jnt_type[j] in (mjJNT_HINGE, mjJNT_SLIDE)`; since mujoco 3.17 the enum's
`__eq__` with a numpy.int32 is False (while `numpy.int32(2) == mjJNT_SLIDE` is True), so Fetch's
reset fails an assertion. `patch_joint_type_comparison()` gives that module a view of `mujoco` whose
`mjtJoint` members are plain ints, for which both comparison orders hold; nothing else changes.

The mazes (gymnasium-robotics 1.4.2) write their generated model to `<tempdir>/ant_maze<time>.xml` (or
point_maze) and never delete it: one file per environment made, hundreds in a sweep. MuJoCo reads the
file once, while the environment is made, so `remove_maze_xml` deletes it right after.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
import types

import gymnasium as gym
import numpy as np

from klperbench.envs.goals import GoalSpec
from klperbench.envs.naming import near_matches
from klperbench.envs.spaces import Float32Observation
from klperbench.errors import ConfigError


def patch_joint_type_comparison() -> bool:
    """Apply the fix above if this mujoco has the enum comparison change; True if applied."""
    import mujoco
    from gymnasium_robotics.utils import mujoco_utils

    if mujoco.mjtJoint.mjJNT_SLIDE == np.int32(int(mujoco.mjtJoint.mjJNT_SLIDE)):
        return False  # comparisons work both ways: nothing to fix
    if isinstance(mujoco_utils.mujoco, _MujocoWithIntJointTypes):
        return True

    mujoco_utils.mujoco = _MujocoWithIntJointTypes()
    return True


class _MujocoWithIntJointTypes(types.ModuleType):
    """The mujoco module, except that mjtJoint's members are ints."""

    def __init__(self):
        import mujoco

        super().__init__("mujoco")
        names = [n for n in dir(mujoco.mjtJoint) if n.startswith("mjJNT_")]
        self.mjtJoint = types.SimpleNamespace(**{n: int(getattr(mujoco.mjtJoint, n)) for n in names})

    def __getattr__(self, name):
        import mujoco

        return getattr(mujoco, name)


class FlattenGoal(gym.ObservationWrapper):
    """Concatenate the listed keys of a dict observation into one float32 vector."""

    def __init__(self, env: gym.Env, keys: list[str]):
        super().__init__(env)
        space = env.observation_space
        missing = [k for k in keys if k not in space.spaces]
        if missing:
            raise ConfigError(
                f"env.obs_keys: {missing} not in the observation of {env.spec.id if env.spec else env}; it has {list(space.spaces)}"
            )
        self.keys = list(keys)
        sizes = [int(np.prod(space.spaces[k].shape)) for k in keys]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (sum(sizes),), np.float32)
        self.goal_spec = None  # GoalSpec where the flat observation holds the desired goal
        if "desired_goal" in self.keys and "achieved_goal" in space.spaces and hasattr(env.unwrapped, "compute_reward"):
            start = sum(sizes[: self.keys.index("desired_goal")])
            dim = sizes[self.keys.index("desired_goal")]
            self.goal_spec = GoalSpec(slice(start, start + dim), dim, env.unwrapped)
        self.achieved_goal = None  # of the latest observation (its s' after a step)

    def observation(self, observation):
        if "achieved_goal" in observation:
            self.achieved_goal = np.asarray(observation["achieved_goal"], dtype=np.float32).ravel()
        return np.concatenate([np.asarray(observation[k], dtype=np.float32).ravel() for k in self.keys])


class SuccessInfo(gym.Wrapper):
    """Report success as info["is_success"] (Fetch's key) also for the tasks that call it "success"
    (the mazes, Adroit), as a float 0/1."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if "is_success" not in info and "success" in info:
            info = {**info, "is_success": float(info["success"])}
        return obs, reward, terminated, truncated, info


def remove_maze_xml(env: gym.Env) -> None:
    """Delete the model file a maze wrote to the temporary directory (read already: see above)."""
    path = getattr(env.unwrapped, "tmp_xml_file_path", None)
    if path and os.path.dirname(os.path.abspath(path)) == os.path.abspath(tempfile.gettempdir()):
        try:
            os.remove(path)
        except FileNotFoundError:
            pass


def is_goal_task(env_id: str) -> bool:
    """Whether a gymnasium-robotics id is a goal task (its class a GoalEnv: Fetch, the mazes; not
    Adroit), found from its entry point without making it."""
    with contextlib.redirect_stderr(io.StringIO()):  # its import notice (on Adroit's v1 rewards) is the runs' to print
        import gymnasium_robotics
    from gymnasium_robotics.core import GoalEnv

    gym.register_envs(gymnasium_robotics)
    spec = gym.registry.get(env_id)
    if spec is None:
        return False
    entry = spec.entry_point
    if isinstance(entry, str):
        module, _, attr = entry.partition(":")
        import importlib

        entry = getattr(importlib.import_module(module), attr)
    return isinstance(entry, type) and issubclass(entry, GoalEnv)


def make_robotics(cfg, kwargs: dict) -> gym.Env:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    patch_joint_type_comparison()
    if not cfg.id:
        raise ConfigError("family robotics needs env.id (e.g. env.id=FetchReachDense-v4)")
    if cfg.id not in gym.registry:
        robotics_ids = [k for k, v in gym.registry.items() if "gymnasium_robotics" in str(v.entry_point)]
        raise ConfigError(
            f"env.id={cfg.id!r} is not a gymnasium-robotics task; near matches: {', '.join(near_matches(cfg.id, robotics_ids))}"
        )
    try:
        env = gym.make(cfg.id, **kwargs)
    except TypeError as e:
        raise ConfigError(f"env.id={cfg.id!r} rejected env.kwargs={kwargs}: {e}") from None
    remove_maze_xml(env)
    env = SuccessInfo(env)
    if isinstance(env.observation_space, gym.spaces.Dict):
        return FlattenGoal(env, list(cfg.obs_keys))
    return Float32Observation(env)
