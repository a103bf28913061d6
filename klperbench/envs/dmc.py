"""DeepMind Control Suite tasks as Gymnasium environments (klperbench's own adapter).

Why not shimmy: shimmy's DmControlCompatibilityV0 keeps the observation a dict (a FlattenObservation
wrapper then sorts keys alphabetically), reports the suite's time limit through `truncated` only for
some versions, and seeds by rebuilding the task; the adapter below is 100 lines that pin down exactly
the semantics the benchmark needs, with no extra dependency.

- Observation: one flat float32 vector, the entries of the task's observation dict concatenated in
  the order of `env.observation_spec()` (the order the task defines; `observation_keys()` lists it),
  each entry flattened in C order.
- Actions: a Box with the action spec's bounds; actions are clipped into them.
- Episode end: the suite ends every episode after its time limit (1,000 steps at the default control
  step) with discount 1: that is reported as `truncated`, so TD3 bootstraps through it. A step with
  discount 0 (a true terminal state) is reported as `terminated`.
- Seeding: `reset(seed=s)` re-seeds the task's RandomState in place, which draws the initial physics
  state, so the same seed gives the same first observations.
- `action_repeat` (default 1, off): each agent action is applied k times; rewards are summed and the
  episode is 1000/k agent steps long.
"""

from __future__ import annotations

import difflib
import logging
import os

import gymnasium as gym
import numpy as np

from klperbench.errors import ConfigError

# klperbench never renders; without this, importing dm_control probes GLFW and warns that there is
# no display. A MUJOCO_GL the user set (egl, osmesa) is kept.
os.environ.setdefault("MUJOCO_GL", "disable")
# Importing dm_control logs two INFO lines through absl (the OpenGL backend, MuJoCo's version) into
# every run's log; they say nothing about the run. Its warnings and errors still come through.
logging.getLogger("absl").setLevel(logging.WARNING)


def suite_tasks() -> list[tuple[str, str]]:
    from dm_control import suite

    return sorted(suite.ALL_TASKS)


def _check_task(domain: str, task: str) -> None:
    tasks = suite_tasks()
    if (domain, task) in tasks:
        return
    domains = sorted({d for d, _ in tasks})
    if domain not in domains:
        near = difflib.get_close_matches(domain, domains, n=5, cutoff=0.4) or domains
        raise ConfigError(
            f"env.domain={domain!r} is not a dm-control suite domain; near matches: {', '.join(near)} (all domains: {', '.join(domains)})"
        )
    in_domain = [t for d, t in tasks if d == domain]
    near = difflib.get_close_matches(task, in_domain, n=5, cutoff=0.3) or in_domain
    raise ConfigError(
        f"env.task={task!r} is not a task of domain {domain!r}; near matches: {', '.join(near)} "
        f"(all tasks of {domain}: {', '.join(in_domain)})"
    )


class DMCEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, domain: str, task: str, action_repeat: int = 1, seed: int | None = None):
        super().__init__()
        from dm_control import suite

        _check_task(domain, task)
        if action_repeat < 1:
            raise ConfigError(f"env.action_repeat must be >= 1, got {action_repeat}")
        self.domain, self.task, self.action_repeat = domain, task, int(action_repeat)
        self._env = suite.load(domain, task, task_kwargs={"random": seed})
        spec = self._env.action_spec()
        self.action_space = gym.spaces.Box(
            low=spec.minimum.astype(np.float32), high=spec.maximum.astype(np.float32), shape=spec.shape, dtype=np.float32
        )
        self._keys = list(self._env.observation_spec().keys())
        size = sum(int(np.prod(v.shape)) for v in self._env.observation_spec().values())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.spec_id = f"dmc/{domain}-{task}"

    def observation_keys(self) -> list[str]:
        return list(self._keys)

    def _flat(self, observation) -> np.ndarray:
        return np.concatenate([np.asarray(observation[k], dtype=np.float32).ravel() for k in self._keys])

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.task.random.seed(seed)
        ts = self._env.reset()
        return self._flat(ts.observation), {}

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low, self.action_space.high)
        reward = 0.0
        for _ in range(self.action_repeat):
            ts = self._env.step(action)
            reward += float(ts.reward or 0.0)
            if ts.last():
                break
        terminated = bool(ts.last() and ts.discount == 0.0)
        truncated = bool(ts.last() and not terminated)
        return self._flat(ts.observation), reward, terminated, truncated, {}

    def close(self):
        self._env.close()


def make_dmc(cfg, seed: int | None) -> gym.Env:
    """A DMCEnv for cfg.domain/cfg.task, with an optional shorter time limit (max_episode_steps)."""
    if not cfg.domain or not cfg.task:
        raise ConfigError("family dmc needs env.domain and env.task (e.g. env.domain=cheetah env.task=run)")
    env: gym.Env = DMCEnv(cfg.domain, cfg.task, action_repeat=int(cfg.action_repeat), seed=seed)
    if cfg.max_episode_steps is not None:
        env = gym.wrappers.TimeLimit(env, int(cfg.max_episode_steps))
    return env
