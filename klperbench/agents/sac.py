"""SAC (Haarnoja et al., 2018, "Soft Actor-Critic Algorithms and Applications"), written as the
paper's equations for K stacked members, weighted for PER.

Policy, a tanh-squashed Gaussian mapped to the action box (Appendix C):
    u ~ N(mu(s), diag(sigma(s)^2)),  a = center + scale * tanh(u),  log sigma clamped to [-20, 2]
    log pi(a|s) = sum_j [ log N(u_j; mu_j, sigma_j^2) - log(1 - tanh(u_j)^2) ]          (Eq. 26)
(the log-probability of tanh(u) in [-1, 1]^l, as stable-baselines3 measures it; the constant
-sum_j log scale_j of the box is left out, so the target entropy means the same on every task).

With the update's pre-update policy sample a_pi ~ pi(.|s_i) and alpha = exp(log alpha) before its step:
    J(alpha) = -mean_i log alpha * (log pi(a_pi|s_i) + H_target),  H_target = -|A|     (Eq. 18)
    a' ~ pi(.|s'),  y = r + gamma (1 - terminated) (min_j Q_target_j(s', a') - alpha log pi(a'|s'))
    J_Q = 1/2 sum_{j=1,2} mean_i w_i (Q_j(s_i, a_i) - y_i)^2                              (Eqs. 5-6)
    J_pi = mean_i [ alpha log pi(a_pi|s_i) - min_j Q_j(s_i, a_pi) ]  with the updated critics (Eq. 7)
    theta'_j <- tau theta_j + (1 - tau) theta'_j  after every update (no actor target)
in stable-baselines3's order (temperature, critics, actor, targets) and with its log-alpha loss
(softlearning's form of Eq. 18). Evaluation and KLPER's scoring use the median action
center + scale * tanh(mu(s)): tanh is monotone, so this is the squashed Gaussian's per-dimension
median; its mean, E[tanh(mu + sigma eps)], lies closer to 0.

Defaults: 256-256 networks, Adam 3e-4 for actor, critics and temperature, batch 256, tau 0.005,
gamma 0.99, alpha learned from 1.0 (the paper, stable-baselines3 and CleanRL agree); 10,000 random
start steps (RL Zoo's MuJoCo setting; SB3's class default is 100, CleanRL's 5,000). CleanRL differs
in its critic rate (1e-3), in updating the actor twice every second step, and in squashing log sigma
with a tanh into [-5, 2] instead of clamping it.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from functools import cache

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from klperbench.agents.base import (
    ActionSpec,
    ActorCritic,
    AgentConfig,
    Critic,
    UpdateResult,
    check_ranges,
    critic_loss,
    full,
    mlp,
    nets,
    optimizer_step,
    soft_update,
    td_target,
)
from klperbench.replay.storage import Transitions

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # stable-baselines3's clamp of log sigma
# Gauss-Hermite nodes of `policy_spread`. Against adaptive quadrature its error is negligible at the
# sigmas a policy trains at and grows only toward log sigma's clamp, where tanh(mu + sigma eps) is nearly
# a step in eps and twice the nodes barely help (the figures: docs/hyperparameters.md).
HERMITE_NODES = 32


@dataclass
class SACConfig(AgentConfig):
    """AgentConfig's shared fields at SAC's defaults, plus the temperature's."""

    name: str = "sac"
    start_steps: int = 10_000
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4  # Adam on log alpha
    alpha: float | None = None  # a fixed temperature; None: learned (Eq. 18)
    alpha_init: float = 1.0  # the learned temperature's first value
    target_entropy: float | None = None  # H_target; None: -|A| (the paper's heuristic)


class GaussianActor(nn.Module):
    """mu(s) and log sigma(s) from one MLP with 2l outputs (the same as two heads on a shared trunk:
    a Linear's initialisation depends on its fan-in only), and the action box's center and scale."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: list[int], spec: ActionSpec):
        super().__init__()
        self.net = mlp([obs_dim, *hidden, 2 * action_dim])
        self.register_buffer("scale", spec.scale.clone())
        self.register_buffer("center", spec.center.clone())

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return mean_and_log_std(self.net(obs))

    @staticmethod
    def stacked_forward(st, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The same for K stacked members (agents/stack.py): obs (K, n, m) -> two (K, n, l)."""
        return mean_and_log_std(st.mlp(obs))


