"""TD3 (Fujimoto, van Hoof and Meger, 2018), written as the paper's equations, weighted for PER.

Critic target, clipped double Q with target policy smoothing:
    a'  = clip(pi_target(s') + clip(eps, -c, c), low, high),   eps ~ N(0, (policy_noise * scale)^2)
    y   = r + gamma * (1 - terminated) * min(Q1_target(s', a'), Q2_target(s', a'))
    L_Q = mean_i w_i (Q1(s_i, a_i) - y_i)^2 + mean_i w_i (Q2(s_i, a_i) - y_i)^2
Every `policy_delay` critic updates, the actor and all targets are updated:
    L_pi = -mean_i Q1(s_i, pi(s_i));  theta' <- tau theta + (1 - tau) theta'
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from klperbench.agents.base import (
    ActionSpec,
    Actor,
    Critic,
    DeterministicActorCritic,
    DeterministicConfig,
    UpdateResult,
    check_ranges,
    critic_loss,
    full,
    nets,
    optimizer_step,
    soft_update,
    td_target,
)
from klperbench.replay.storage import Transitions


@dataclass
class TD3Config(DeterministicConfig):
    """AgentConfig's shared fields (the KLPER paper's TD3 values) plus TD3's own."""

    name: str = "td3"
    policy_noise: float = 0.2  # target policy smoothing std, fraction of the action scale
    noise_clip: float = 0.5  # its clip, fraction of the action scale
    policy_delay: int = 2


class TD3(DeterministicActorCritic):
    """TD3: twin critics, clipped double Q, target policy smoothing, delayed actor updates."""

    Config = TD3Config
    klper_defaults = {"n_candidates": 8, "sigma": 0.2}  # the KLPER paper's TD3 values (Implementation Details)

    @classmethod
    def check_config(cls, cfg) -> None:
        super().check_config(cfg)
        check_ranges(
            [
                (cfg.policy_delay >= 1, f"agent.policy_delay must be >= 1, got {cfg.policy_delay}"),
                (cfg.policy_noise >= 0, f"agent.policy_noise must be >= 0 (a standard deviation), got {cfg.policy_noise}"),
                (cfg.noise_clip >= 0, f"agent.noise_clip must be >= 0 (the smoothing noise is clipped to [-c, c]), got {cfg.noise_clip}"),
            ]
        )

    def __init__(self, cfg: TD3Config, obs_dim: int, spec: ActionSpec, device: torch.device, generator: torch.Generator):
        self._setup(cfg, spec, device, generator)
        action_dim = spec.low.shape[0]
        hidden = list(cfg.hidden)
        self.actor = Actor(obs_dim, action_dim, hidden, self.spec).to(device)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic1 = Critic(obs_dim, action_dim, hidden).to(device)
        self.critic2 = Critic(obs_dim, action_dim, hidden).to(device)
        self.critic1_target = copy.deepcopy(self.critic1)
        self.critic2_target = copy.deepcopy(self.critic2)
        self.modules_to_save = {
            "actor": self.actor,
            "actor_target": self.actor_target,
            "critic1": self.critic1,
            "critic2": self.critic2,
            "critic1_target": self.critic1_target,
            "critic2_target": self.critic2_target,
        }
        self._stack_up({"actor": (["actor"], cfg.actor_lr, 0.0), "critic": (["critic1", "critic2"], cfg.critic_lr, 0.0)})
        self._smooth_std = (cfg.policy_noise * self.spec.scale).float()
        self._smooth_clip = (cfg.noise_clip * self.spec.scale).float()

    @classmethod
    def update_stack(cls, st, batch: Transitions, weights: torch.Tensor | None, per_sample=None) -> UpdateResult:
        """The equations above, for K stacked members at once (agents/stack.py): fields (K, b, ...)."""
        lead, cfg = st.lead, st.lead.cfg
        s, a, r, s2, term = batch.obs, batch.action, batch.reward, batch.next_obs, batch.terminated
        actor, critic1, critic2 = st.net("actor"), st.net("critic1"), st.net("critic2")
        low, high, clip = lead.spec.low, lead.spec.high, lead._smooth_clip

        with torch.no_grad(), st.autocast():
            eps = torch.maximum(torch.minimum(st.noise(a.shape, lead._smooth_std), clip), -clip)
            a2 = torch.maximum(torch.minimum(st.net("actor_target")(s2) + eps, high), low)
            q_next = full(torch.minimum(st.net("critic1_target")(s2, a2), st.net("critic2_target")(s2, a2)))
            y = td_target(r, term, q_next, cfg.gamma, batch.n_steps)

        with st.autocast():
            q1, q2 = full(critic1(s, a)), full(critic2(s, a))
        loss = critic_loss([q1, q2], y, weights, per_sample)  # (K,): one per member
        optimizer_step(st.optimizers["critic"], loss)

        metrics = {"loss/critic": loss.detach(), "q/mean": q1.detach().mean(-1)}
        st.step_done()
        pi_s = None
        if st.total_updates % cfg.policy_delay == 0:
            with st.autocast():
                pi_s = actor(s)  # the actor has not changed yet in this update: pi(S) for the diagnostic too
                actor_loss = -full(critic1.frozen()(s, pi_s)).mean(-1)  # dQ1/da only
            optimizer_step(st.optimizers["actor"], actor_loss)
            for name in ("actor", "critic1", "critic2"):
                soft_update(st.params(f"{name}_target"), st.params(name), cfg.tau)
            metrics["loss/actor"] = actor_loss.detach()  # logged on the updates that have one

        td_error = torch.maximum((q1 - y).abs(), (q2 - y).abs()).detach()
        return UpdateResult(td_error=td_error, metrics=metrics, policy_actions=None if pi_s is None else full(pi_s.detach()))

    @classmethod
    @torch.no_grad()
    def td_errors_stack(cls, st, batch: Transitions, members: torch.Tensor | None = None) -> torch.Tensor:
        """max_j |Q_j(s, a) - y|, y = r + gamma (1 - terminated) min_j Q_target_j(s', pi_target(s')): the target
        above without its smoothing noise (LaBER's scores draw nothing)."""
        actor_t, q1_t, q2_t, q1, q2 = nets(st, ("actor_target", "critic1_target", "critic2_target", "critic1", "critic2"), members)
        s, a, s2 = batch.obs, batch.action, batch.next_obs
        with st.autocast():
            a2 = actor_t(s2)
            y = td_target(batch.reward, batch.terminated, full(torch.minimum(q1_t(s2, a2), q2_t(s2, a2))), st.lead.cfg.gamma, batch.n_steps)
            return torch.maximum((full(q1(s, a)) - y).abs(), (full(q2(s, a)) - y).abs())
