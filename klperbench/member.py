"""One learner: an agent, its replay (storage + strategy) and its own training and evaluation
environments, built from one typed run config; and a Group, K members trained in lockstep. The RL
step (rl.py) works on a group: a solo run is a group of one, an ensemble a group of K.

Every generator a member draws from is derived from its run seed (`derived_seeds`), so a member's
streams do not depend on what else runs in the process.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from klperbench import capabilities
from klperbench.agents.base import ActionSpec, UpdateResult, full
from klperbench.agents.stack import autocast
from klperbench.config import RunConfig, scoring_precision
from klperbench.envs.goals import goal_spec
from klperbench.errors import CheckpointError, ConfigError
from klperbench.families import make_env, random_state, set_random_state
from klperbench.replay.base import SampleContext
from klperbench.replay.kl import isotropic_variance
from klperbench.replay.rows import ReplayRows
from klperbench.replay.storage import Storage, Transitions, stack_transitions


def derived_seeds(seed: int, n: int) -> list[int]:
    """Independent 63-bit seeds for the run's generators, all derived from the run seed."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(n, dtype=np.uint64) >> np.uint64(1)]


def run_label(run) -> str:
    """How logs name a run: agent/strategy/task/seed (from a typed or a plain config)."""
    return f"{run.agent.name}/{run.buffer.name}/{run.env.name}/seed{run.seed}"


@dataclass
class Episode:
    """The training episode in progress, as a checkpoint needs it (see `Member.restore_env`)."""

    obs: np.ndarray
    start_rng: dict | None = None  # the env's generators just before the reset that began it; None: reset(seed)
    actions: list = field(default_factory=list)
    episode_return: float = 0.0
    length: int = 0


