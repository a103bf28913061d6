"""The RL step: one environment step of every member of a group and, after the random warm-up, one
update of every member. A solo run is a group of one; an ensemble of K steps its K members in lockstep.

    a_k = uniform(low, high)                       while step < start_steps      act
        = clip(pi_k(s_k) + N(0, (0.1 scale)^2))     after: one batched actor pass for the K members
                                                   (SAC: a sample of pi_k(.|s_k))
    s'_k, r_k, terminated_k, truncated_k = env_k.step(a_k)
    storage_k <- (s_k, a_k, r_k, s'_k, terminated_k)  bootstraps through truncated  store
                 (its episode ends at terminated or truncated; a goal task's achieved goal of s'_k)
    B_k = strategy_k.sample(b, ctx_k)              KLPER: one batched scoring pass  sample
    A_dot_k = pi_k(S_k) - A_k for kappa(B_k) etc.  the pre-update actors, computed   diagnose
                                                   over many updates at each flush
    td_error = update of the K members             one stacked TD3 / DDPG / SAC  update
    strategy_k.update(B_k.indices, td_error_k)     e.g. PER's priorities         feed back

Member k draws from its own generators only (member.py), so it takes exactly the steps its solo run
takes, up to the rounding of batched matmuls. Everything around the step (evaluation, flushing,
checkpoints, preemption) is in train.py; the step returns the values to record and writes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from klperbench import capabilities
from klperbench.member import Group, Member
from klperbench.replay.kl import trained_batch_diagnostics


@dataclass
class StepResult:
    """One member's step: the episode's metrics if it ended, the update's values, the strategy's
    batch (None during the warm-up), or why the member cannot go on: a NaN action (`error`), or an
    exception raised by its env, storage or strategy (`failure`)."""

    ended: dict = field(default_factory=dict)
    values: dict = field(default_factory=dict)
    batch: object | None = None
    diagnosis: tuple | None = None  # the inputs of the trained batch's KL diagnostic (`diagnose`)
    error: str | None = None
    failure: BaseException | None = None


def act(g: Group, step: int) -> np.ndarray:
    """The K behaviour actions (K, l): uniform during the warm-up, then the agents' exploration."""
    if step < g.members[0].run.train.start_steps:
        return np.stack([m.action_rng.uniform(m.env.action_space.low, m.env.action_space.high).astype(np.float32) for m in g.members])
    return g.training.explore(g.observations()).cpu().numpy()


def store(m: Member, step: int, action: np.ndarray) -> dict:
    """Step the env and store the transition. Only `terminated` ends bootstrapping: a time-limit cut
    (`truncated`) is stored as non-terminal with its true next observation. Returns the episode's
    metrics when it ended (else an empty dict)."""
    e = m.episode
    next_obs, reward, terminated, truncated, info = m.env.step(action)
    achieved = m.env.get_wrapper_attr("achieved_goal") if m.goals is not None else None  # of next_obs
    m.strategy.on_add(m.storage.add(e.obs, action, float(reward), next_obs, bool(terminated), bool(truncated), achieved))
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


def diagnose(batches: list, data: list, policy_actions: list, members: list) -> list[tuple | None]:
    """The inputs of the KL diagnostic of each member's trained batch: A_dot = pi(S) - A (Eq. 10) under
    the pre-update actor, and the agent's exploration_std after the update (for SAC, its spread on this
    batch under the pre-update policy). pi(S) is the strategy's own where it has one (`Batch.
    policy_actions`: KLPER, every update), else from the update's actor pass (every policy_delay-th TD3
    update, every DDPG and SAC update), so no extra actor pass is made; a member with neither gets None
    (its curves have a point every policy_delay updates). The values themselves are computed at the
    run's next flush, over many updates at once (`diagnostics_of`)."""
    out = []
    for b, d, pi, m in zip(batches, data, policy_actions, members):
        pi = b.policy_actions if b.policy_actions is not None else pi
        out.append(None if pi is None else (pi - d.action, m.agent.exploration_std))
    return out


def diagnostics_of(inputs: list[tuple], ref_var: torch.Tensor) -> dict[str, torch.Tensor]:
    """kappa, its mean and spread terms and the off-policy measure (kl.trained_batch_diagnostics) of
    n updates' `diagnose` inputs at once: {name: (n,)}. No off-policy measure where the agent declares
    no exploration_std."""
    stds = [x[1] for x in inputs]
    std = torch.stack([s.to(torch.float64) for s in stds]) if all(s is not None for s in stds) else None
    return trained_batch_diagnostics(torch.stack([x[0] for x in inputs]), ref_var, std)


