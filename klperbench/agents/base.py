"""What every agent provides to the training loop, and the pieces TD3, DDPG and SAC share.

An agent never sees the storage or the strategy: the loop hands it a batch of transitions and the
strategy's loss weights, and gets back per-sample TD errors (for PER) and metrics (for logging).

The interface is one class per member (`Agent`) with optional capabilities, each declared:

| capability | declared by | used by |
|---|---|---|
| training K members as one stack | `stack_members` and `update_stack` (`ActorCritic`) | member.Group: stacked, else one by one |
| how it explores | `exploration_std` (not None) | the off-policy measure, `klper_true_noise` |
| precisions it trains in | `precisions` | the preflight refuses any other |
| float64 for precision=fp64 | `to_dtype` (needed where `precisions` has fp64) | member.Member |
| KLPER's N and sigma for it | `klper_defaults` | the resolver kb_klper_default (config.py) |
| a strategy's critic loss | `custom_losses` (update takes `per_sample`) | LAP, PAL; the preflight refuses them otherwise |
| the critics' TD errors on candidates | `td_errors` (stacked: `td_errors_stack`) | LaBER; the preflight refuses it otherwise |
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch
from torch import nn

from klperbench import private_apis
from klperbench.agents.adam import Adam
from klperbench.agents.stack import Stack
from klperbench.errors import ConfigError
from klperbench.replay.storage import Transitions, stack_transitions


@dataclass
class AgentConfig:
    """Fields every agent config has, declared once; agents subclass it, changing defaults and adding
    their own hyperparameters. The defaults are the KLPER paper's TD3 settings."""

    name: str = "td3"
    batch_size: int = 256
    start_steps: int = 25_000  # uniform-random actions before learning starts (train.start_steps)
    gamma: float = 0.99
    tau: float = 0.005
    hidden: list[int] = field(default_factory=lambda: [256, 256])  # actor and critic hidden layers
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3


@dataclass
class DeterministicConfig(AgentConfig):
    """AgentConfig plus the Gaussian exploration noise of a deterministic policy (TD3, DDPG)."""

    expl_noise: float = 0.1  # std of the Gaussian exploration noise, as a fraction of the action scale


@dataclass
class ActionSpec:
    """Box action bounds; `scale` is half the range per dimension (TD3's max_action)."""

    low: torch.Tensor
    high: torch.Tensor

    @property
    def scale(self) -> torch.Tensor:
        return (self.high - self.low) / 2

    @property
    def center(self) -> torch.Tensor:
        return (self.high + self.low) / 2

    def to(self, device) -> ActionSpec:
        return ActionSpec(self.low.to(device), self.high.to(device))


@dataclass
class UpdateResult:
    """td_error: (b,) per-sample TD error used for priorities; metrics: scalar tensors to log;
    policy_actions: pi(S) of the batch's states with the actor before this update, where the update
    computed it anyway (the actor step's forward pass), for the KL diagnostic (rl.py); else None."""

    td_error: torch.Tensor
    metrics: dict[str, torch.Tensor] = field(default_factory=dict)
    policy_actions: torch.Tensor | None = None
    failed: dict = field(default_factory=dict)  # member index -> why its strategy's critic loss failed (member.py)