class Member:
    """The parts of one run. `run` is the typed config (RunConfig with the agent's and strategy's
    own Config dataclasses inside); `agent_cls`/`strategy_cls` come from the registry."""

    def __init__(self, run: RunConfig, agent_cls: type, strategy_cls: type, device: torch.device, relabeller_cls: type | None = None):
        self.run, self.device = run, device
        self.seed = seed = run.seed
        s_env, s_actions, s_agent, s_strategy, s_torch, s_relabel = derived_seeds(seed, 6)  # the first 5 as before
        self.env_seed, self.eval_seed = s_env % 2**31, (s_env + 1) % 2**31
        self.env = make_env(run.env, seed=self.env_seed)
        self.eval_env = make_env(run.env, seed=self.eval_seed)
        self.obs_dim = int(np.prod(self.env.observation_space.shape))
        low = torch.as_tensor(self.env.action_space.low, dtype=torch.float32)
        high = torch.as_tensor(self.env.action_space.high, dtype=torch.float32)
        self.action_dim = low.shape[0]
        self.action_scale = ((high - low) / 2).to(device)  # TD3's max_action, per dimension

        torch.manual_seed(s_torch)  # network initialisation
        self.agent = agent_cls(run.agent, self.obs_dim, ActionSpec(low, high), device, torch.Generator(device).manual_seed(s_agent))
        if run.precision == "fp64":
            self.agent.to_dtype(torch.float64)
        self.goals = goal_spec(self.env)  # None: a task without goals
        self.storage = Storage(run.strategy.capacity, self.obs_dim, self.action_dim, device, self.goals.goal_dim if self.goals else 0)
        self.rows = replay_rows(self.storage, run, relabeller_cls, self.goals, torch.Generator().manual_seed(s_relabel))
        self.strategy = strategy_cls(run.strategy, self.rows, torch.Generator(device).manual_seed(s_strategy), seed)
        self.action_rng = np.random.default_rng(s_actions)  # the uniform-random warm-up actions
        self.diag_var = isotropic_variance(run.log.kl_sigma, self.action_dim, device)  # KL diagnostic reference
        self.label = run_label(run)
        self.episode: Episode | None = None
        # the agent's TD errors for a strategy that scores by them (LaBER), where it offers them; read once
        self.td_errors = self.agent.td_errors if capabilities.of_agent(agent_cls).has("td_errors") else None

    def start(self) -> None:
        """The first training episode of a fresh run."""
        obs, _ = self.env.reset(seed=self.env_seed)
        self.episode = Episode(np.array(obs, dtype=np.float32))

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()

    def context(self, step: int) -> SampleContext:
        """What the strategy may know at env step `step` (replay/base.py); its policy runs in the run's
        scoring precision (bf16 autocast where that is bf16: `policy`)."""
        return SampleContext(
            self.policy,
            self.agent.exploration_std,
            self.diag_var,
            step,
            self.run.train.total_steps,
            self.action_scale,
            self.td_errors,
            self.run.train.start_steps,
        )

    @property
    def policy(self):
        """The agent's `act` for strategies: itself in fp32 and fp64, under bf16 autocast (its
        output made float32) where the run's scoring precision is bf16."""
        if scoring_precision(self.run) != "bf16":
            return self.agent.act

        def act_bf16(obs: torch.Tensor) -> torch.Tensor:
            with autocast("bf16", self.device):
                return full(self.agent.act(obs))

        return act_bf16

    # -- checkpoint state -------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The member's part of a checkpoint (checkpoint.py): agent, storage, strategy, its own
        generator and the episode in progress."""
        e = self.episode
        return {
            "agent": self.agent.state_dict(),
            "storage": self.storage.state_dict(),
            "strategy": self.strategy.state_dict(),
            **({"rows": self.rows.state_dict()} if self.rows is not self.storage else {}),
            "actions_rng": self.action_rng.bit_generator.state,
            "episode": {
                "obs": torch.from_numpy(np.array(e.obs, dtype=np.float32)),
                "start_rng": e.start_rng,
                "actions": torch.from_numpy(np.array(e.actions, dtype=np.float32).reshape(len(e.actions), self.action_dim)),
                "return": e.episode_return,
                "length": e.length,
            },
        }

    def load_state_dict(self, state: dict, step: int) -> None:
        self.agent.load_state_dict(state["agent"])
        self.storage.load_state_dict(state["storage"])
        self.strategy.load_state_dict(state["strategy"])
        if self.rows is not self.storage:
            self.rows.load_state_dict(state.get("rows", {}))
        self.action_rng.bit_generator.state = state["actions_rng"]
        ep = state["episode"]
        self.episode = Episode(ep["obs"].numpy(), ep["start_rng"], list(ep["actions"].numpy()), float(ep["return"]), int(ep["length"]))
        self.restore_env(step)

    def restore_env(self, step: int) -> None:
        """Bring the training env to where it was at the checkpoint without pickling a simulator.

        The env's generators were saved just before the reset that began the current episode, and the
        episode's actions since; resetting with those generators and replaying the actions gives the
        same simulator state (MuJoCo, Box2D and dm-control step deterministically), which is checked
        against the observation the checkpoint holds.
        """
        episode = self.episode
        obs, _ = self.env.reset(seed=self.env_seed)
        if episode.start_rng is not None:
            set_random_state(self.run.env, self.env, episode.start_rng)
            obs, _ = self.env.reset()
        for action in episode.actions:
            obs = self.env.step(action)[0]
        if not np.array_equal(np.asarray(obs, dtype=np.float32), episode.obs):
            raise CheckpointError(
                f"replaying the {len(episode.actions)} actions of the episode in progress at step {step} did not "
                f"reproduce its observation: env {self.run.env.name!r} is not deterministic given its seed, so this "
                "run cannot be resumed exactly; delete its checkpoints/ to start over"
            )

    def next_episode(self) -> None:
        """Reset the training env after an episode ended, saving its generators first (for resume)."""
        start_rng = random_state(self.run.env, self.env)
        obs, _ = self.env.reset()
        self.episode = Episode(obs, start_rng)


def replay_rows(storage: Storage, run: RunConfig, relabeller_cls: type | None, goals, generator: torch.Generator):
    """What the strategy samples from: the storage itself for one-step rows with their stored goals
    (nothing added to a run without n-step or relabelling), else ReplayRows over it (replay/rows.py)."""
    relabel = relabeller_cls is not None and relabeller_cls.relabels  # a Relabeller subclass (registry)
    n_step = int(getattr(run.strategy, "n_step", 1))
    if not relabel and n_step == 1:
        return storage
    if relabel and goals is None:
        raise ConfigError(
            f"relabel={run.relabel.name} needs a goal task; {run.env.name!r} has no goals (klperbench-tasks --goals lists them)"
        )
    relabeller = relabeller_cls(run.relabel, storage, generator) if relabel else None
    return ReplayRows(storage, n_step, run.agent.gamma, relabeller, goals if relabel else None)


def stackable(agent) -> bool:
    """Agents that declare a stacked update (agents/stack.py; capabilities.py): TD3, DDPG, SAC and
    their subclasses. Other agents (plugins) train in a group one member at a time."""
    return capabilities.of_agent(type(agent)).has("stacked")


def batch_weights(weights: list, data: list, device: torch.device) -> torch.Tensor | None:
    """The K strategies' loss weights as one (K, b) tensor (ones for a member without), or None if no
    member has any."""
    if all(w is None for w in weights):
        return None
    return torch.stack([w if w is not None else torch.ones(len(d), device=device) for w, d in zip(weights, data)])


class CriticLossError(Exception):
    """A strategy's `critic_loss` returned the wrong shape or a NaN or inf (the member leaves its group)."""


