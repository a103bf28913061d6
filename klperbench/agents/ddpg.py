"""DDPG (Lillicrap et al., 2016) as in the KLPER paper's Implementation Details, weighted for PER.

    y   = r + gamma * (1 - terminated) * Q_target(s', pi_target(s'))
    L_Q = mean_i w_i (Q(s_i, a_i) - y_i)^2
    L_pi = -mean_i Q(s_i, pi(s_i))
    theta' <- tau theta + (1 - tau) theta'   after every update

Networks 400-300, Adam (actor 1e-4, critic 3e-4), batch 64, 10,000 random start steps (KLPER paper);
tau 0.005 and the action entering the critic's first layer follow the TD3 paper's "Our DDPG".
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import torch

from klperbench.agents.base import (
    ActionSpec,
    Actor,
    Critic,
    DeterministicActorCritic,
    DeterministicConfig,
    UpdateResult,
    critic_loss,
    full,
    nets,
    optimizer_step,
    soft_update,
    td_target,
)
from klperbench.errors import ConfigError
from klperbench.replay.storage import Transitions


@dataclass
class DDPGConfig(DeterministicConfig):
    """The KLPER paper's DDPG settings where they differ from AgentConfig's (TD3's)."""

    name: str = "ddpg"
    hidden: list[int] = field(default_factory=lambda: [400, 300])
    actor_lr: float = 1e-4
    critic_lr: float = 3e-4
    batch_size: int = 64
    start_steps: int = 10_000
    # L2 weight decay of the critic. 0 follows the KLPER paper and the TD3 paper's "Our DDPG", which
    # drop it; the original DDPG (Lillicrap et al., 2016) used 1e-2: agent.critic_weight_decay=1e-2.
    critic_weight_decay: float = 0.0


class DDPG(DeterministicActorCritic):
    """DDPG with the KLPER paper's networks and learning rates."""

    Config = DDPGConfig
    klper_defaults = {"n_candidates": 4, "sigma": 0.1}  # the KLPER paper's DDPG values (Implementation Details)

    @classmethod
    def check_config(cls, cfg) -> None:
        super().check_config(cfg)
        if not cfg.critic_weight_decay >= 0:
            raise ConfigError(f"agent.critic_weight_decay must be >= 0, got {cfg.critic_weight_decay}")

    def __init__(self, cfg: DDPGConfig, obs_dim: int, spec: ActionSpec, device: torch.device, generator: torch.Generator):
        self._setup(cfg, spec, device, generator)
        action_dim = spec.low.shape[0]
        hidden = list(cfg.hidden)
        self.actor = Actor(obs_dim, action_dim, hidden, self.spec).to(device)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic = Critic(obs_dim, action_dim, hidden).to(device)
        self.critic_target = copy.deepcopy(self.critic)
        self.modules_to_save = {
            "actor": self.actor,
            "actor_target": self.actor_target,
            "critic": self.critic,
            "critic_target": self.critic_target,
        }
        self._stack_up({"actor": (["actor"], cfg.actor_lr, 0.0), "critic": (["critic"], cfg.critic_lr, cfg.critic_weight_decay)})

    @classmethod
    def update_stack(cls, st, batch: Transitions, weights: torch.Tensor | None, per_sample=None) -> UpdateResult:
        """The equations above, for K stacked members at once (agents/stack.py): fields (K, b, ...)."""
        cfg = st.lead.cfg
        s, a, r, s2, term = batch.obs, batch.action, batch.reward, batch.next_obs, batch.terminated
        actor, critic = st.net("actor"), st.net("critic")

        with torch.no_grad(), st.autocast():
            q_next = full(st.net("critic_target")(s2, st.net("actor_target")(s2)))
            y = td_target(r, term, q_next, cfg.gamma, batch.n_steps)

        with st.autocast():
            q = full(critic(s, a))
        loss = critic_loss([q], y, weights, per_sample)  # (K,): one per member
        optimizer_step(st.optimizers["critic"], loss)

        with st.autocast():
            pi_s = actor(s)  # not changed yet in this update: pi(S) for the KL diagnostic too
            actor_loss = -full(critic.frozen()(s, pi_s)).mean(-1)  # dQ/da only
        optimizer_step(st.optimizers["actor"], actor_loss)

        soft_update(st.params("actor_target"), st.params("actor"), cfg.tau)
        soft_update(st.params("critic_target"), st.params("critic"), cfg.tau)
        st.step_done()

        return UpdateResult(
            td_error=(q - y).detach(),
            metrics={"loss/critic": loss.detach(), "loss/actor": actor_loss.detach(), "q/mean": q.detach().mean(-1)},
            policy_actions=full(pi_s.detach()),
        )

    @classmethod
    @torch.no_grad()
    def td_errors_stack(cls, st, batch: Transitions, members: torch.Tensor | None = None) -> torch.Tensor:
        """|Q(s, a) - y|, y = r + gamma (1 - terminated) Q_target(s', pi_target(s')) (LaBER's scores)."""
        actor_t, critic_t, critic = nets(st, ("actor_target", "critic_target", "critic"), members)
        with st.autocast():
            y = td_target(
                batch.reward, batch.terminated, full(critic_t(batch.next_obs, actor_t(batch.next_obs))), st.lead.cfg.gamma, batch.n_steps
            )
            return (full(critic(batch.obs, batch.action)) - y).abs()
