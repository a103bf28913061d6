"""The RL step: one environment step of a member and, after the random warm-up, one update.

    a  = uniform(low, high)                        while step < start_steps      act
       = clip(pi(s) + N(0, (0.1 scale)^2))          after (agent.explore)
    s', r, terminated, truncated = env.step(a)
    storage <- (s, a, r, s', terminated)           bootstraps through truncated  store
    B = strategy.sample(b, ctx)                    indices, weights              sample
    kappa(B), its terms, off-policy measure        the pre-update actor          diagnose
    td_error = agent.update(B, weights)            TD3 / DDPG                    update
    strategy.update(B.indices, td_error)           e.g. PER's priorities         feed back

Everything around it (evaluation, flushing, checkpoints, preemption) is in train.py. The step
returns the values to record; it writes nothing itself.
"""

from __future__ import annotations

import numpy as np

from klperbench.errors import DivergenceError
from klperbench.member import Member
from klperbench.replay.base import SampleContext
from klperbench.replay.kl import trained_batch_diagnostics


def act(m: Member, step: int) -> np.ndarray:
    """The behaviour action: uniform during the warm-up, then the actor with exploration noise."""
    if step < m.run.train.start_steps:
        return m.action_rng.uniform(m.env.action_space.low, m.env.action_space.high).astype(np.float32)
    m._obs_host.numpy()[:] = m.episode.obs
    action = m.agent.explore(m._obs_host.to(m.device, non_blocking=True)).cpu().numpy()
    if not np.isfinite(action).all():  # stop before a NaN action reaches the simulator
        raise DivergenceError(f"training diverged: the actor's action became NaN or inf at env step {step}")
    return action


def store(m: Member, step: int, action: np.ndarray) -> dict:
    """Step the env and store the transition. Only `terminated` ends bootstrapping: a time-limit cut
    (`truncated`) is stored as non-terminal with its true next observation. Returns the episode's
    metrics when it ended (else an empty dict)."""
    e = m.episode
    next_obs, reward, terminated, truncated, info = m.env.step(action)
    m.strategy.on_add(m.storage.add(e.obs, action, float(reward), next_obs, bool(terminated)))
    e.actions.append(action)
    e.episode_return += float(reward)
    e.length += 1
    if not (terminated or truncated):
        e.obs = next_obs
        return {}
    ended = {"train/episode_return": e.episode_return, "train/episode_length": e.length}
    if "is_success" in info:
        ended["train/episode_success"] = float(info["is_success"])
    m.next_episode()
    return ended


def learn(m: Member, step: int) -> tuple[dict, object]:
    """Sample, diagnose, update, feed back. Returns the update's scalars and the strategy's Batch."""
    m.storage.flush()
    ctx = SampleContext(m.agent.act, m.agent.exploration_std, m.diag_var, step, m.run.train.total_steps, m.action_scale)
    batch = m.strategy.sample(m.run.agent.batch_size, ctx)
    data = batch.data if batch.data is not None else m.storage.get(batch.indices)
    diagnostics = trained_batch_diagnostics(batch, data.obs, data.action, m.agent.act, m.diag_var, m.agent.exploration_std)
    update = m.agent.update(data, batch.weights)
    m.strategy.update(batch.indices, update.td_error)
    values = {**update.metrics, **diagnostics}
    values.update({name: v for name, v in batch.info.items() if v.ndim == 0})
    return values, batch


def rl_step(m: Member, step: int) -> tuple[dict, dict, object | None]:
    """Env step `step` (0-based) of member m: (episode metrics, update metrics, batch or None)."""
    ended = store(m, step, act(m, step))
    if step < m.run.train.start_steps or len(m.storage) < 2:
        return ended, {}, None
    values, batch = learn(m, step)
    return ended, values, batch