def custom_critic_loss(strategy) -> bool:
    """Whether a strategy (an instance or its class) supplies its own per-sample critic loss (LAP, PAL; replay/base.py)."""
    return "custom_losses" in capabilities.of_strategy(strategy if isinstance(strategy, type) else type(strategy)).needs


def checked_loss(strategy, errors: torch.Tensor) -> torch.Tensor:
    """strategy.critic_loss(errors (C, b)) -> (b,), or CriticLossError naming the strategy."""
    name = getattr(strategy.cfg, "name", type(strategy).__name__)
    out = strategy.critic_loss(errors)
    if not isinstance(out, torch.Tensor) or out.shape != errors.shape[1:]:
        shape = tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__
        raise CriticLossError(
            f"buffer={name}: critic_loss returned {shape} for TD errors of shape {tuple(errors.shape)}; "
            f"it must return one loss per sample, shape {tuple(errors.shape[1:])}"
        )
    if not torch.isfinite(out).all():
        raise CriticLossError(f"buffer={name}: critic_loss returned a NaN or inf")
    return out


def critic_loss_of(strategies: list, failed: dict):
    """The per-sample critic loss of K members (errors (K, C, b) -> (K, b)): each member's strategy's
    own, the squared TD error for the others; None where no strategy has its own. A member whose loss
    fails is recorded in `failed` and trains on a zero loss this update, so the others' updates are
    those of their solo runs; the member leaves the group after it (rl.learn)."""
    if not any(custom_critic_loss(s) for s in strategies):
        return None

    def per_sample(errors: torch.Tensor) -> torch.Tensor:
        rows = []  # the default rows are placeholders: the agent takes those members' plain loss (`custom`)
        for k, s in enumerate(strategies):
            if not custom_critic_loss(s):
                rows.append(errors[k].pow(2).sum(0))
                continue
            try:
                rows.append(checked_loss(s, errors[k]))
            except Exception as e:  # the strategy's bug: its member's alone
                failed[k] = e
                rows.append(torch.zeros_like(errors[k][0]).detach())
        return torch.stack(rows)

    per_sample.custom = [custom_critic_loss(s) for s in strategies]  # agents/base.py, critic_loss
    return per_sample


class StackedTraining:
    """Members whose agent trains as one stack: one batched pass explores, ranks candidates or
    updates all K (the agent's `explore_stack`, `act_stack`, `update_stack`)."""

    def __init__(self, members: list[Member], precision: str):
        self.members, self.cls = members, type(members[0].agent)
        self.stack = self.cls.stack_members([m.agent for m in members], precision)

    def explore(self, obs: torch.Tensor) -> torch.Tensor:
        return self.cls.explore_stack(self.stack, obs)

    def td_errors(self, rows: dict[int, Transitions]) -> dict[int, torch.Tensor]:
        """The listed members' critics' TD errors on their rows (LaBER's scores), batched over members."""
        device, n = self.stack.device, len(self.members)
        return td_errors_by_shape(
            rows, lambda t, ks: self.cls.td_errors_stack(self.stack, t, None if len(ks) == n else torch.tensor(ks, device=device))
        )

    def update(self, data: list, weights: list) -> UpdateResult:
        failed: dict = {}
        per_sample = critic_loss_of([m.strategy for m in self.members], failed)
        result = self.cls.update_stack(self.stack, stack_transitions(data), batch_weights(weights, data, self.stack.device), per_sample)
        result.failed.update(failed)
        return result

    def rank(self, states: dict[int, torch.Tensor], scoring: str) -> dict[int, torch.Tensor]:
        """pi_k(states_k) for the listed members, one batched actor pass per distinct shape of states,
        in the scoring precision (in bf16 KLPER almost always picks the fp32 choice: docs/ensembles.md)."""
        out, by_shape = {}, {}
        for k, s in states.items():
            by_shape.setdefault(tuple(s.shape), []).append(k)
        device = self.stack.device
        for ks in by_shape.values():
            members = None if len(ks) == len(self.members) else torch.tensor(ks, device=device)
            with autocast(scoring, device):
                actions = self.cls.act_stack(self.stack, torch.stack([states[k] for k in ks]), members)
            out.update(zip(ks, full(actions)))
        return out