def sample(g: Group, step: int, failures: dict) -> list:
    """Every member's Batch (None for a member whose strategy raised: its error is in `failures`).
    Strategies that score candidates (propose, then choose) get their scores from the group's
    batched passes over the members that need them: the policies' actions (KLPER), or the critics'
    TD errors (LaBER)."""
    contexts = [m.context(step) for m in g.members]
    for m in g.members:
        attempt(failures, m, m.storage.flush)
    proposals = {}
    for k, m in enumerate(g.members):
        if capabilities.of_strategy(type(m.strategy)).proposes and m not in failures:
            p = attempt(failures, m, lambda m=m, k=k: m.strategy.propose(m.run.agent.batch_size, contexts[k]))
            if p is not None:
                proposals[k] = p
    scores = policy_actions(g, {k: p.states for k, p in proposals.items() if p.states is not None})
    scores.update(g.training.td_errors({k: p.transitions for k, p in proposals.items() if p.transitions is not None}))
    return [
        None
        if m in failures
        else attempt(
            failures,
            m,
            lambda m=m, k=k: (
                m.strategy.choose(proposals[k], scores[k], contexts[k])
                if k in proposals
                else m.strategy.sample(m.run.agent.batch_size, contexts[k])
            ),
        )
        for k, m in enumerate(g.members)
    ]


def attempt(failures: dict, m: Member, work):
    """work() for member m; an exception there (a strategy's bug, a bad index) is m's failure
    alone: recorded in `failures`, returns None, and m leaves the group after this step."""
    try:
        return work()
    except Exception as e:
        failures[m] = e
        return None


def policy_actions(g: Group, states: dict[int, torch.Tensor]) -> dict[int, torch.Tensor]:
    """pi_k(states_k) for the listed members in the group's scoring precision (scoring_precision,
    else precision): one batched pass for a stack (member.StackedTraining.rank)."""
    return g.training.rank(states, g.scoring) if states else {}


def learn(g: Group, step: int) -> dict[Member, StepResult]:
    """Sample, update, diagnose, feed back, for every member; each result holds its values and Batch.
    A member whose strategy or storage raises leaves the group first; the others update without it."""
    failures: dict = {}
    batches = dict(zip(list(g.members), sample(g, step, failures)))
    data = {
        m: attempt(failures, m, lambda m=m, b=b: b.data if b.data is not None else m.rows.get(b.indices))
        for m, b in batches.items()
        if m not in failures
    }
    for m in failures:
        g.remove(m)
    members = list(g.members)
    out = {m: StepResult(failure=e) for m, e in failures.items()}
    if not members:
        return out
    batches, data = [batches[m] for m in members], [data[m] for m in members]
    result = g.training.update(data, [b.weights for b in batches])
    for k, e in result.failed.items():  # its strategy's critic loss failed: it updated on a zero loss, and leaves
        failures[members[k]] = e
    before = [None] * len(members) if result.policy_actions is None else list(result.policy_actions)
    diagnoses = diagnose(batches, data, before, members)
    for k, (m, batch) in enumerate(zip(members, batches)):
        values = {name: v[k] for name, v in result.metrics.items()}
        values.update({name: v for name, v in batch.info.items() if v.ndim == 0})
        out[m] = StepResult(values=values, batch=batch, diagnosis=diagnoses[k])
        attempt(failures, m, lambda m=m, batch=batch, k=k: m.strategy.update(batch.indices, result.td_error[k]))
    for m, e in failures.items():
        if m in g.members:  # its loss or its feedback failed: it updated this step, and leaves now
            g.remove(m)
            out[m] = StepResult(failure=e)
    return out


def rl_step(g: Group, step: int) -> dict[Member, StepResult]:
    """Env step `step` (0-based) of every member of g. A member whose action is NaN or inf, or whose
    env or strategy raises, leaves the group (its result says why); the others go on unchanged."""
    actions = act(g, step)
    results = {}
    for m, action in zip(list(g.members), actions):
        if np.isfinite(action).all():
            failures: dict = {}
            ended = attempt(failures, m, lambda m=m, action=action: store(m, step, action))
            results[m] = StepResult(ended=ended or {}, failure=failures.get(m))
        else:  # stop before a NaN action reaches the simulator
            results[m] = StepResult(error=f"training diverged: the actor's action became NaN or inf at env step {step}")
        if results[m].error is not None or results[m].failure is not None:
            g.remove(m)
    if not g.members or step < g.members[0].run.train.start_steps or len(g.members[0].storage) < 2:
        return results
    for m, learned in learn(g, step).items():
        results[m] = StepResult(results[m].ended, learned.values, learned.batch, learned.diagnosis, failure=learned.failure)
    return results