def mlp(sizes: list[int], output_activation: type[nn.Module] | None = None) -> nn.Sequential:
    """Linear layers with ReLU between them (the TD3 and DDPG reference architectures)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if output_activation is not None:
        layers.append(output_activation())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy a = center + scale * tanh(f(s)), in the environment's action units."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: list[int], spec: ActionSpec):
        super().__init__()
        self.net = mlp([obs_dim, *hidden, action_dim], nn.Tanh)
        self.register_buffer("scale", spec.scale.clone())
        self.register_buffer("center", spec.center.clone())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.center + self.scale * self.net(obs)

    @staticmethod
    def stacked_forward(st, obs: torch.Tensor) -> torch.Tensor:
        """The same for K stacked members (agents/stack.py): obs (K, n, m) -> (K, n, l)."""
        return st.buffers["center"] + st.buffers["scale"] * st.mlp(obs)


class Critic(nn.Module):
    """Q(s, a) with the action concatenated to the state at the input (TD3 paper's "Our DDPG")."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: list[int]):
        super().__init__()
        self.net = mlp([obs_dim + action_dim, *hidden, 1])

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1)).squeeze(-1)

    @staticmethod
    def stacked_forward(st, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The same for K stacked members: (K, n, m), (K, n, l) -> (K, n)."""
        return st.mlp(torch.cat([obs, action], dim=-1)).squeeze(-1)


def nets(st, names: tuple[str, ...], members: torch.Tensor | None) -> list:
    """The stack's modules `names`, for the listed members only where `members` is given (forward passes)."""
    return [st.net(n) if members is None else st.net(n).subset(members) for n in names]


def full(x: torch.Tensor) -> torch.Tensor:
    """A forward pass's output in full precision: bf16 (autocast, precision=bf16) to float32; float32
    and float64 as they are."""
    return x.float() if x.dtype in (torch.bfloat16, torch.float16) else x


def optimizer_step(optimizer: Adam, losses: torch.Tensor) -> None:
    """One step on the sum of the K members' losses: member k's gradient is that of its own loss."""
    optimizer.zero_grad(set_to_none=True)
    losses.sum().backward()
    optimizer.step()


@torch.no_grad()
def soft_update(target: list[torch.Tensor], source: list[torch.Tensor], tau: float) -> None:
    """theta' <- tau * theta + (1 - tau) * theta' (Lillicrap et al., 2016), over parameter lists."""
    private_apis.lerp_(target, source, tau)


def td_target(reward, terminated, next_q, gamma: float, n_steps: torch.Tensor | None = None) -> torch.Tensor:
    """y = r + gamma * (1 - terminated) * Q'(s', a'); for an n-step row (replay/rows.py), whose r sums
    k = n_steps rewards, y = r + gamma^k (1 - terminated) Q'(s', a'), gamma^k in Q's precision.

    Only `terminated` stops bootstrapping; a transition cut by a time limit (`truncated`) is stored
    with terminated = 0 and bootstraps from its real next state (Gymnasium semantics). The stored
    reward and flag (float32) are cast to Q's precision first, so that in float64 the discount is
    gamma itself, not gamma rounded to float32 (as gamma * (1 - terminated) would make it).
    """
    reward, terminated = reward.to(next_q.dtype), terminated.to(next_q.dtype)
    if n_steps is None:
        return reward + gamma * (1.0 - terminated) * next_q
    discount = torch.pow(torch.tensor(gamma, dtype=next_q.dtype, device=next_q.device), n_steps.to(next_q.dtype))
    return reward + discount * (1.0 - terminated) * next_q


def weighted_mse(pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    """mean_i w_i (pred_i - target_i)^2 over the last (batch) axis, with w = 1 when weights is None:
    (K, b) -> (K,), one loss per stacked member."""
    sq = (pred - target).pow(2)
    return sq.mean(-1) if weights is None else (weights * sq).mean(-1)


def critic_loss(preds: list[torch.Tensor], target: torch.Tensor, weights: torch.Tensor | None, per_sample=None) -> torch.Tensor:
    """The critics' loss per stacked member, (K,): sum_j mean_i w_i (Q_j(s_i, a_i) - y_i)^2 over the C critics'
    predictions (each (K, b)), or, where a strategy supplies its own per-sample loss (LAP, PAL:
    `per_sample`, member.critic_loss_of), mean_i w_i l_i with l = per_sample(errors (K, C, b)) (K, b)."""
    if per_sample is None:
        return sum(weighted_mse(q, target, weights) for q in preds)
    custom = getattr(per_sample, "custom", None)  # per member: has its strategy a loss of its own (member.critic_loss_of)
    plain = None if custom is None or all(custom) else sum(weighted_mse(q, target, weights) for q in preds)
    loss = per_sample(torch.stack([q - target for q in preds], dim=1))
    own = loss.mean(-1) if weights is None else (weights * loss).mean(-1)
    if plain is None:
        return own
    # Members whose strategy has no loss of its own take the plain form, as in their solo runs: the
    # per-sample form sums in another order (mean_i sum_j against sum_j mean_i), so their losses,
    # and the runs, would depend on having a LAP or PAL member beside them. The unselected
    # form gets an exact zero gradient.
    return torch.where(torch.tensor(custom, device=own.device), own, plain)


class Agent:
    """The interface of one member. `Config` becomes the Hydra node `agent=<entry-point name>`.

    Required: `__init__`, `act`, `explore`, `update`, `state_dict`, `load_state_dict`. Optional, each
    declared (the module doc's table): a stacked update, `exploration_std`, `precisions`, `to_dtype`,
    `klper_defaults`. An agent with the required methods alone trains solo and in ensembles (one
    member after another), in fp32, with every strategy except those that need what it does not declare.
    """

    Config: ClassVar[type] = AgentConfig
    # The precisions it trains in (precision=, scoring_precision=): the preflight refuses the others.
    # bf16 needs autocast-safe forward passes; fp64 needs `to_dtype`.
    precisions: ClassVar[tuple[str, ...]] = ("fp32",)
    # KLPER's defaults for this agent, {"n_candidates": N, "sigma": sigma}; None: a KLPER run must set
    # buffer.n_candidates and buffer.sigma itself (it is refused, naming them, otherwise).
    klper_defaults: ClassVar[dict | None] = None
    # Whether `update` takes a strategy's per-sample critic loss (its third argument, `critic_loss`):
    # without it, strategies that change the loss (LAP, PAL) are refused before the run.
    custom_losses: ClassVar[bool] = False
    # whether update and td_errors read Transitions.n_steps (gamma^k for an n-step row: td_target);
    # buffer.n_step > 1 is refused for an agent without
    n_step_returns: ClassVar[bool] = False

    def __init__(self, cfg: Any, obs_dim: int, spec: ActionSpec, device: torch.device, generator: torch.Generator):
        raise NotImplementedError

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """Raise klperbench.errors.ConfigError for impossible hyperparameters (default: none);
        called for every job of a command before any run starts."""

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic action for a batch of observations (evaluation and KLPER scoring); for a
        stochastic policy, its median action."""
        raise NotImplementedError

    def explore(self, obs: torch.Tensor) -> torch.Tensor:
        """Behaviour action for a batch of observations, within the bounds."""
        raise NotImplementedError

    @property
    def exploration_std(self) -> torch.Tensor | None:
        """(l,) the spread of the behaviour action around `act`, per action dimension, in action units:
        the off-policy measure's unit (1 for data the current policy explored itself) and
        klper_true_noise's reference. None (the default): not declared; the off-policy measure is not
        logged and klper_true_noise is refused."""
        return None

    def update(self, batch: Transitions, weights: torch.Tensor | None) -> UpdateResult:
        raise NotImplementedError

    def state_dict(self) -> dict:
        raise NotImplementedError

    def load_state_dict(self, state: dict) -> None:
        raise NotImplementedError


REQUIRED_METHODS = ("act", "explore", "update", "state_dict", "load_state_dict")


def check_ranges(checks: list[tuple[bool, str]]) -> None:
    """ConfigError with the message of the first check that fails."""
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)


class ActorCritic(Agent):
    """The stacked machinery TD3, DDPG and SAC share. Subclasses build the networks (self.actor, the
    critics, their targets, self.modules_to_save), call `_stack_up` with their optimizers, and write
    the update once, for K stacked members, as `update_stack` (agents/stack.py), with `act_stack` and
    `explore_stack` for acting. `update` trains this agent alone: the stack of one."""

    precisions = ("fp32", "bf16", "fp64")
    custom_losses = True
    n_step_returns = True

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """The shared hyperparameters' ranges (AgentConfig's fields)."""
        check_ranges(
            [
                (0 <= cfg.gamma <= 1, f"agent.gamma must be in [0, 1], got {cfg.gamma}"),
                (0 < cfg.tau <= 1, f"agent.tau must be in (0, 1], got {cfg.tau}"),
                (
                    cfg.actor_lr > 0 and cfg.critic_lr > 0,
                    f"agent.actor_lr and agent.critic_lr must be > 0, got {cfg.actor_lr}, {cfg.critic_lr}",
                ),
                (
                    len(cfg.hidden) >= 1 and all(h >= 1 for h in cfg.hidden),
                    f"agent.hidden must list layer sizes >= 1, got {list(cfg.hidden)}",
                ),
            ]
        )

    def _setup(self, cfg, spec: ActionSpec, device: torch.device, generator: torch.Generator) -> None:
        self.cfg = cfg
        self.device = device
        self.spec = spec.to(device)
        self.generator = generator  # exploration and target-smoothing noise
        self.total_updates = 0

    def _stack_up(self, optimizers: dict[str, tuple[list[str], float, float]]) -> None:
        """This agent as a stack of one; `stack_members` joins agents into a stack of K."""
        self.optimizer_spec = optimizers
        Stack([self], optimizers)

    @classmethod
    def stack_members(cls, agents: list, precision: str = "fp32"):
        """Train `agents` (same class and config) as one stack from now on; returns the Stack."""
        return Stack(agents, agents[0].optimizer_spec, precision)

    @classmethod
    def update_stack(cls, st, batch: Transitions, weights: torch.Tensor | None, per_sample=None) -> UpdateResult:
        """One update of K stacked members: batch fields (K, b, ...), weights (K, b) or None, and the
        strategies' per-sample critic loss or None (`critic_loss`); returns td_error (K, b), metrics of
        shape (K,) and policy_actions (K, b, l) or None."""
        raise NotImplementedError

    @staticmethod
    def act_stack(st, obs: torch.Tensor, members: torch.Tensor | None = None) -> torch.Tensor:
        """`act` for K stacked members: obs (K, n, m) -> (K, n, l); for the listed `members` only,
        obs (len(members), n, m). It ranks candidates (KLPER's scoring pass)."""
        raise NotImplementedError

    @classmethod
    def td_errors_stack(cls, st, batch: Transitions, members: torch.Tensor | None = None) -> torch.Tensor:
        """max_j |Q_j(s, a) - y| for the listed members (default all) on batch fields (K', n, ...): (K', n),
        y the agent's target without a fresh noise draw (so scoring leaves every generator as it was).
        LaBER scores its large batch with it (replay/laber.py)."""
        raise NotImplementedError

    @torch.no_grad()
    def td_errors(self, batch: Transitions) -> torch.Tensor:
        """`td_errors_stack` for this member alone: batch fields (n, ...) -> (n,)."""
        members = torch.tensor([self.stack_index], device=self.device)
        return self.td_errors_stack(self.stack, stack_transitions([batch]), members)[0]

    @classmethod
    def explore_stack(cls, st, obs: torch.Tensor) -> torch.Tensor:
        """`explore` for K stacked members: obs (K, m) -> (K, l), each with its own noise draw."""
        raise NotImplementedError

    def update(self, batch: Transitions, weights: torch.Tensor | None, per_sample=None) -> UpdateResult:
        """One update of this agent alone (its stack must be the stack of one); per_sample: a
        strategy's per-sample critic loss of errors (C, b) -> (b,), or None (the squared TD error)."""
        if self.stack.k != 1:
            raise RuntimeError("this agent trains in a stack of several members: update it through update_stack")
        batch1 = stack_transitions([batch])
        stacked = None if per_sample is None else (lambda errors: per_sample(errors[0]).unsqueeze(0))
        result = self.update_stack(self.stack, batch1, None if weights is None else weights.unsqueeze(0), stacked)
        actions = None if result.policy_actions is None else result.policy_actions[0]
        return UpdateResult(td_error=result.td_error[0], metrics={k: v[0] for k, v in result.metrics.items()}, policy_actions=actions)

    @property
    def optimizers(self) -> dict:
        return self.stack.optimizers  # shared by the stack's members

    def noise(self, shape: torch.Size, std: torch.Tensor) -> torch.Tensor:
        return torch.randn(shape, generator=self.generator, device=self.device) * std

    def to_dtype(self, dtype: torch.dtype) -> None:
        """All networks (and the optimizer state, fresh) in `dtype`: float64 for precision=fp64, the
        verification mode in which an ensemble member equals its solo run to rounding of 1e-12."""
        for m in self.modules_to_save.values():
            m.to(dtype)
        self._stack_up(self.optimizer_spec)

    def state_dict(self) -> dict:
        """Modules and optimizers in a solo agent's layout (copies: the parameters are views of a stack)."""
        return {
            "modules": {k: {n: v.clone() for n, v in m.state_dict().items()} for k, m in self.modules_to_save.items()},
            "optimizers": {k: self.stack.optimizer_state(self, k) for k in self.stack.optimizers},
            "generator": self.generator.get_state(),
            "total_updates": self.total_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        for k, m in self.modules_to_save.items():
            m.load_state_dict(state["modules"][k])
        for k in self.stack.optimizers:
            self.stack.load_optimizer_state(self, k, state["optimizers"][k])
        self.generator.set_state(state["generator"])
        self.total_updates = self.stack.total_updates = int(state["total_updates"])


class DeterministicActorCritic(ActorCritic):
    """Acting and exploration of TD3 and DDPG: a = pi(s) + N(0, (expl_noise * scale)^2), clipped."""

    Config = DeterministicConfig

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        super().check_config(cfg)
        check_ranges([(cfg.expl_noise >= 0, f"agent.expl_noise must be >= 0, got {cfg.expl_noise}")])

    def _setup(self, cfg, spec: ActionSpec, device: torch.device, generator: torch.Generator) -> None:
        super()._setup(cfg, spec, device, generator)
        self._expl_std = (float(cfg.expl_noise) * self.spec.scale).float()

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(obs.to(self.actor.scale.dtype))

    @torch.no_grad()
    def explore(self, obs: torch.Tensor) -> torch.Tensor:
        a = self.actor(obs.to(self.actor.scale.dtype))
        return torch.clamp(a + self.noise(a.shape, self._expl_std), self.spec.low, self.spec.high)

    @property
    def exploration_std(self) -> torch.Tensor:
        return self._expl_std

    @staticmethod
    @torch.no_grad()
    def act_stack(st, obs: torch.Tensor, members: torch.Tensor | None = None) -> torch.Tensor:
        """`act` for K stacked members: obs (K, n, m) -> (K, n, l), member k's actor on its slice;
        for the listed `members` only, obs (len(members), n, m). Its callers rank candidates with it
        (rl.policy_actions: KLPER's scoring pass), so under bf16 autocast the whole actor runs in bf16
        (`StackedModule.ranking`); in fp32 and fp64 it is `act` exactly."""
        actor = st.net("actor") if members is None else st.net("actor").subset(members)
        return actor.ranking()(obs)

    @classmethod
    @torch.no_grad()
    def explore_stack(cls, st, obs: torch.Tensor) -> torch.Tensor:
        """`explore` for K stacked members: obs (K, m) -> (K, l), each with its own noise draw."""
        a = st.net("actor")(obs.unsqueeze(1)).squeeze(1)
        spec = st.lead.spec
        return torch.clamp(a + st.noise(a.shape, st.lead.exploration_std), spec.low, spec.high)