class LogTemperature(nn.Module):
    """log alpha, a learned parameter of one element (stacked: (K, 1))."""

    def __init__(self, alpha_init: float):
        super().__init__()
        self.log_alpha = nn.Parameter(torch.tensor([math.log(alpha_init)]))

    def forward(self) -> torch.Tensor:
        return self.log_alpha

    @staticmethod
    def stacked_forward(st) -> torch.Tensor:
        return st.params[0]


def mean_and_log_std(out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    mu, log_std = out.chunk(2, dim=-1)
    return mu, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


def squashed_sample(mu: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """tanh(u) with u = mu + sigma * eps (reparameterised), and log pi of it (Eq. 26) summed over the
    last axis, with log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), exact and finite for any u."""
    eps = eps.to(mu.dtype)  # drawn in float32: under precision=fp64, every term in float64
    u = mu + log_std.exp() * eps
    log_normal = -0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
    log_jacobian = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
    return torch.tanh(u), (log_normal - log_jacobian).sum(-1)


@cache
def _hermite(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.hermite.hermgauss(n)
    return np.sqrt(2.0) * x, w / np.sqrt(np.pi)  # E[f(eps)] = sum_i w_i f(x_i) for eps ~ N(0, 1)


def policy_spread(mu: torch.Tensor, log_std: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """(..., l): the root mean square, over the n states, of the behaviour action's deviation from the
    median action per dimension, scale * sqrt(E_eps[(tanh(mu + sigma eps) - tanh(mu))^2]), by Gauss-Hermite
    quadrature; mu, log_std (..., n, l). It is A_dot's root mean square for data this policy explored
    on these states: the unit of the off-policy measure (1 on own data) and klper_true_noise's
    reference, as expl_noise * scale is for TD3."""
    x, w = (torch.as_tensor(v, dtype=torch.float64, device=mu.device) for v in _hermite(HERMITE_NODES))
    mu, sigma = mu.double().unsqueeze(-1), log_std.double().exp().unsqueeze(-1)
    second = ((torch.tanh(mu + sigma * x) - torch.tanh(mu)).pow(2) * w).sum(-1)  # (..., n, l)
    return scale.double().squeeze(-2) * second.mean(-2).sqrt()  # scale (..., 1, l) -> (..., l)


def expected_log_prob(mu: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """E_eps[log pi(tanh(mu + sigma eps))], eps ~ N(0, I), summed over the last axis: the expectation of
    what squashed_sample returns, without a draw. The Gaussian is diagonal, so it separates per
    dimension: E[log N] = -1/2 - log sigma - log(2 pi) / 2 exactly, and E[log(1 - tanh(u)^2)] by
    Gauss-Hermite quadrature (HERMITE_NODES nodes), in mu's dtype."""
    x, w = (torch.as_tensor(v, dtype=mu.dtype, device=mu.device) for v in _hermite(HERMITE_NODES))
    u = mu.unsqueeze(-1) + log_std.exp().unsqueeze(-1) * x
    log_jacobian = (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u)) * w).sum(-1)
    return (-0.5 - log_std - 0.5 * math.log(2 * math.pi) - log_jacobian).sum(-1)


class SAC(ActorCritic):
    """SAC: twin critics with clipped double-Q soft targets, a tanh-squashed Gaussian policy and a
    learned temperature (Haarnoja et al., 2018)."""

    Config = SACConfig
    # No paper tuned KLPER for SAC: TD3's N and sigma (same batch size; sigma a variance between the
    # policy's early (~0.4) and late (~0.01) per-dimension spread on MuJoCo).
    klper_defaults = {"n_candidates": 8, "sigma": 0.2}

    @classmethod
    def check_config(cls, cfg) -> None:
        super().check_config(cfg)
        check_ranges(
            [
                (cfg.alpha_lr > 0, f"agent.alpha_lr must be > 0, got {cfg.alpha_lr}"),
                (cfg.alpha is None or cfg.alpha >= 0, f"agent.alpha (a fixed temperature) must be >= 0 or null (learned), got {cfg.alpha}"),
                (cfg.alpha_init > 0, f"agent.alpha_init must be > 0 (its log is learned), got {cfg.alpha_init}"),
            ]
        )

    def __init__(self, cfg: SACConfig, obs_dim: int, spec: ActionSpec, device: torch.device, generator: torch.Generator):
        self._setup(cfg, spec, device, generator)
        action_dim, hidden = spec.low.shape[0], list(cfg.hidden)
        self.actor = GaussianActor(obs_dim, action_dim, hidden, self.spec).to(device)
        self.critic1 = Critic(obs_dim, action_dim, hidden).to(device)
        self.critic2 = Critic(obs_dim, action_dim, hidden).to(device)
        self.critic1_target = copy.deepcopy(self.critic1)
        self.critic2_target = copy.deepcopy(self.critic2)
        self.modules_to_save = {
            "actor": self.actor,
            "critic1": self.critic1,
            "critic2": self.critic2,
            "critic1_target": self.critic1_target,
            "critic2_target": self.critic2_target,
        }
        optimizers = {"actor": (["actor"], cfg.actor_lr, 0.0), "critic": (["critic1", "critic2"], cfg.critic_lr, 0.0)}
        if cfg.alpha is None:
            self.modules_to_save["log_alpha"] = LogTemperature(cfg.alpha_init).to(device)
            optimizers["alpha"] = (["log_alpha"], cfg.alpha_lr, 0.0)
        self._stack_up(optimizers)
        self.target_entropy = -float(action_dim) if cfg.target_entropy is None else float(cfg.target_entropy)
        zero = torch.zeros(1, action_dim, device=device)
        self._spread = policy_spread(zero, zero, self.spec.scale.unsqueeze(0))  # mu = 0, sigma = 1: a fresh policy's

    @property
    def exploration_std(self) -> torch.Tensor:
        """`policy_spread` on the last update's batch, before that update (see the module doc)."""
        return self._spread

    @staticmethod
    def alpha(st) -> torch.Tensor:
        """(K, 1) the temperature now, without gradient: exp(log alpha), or the fixed one."""
        fixed = st.lead.cfg.alpha
        if fixed is not None:
            return torch.full((st.k, 1), float(fixed), device=st.device, dtype=st.params("actor")[0].dtype)
        return st.net("log_alpha")().detach().exp()

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        mu, _ = self.actor(obs.to(self.actor.scale.dtype))
        return self.actor.center + self.actor.scale * torch.tanh(mu)

    @torch.no_grad()
    def explore(self, obs: torch.Tensor) -> torch.Tensor:
        mu, log_std = self.actor(obs.to(self.actor.scale.dtype))
        squashed, _ = squashed_sample(mu, log_std, self.noise(mu.shape, 1.0))
        return self.actor.center + self.actor.scale * squashed

    @staticmethod
    @torch.no_grad()
    def act_stack(st, obs: torch.Tensor, members: torch.Tensor | None = None) -> torch.Tensor:
        """The median action center + scale * tanh(mu(s)) for K stacked members (or the listed ones):
        obs (K, n, m) -> (K, n, l); under bf16 autocast the whole actor in bf16, as TD3's ranking pass."""
        actor = st.net("actor") if members is None else st.net("actor").subset(members)
        mu, _ = actor.ranking()(obs)
        return actor.buffers["center"] + actor.buffers["scale"] * torch.tanh(mu)

    @classmethod
    @torch.no_grad()
    def explore_stack(cls, st, obs: torch.Tensor) -> torch.Tensor:
        """A sample of pi_k(.|s_k) for K stacked members: obs (K, m) -> (K, l), member k's noise its own."""
        actor = st.net("actor")
        mu, log_std = actor(obs.unsqueeze(1))
        squashed, _ = squashed_sample(mu, log_std, st.noise(mu.shape, 1.0))
        return (actor.buffers["center"] + actor.buffers["scale"] * squashed).squeeze(1)

    @classmethod
    def update_stack(cls, st, batch: Transitions, weights: torch.Tensor | None, per_sample=None) -> UpdateResult:
        """The equations above, for K stacked members at once (agents/stack.py): fields (K, b, ...)."""
        lead, cfg = st.lead, st.lead.cfg
        s, a, r, s2, term = batch.obs, batch.action, batch.reward, batch.next_obs, batch.terminated
        actor, critic1, critic2 = st.net("actor"), st.net("critic1"), st.net("critic2")
        center, scale = actor.buffers["center"], actor.buffers["scale"]

        with st.autocast():
            mu, log_std = actor(s)  # pi(.|s) before this update
        mu, log_std = full(mu), full(log_std)
        squashed, logp = squashed_sample(mu, log_std, st.noise(mu.shape, 1.0))
        a_pi = center + scale * squashed
        alpha = cls.alpha(st)  # before its step: the target and the actor loss use this value
        metrics = {"alpha": alpha.squeeze(-1), "entropy": -logp.detach().mean(-1)}
        if cfg.alpha is None:
            alpha_loss = -(st.net("log_alpha")() * (logp.detach() + lead.target_entropy)).mean(-1)
            optimizer_step(st.optimizers["alpha"], alpha_loss)
            metrics["loss/alpha"] = alpha_loss.detach()

        with torch.no_grad(), st.autocast():
            mu2, log_std2 = actor(s2)
            squashed2, logp2 = squashed_sample(full(mu2), full(log_std2), st.noise(mu2.shape, 1.0))
            a2 = center + scale * squashed2
            q_next = full(torch.minimum(st.net("critic1_target")(s2, a2), st.net("critic2_target")(s2, a2)))
            y = td_target(r, term, q_next - alpha * logp2, cfg.gamma, batch.n_steps)

        with st.autocast():
            q1, q2 = full(critic1(s, a)), full(critic2(s, a))
        loss = 0.5 * critic_loss([q1, q2], y, weights, per_sample)  # (K,)
        optimizer_step(st.optimizers["critic"], loss)

        with st.autocast():
            q_pi = full(torch.minimum(critic1.frozen()(s, a_pi), critic2.frozen()(s, a_pi)))  # the updated critics
        actor_loss = (alpha * logp - q_pi).mean(-1)
        optimizer_step(st.optimizers["actor"], actor_loss)
        for name in ("critic1", "critic2"):
            soft_update(st.params(f"{name}_target"), st.params(name), cfg.tau)
        st.step_done()

        spread = policy_spread(mu.detach(), log_std.detach(), scale)
        for k, agent in enumerate(st.agents):
            agent._spread = spread[k]
        metrics.update({"loss/critic": loss.detach(), "loss/actor": actor_loss.detach(), "q/mean": q1.detach().mean(-1)})
        td_error = torch.maximum((q1 - y).abs(), (q2 - y).abs()).detach()
        return UpdateResult(td_error=td_error, metrics=metrics, policy_actions=(center + scale * torch.tanh(mu)).detach())

    @classmethod
    @torch.no_grad()
    def td_errors_stack(cls, st, batch: Transitions, members: torch.Tensor | None = None) -> torch.Tensor:
        """max_j |Q_j(s, a) - y| with the soft target taken without a fresh draw (LaBER's scores):
        y = r + gamma (1 - terminated) (min_j Q_target_j(s', a') - alpha E_{a'~pi}[log pi(a'|s')]),
        a' = center + scale tanh(mu(s')), the median next action. The update's own target samples a';
        its log pi term is here in expectation (expected_log_prob), not at eps = 0, which would sit
        about 1/2 nat per action dimension above it; the Q term is at the median action, as TD3's
        scores are at the unsmoothed target action."""
        actor, q1_t, q2_t, q1, q2 = nets(st, ("actor", "critic1_target", "critic2_target", "critic1", "critic2"), members)
        alpha = cls.alpha(st) if members is None else cls.alpha(st).index_select(0, members)
        s, a, s2 = batch.obs, batch.action, batch.next_obs
        with st.autocast():
            mu, log_std = actor(s2)
            mu, log_std = full(mu), full(log_std)
            a2 = actor.buffers["center"] + actor.buffers["scale"] * torch.tanh(mu)
            soft = full(torch.minimum(q1_t(s2, a2), q2_t(s2, a2))) - alpha * expected_log_prob(mu, log_std)
            y = td_target(batch.reward, batch.terminated, soft, st.lead.cfg.gamma, batch.n_steps)
            return torch.maximum((full(q1(s, a)) - y).abs(), (full(q2(s, a)) - y).abs())

    def state_dict(self) -> dict:
        return {**super().state_dict(), "spread": self._spread.clone()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self._spread = state["spread"].to(self.device)