def td_errors_by_shape(rows: dict[int, Transitions], score) -> dict[int, torch.Tensor]:
    """score(stacked rows (K', n, ...), member indices) -> (K', n) for the listed members, one call per
    distinct number of rows."""
    out, by_size = {}, {}
    for k, t in rows.items():
        by_size.setdefault(len(t), []).append(k)
    for ks in by_size.values():
        out.update(zip(ks, score(stack_transitions([rows[k] for k in ks]), ks)))
    return out


class OneByOne:
    """Members of an agent without a stacked update (a plugin's): each explores, ranks and updates
    alone, through the per-member interface (agents/base.py's Agent)."""

    stack = None

    def __init__(self, members: list[Member]):
        self.members = members

    def explore(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.stack([torch.as_tensor(m.agent.explore(o)) for m, o in zip(self.members, obs)])

    def update(self, data: list, weights: list) -> UpdateResult:
        """Each member's update; policy_actions: each pre-update actor on its batch (the KL diagnostic)."""
        before = [m.agent.act(d.obs) for m, d in zip(self.members, data)]
        failed: dict = {}
        results = []
        for k, (m, d, w) in enumerate(zip(self.members, data, weights)):
            per_sample = critic_loss_of([m.strategy], failed)  # an agent without custom_losses never gets one (preflight)
            results.append(
                m.agent.update(d, w) if per_sample is None else m.agent.update(d, w, lambda e, f=per_sample: f(e.unsqueeze(0))[0])
            )
            if 0 in failed:
                failed[k] = failed.pop(0)
        keys = set.intersection(*(set(r.metrics) for r in results))
        return UpdateResult(
            torch.stack([r.td_error for r in results]),
            {k: torch.stack([r.metrics[k] for r in results]) for k in keys},
            torch.stack(before),
            failed,
        )

    def rank(self, states: dict[int, torch.Tensor], scoring: str) -> dict[int, torch.Tensor]:
        with torch.no_grad():
            return {k: self.members[k].policy(s) for k, s in states.items()}

    def td_errors(self, rows: dict[int, Transitions]) -> dict[int, torch.Tensor]:
        with torch.no_grad():
            return {k: self.members[k].agent.td_errors(t) for k, t in rows.items()}


class Group:
    """K members of one agent class and config on one task, trained in lockstep (rl.py). The group,
    not the RL step, chooses how: as one stack where the agent declares a stacked update
    (`StackedTraining`), else one member after the other (`OneByOne`)."""

    def __init__(self, members: list[Member], precision: str = "fp32"):
        self.members, self.precision = list(members), precision
        self.scoring = scoring_precision(members[0].run)  # of the passes that rank candidates (rl.policy_actions)
        self.device = members[0].device
        self._restack()

    def _restack(self) -> None:
        stacked = self.members and stackable(self.members[0].agent)
        self.training = StackedTraining(self.members, self.precision) if stacked else OneByOne(self.members)
        self._obs_host = torch.zeros(len(self.members), self.members[0].obs_dim) if self.members else None

    @property
    def stack(self):
        """The members' Stack where they train as one, else None."""
        return self.training.stack

    def remove(self, member: Member) -> None:
        """A member leaves (it failed); the others go on as a stack of K - 1."""
        self.members.remove(member)
        if self.members:
            self._restack()

    def observations(self) -> torch.Tensor:
        """The K members' current observations as one (K, m) tensor on the device."""
        host = self._obs_host.numpy()
        for k, m in enumerate(self.members):
            host[k] = m.episode.obs
        return self._obs_host.to(self.device, non_blocking=True)
