"""What a goal task offers its replay: where the desired goal sits in the flat observation, the goal
each step achieved, and the task's own reward and termination as functions of (achieved, desired).

gymnasium-robotics' goal tasks (Fetch, the mazes) observe a dict {observation, achieved_goal,
desired_goal}; envs/robotics.py flattens it for the agents (FlattenGoal). Hindsight relabelling
(replay/rows.py) needs three things the flat vector hides, and `GoalSpec` holds them:

    desired_goal of a state    = s[goal_slice]
    r(s, a, s' | g)            = env.compute_reward(achieved_goal(s'), g, info)
    terminated(s, a, s' | g)   = env.compute_terminated(achieved_goal(s'), g, info)

The achieved goal of each s' is stored beside the row (replay/storage.py). `compute_reward` is
vectorised in every gymnasium-robotics task (a batch axis in front); `compute_terminated` is not in
the mazes (one bool for the whole batch), so it is called row by row where a batch call does not
return one value per row.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GoalSpec:
    """A goal task's layout and functions (module doc). `env` is the unwrapped task."""

    goal_slice: slice  # the desired goal's columns in the flat observation
    goal_dim: int
    env: object

    def rewards(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """r = compute_reward(achieved_goal(s'), g) for rows (n, goal_dim) -> (n,) float32."""
        out = np.asarray(self.env.compute_reward(achieved, desired, _infos(len(achieved))), dtype=np.float32)
        if out.shape != (len(achieved),):
            raise ValueError(f"{type(self.env).__name__}.compute_reward gave shape {out.shape} for {len(achieved)} goals")
        return out

    def terminations(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """terminated = compute_terminated(achieved_goal(s'), g) for rows (n, goal_dim) -> (n,) float32;
        zeros for a task without compute_terminated (gymnasium-robotics' GoalEnv has it)."""
        fn = getattr(self.env, "compute_terminated", None)
        if fn is None:
            return np.zeros(len(achieved), dtype=np.float32)
        out = np.asarray(fn(achieved, desired, _infos(len(achieved))))
        if out.shape != (len(achieved),):  # not vectorised (the mazes): one call a row
            out = np.array([bool(fn(a, d, {})) for a, d in zip(achieved, desired)])
        return out.astype(np.float32)


@functools.lru_cache(maxsize=8)
def _infos(n: int) -> np.ndarray:
    """The `info` argument of a batched call: one empty dict a row, as stable-baselines3's HER passes
    its stored infos (gymnasium-robotics' tasks read none); made once per batch size."""
    out = np.empty(n, dtype=object)
    out[:] = [{} for _ in range(n)]
    out.flags.writeable = False
    return out


def goal_spec(env) -> GoalSpec | None:
    """The GoalSpec of an env made by make_env, or None for a task without goals (or whose flat
    observation leaves the desired goal out: env.obs_keys without desired_goal)."""
    try:
        return env.get_wrapper_attr("goal_spec")
    except AttributeError:
        return None
