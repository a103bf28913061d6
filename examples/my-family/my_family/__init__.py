# my-family/my_family/__init__.py
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from klperbench.envs.family import EnvConfig, TaskFamily
from klperbench.errors import ConfigError


@dataclass
class PointMassConfig(EnvConfig):  # every field becomes env.<field>=... on the command line
    family: str = "pointmass"
    dims: int = 2  # the space the mass moves in
    friction: float = 0.1  # the share of its velocity lost per step


class PointMassEnv(gym.Env):
    """A mass at x with velocity v; the action is a force in [-1, 1]^dims, the reward -|x|. Episodes
    end by truncation at the time limit, so the agents bootstrap through it."""

    def __init__(self, dims: int, friction: float, limit: int):
        self.dims, self.friction, self.limit = dims, friction, limit
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2 * dims,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (dims,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)  # seeds self.np_random, the generator klperbench's checkpoints keep
        self.x, self.v, self.t = self.np_random.uniform(-1, 1, self.dims), np.zeros(self.dims), 0
        return self._obs(), {}

    def step(self, action):
        self.v = (1 - self.friction) * self.v + 0.05 * np.clip(action, -1, 1)
        self.x, self.t = self.x + self.v, self.t + 1
        return self._obs(), -float(np.linalg.norm(self.x)), False, self.t >= self.limit, {}

    def _obs(self):
        return np.concatenate([self.x, self.v]).astype(np.float32)


class PointMass(TaskFamily):
    """Point masses that learn to stop at the origin, in any number of dimensions."""

    Config = PointMassConfig
    identity = ("dims",)  # the keys that say which task a preset trains
    usage = "env=pointmass-2d env.dims=<n> env.name=<a name of its own>"

    @classmethod
    def check_config(cls, cfg):
        if cfg.dims < 1:
            raise ConfigError(f"env.dims must be >= 1, got {cfg.dims}")
        if not 0 <= cfg.friction < 1:
            raise ConfigError(f"env.friction must be in [0, 1), got {cfg.friction}")

    @classmethod
    def make(cls, cfg, seed):
        return PointMassEnv(int(cfg.dims), float(cfg.friction), int(cfg.max_episode_steps or 200))

    @classmethod
    def task(cls, cfg):
        return f"pointmass-{cfg.dims}d"

    @classmethod
    def presets(cls):
        return {"pointmass-2d": {"dims": 2}, "pointmass-5d": {"dims": 5}}
