"""Observation wrappers shared by the task families."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class Float32Observation(gym.ObservationWrapper):
    def __init__(self, env: gym.Env):
        super().__init__(env)
        s = env.observation_space
        self.observation_space = gym.spaces.Box(s.low.astype(np.float32), s.high.astype(np.float32), s.shape, np.float32)

    def observation(self, observation):
        return np.asarray(observation, dtype=np.float32)
