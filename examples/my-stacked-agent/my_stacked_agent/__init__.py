# my-stacked-agent/my_stacked_agent/__init__.py
import copy
from dataclasses import dataclass

import torch

from klperbench.agents.base import (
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


@dataclass
class DelayedDDPGConfig(DeterministicConfig):
    name: str = "delayed_ddpg"
    policy_delay: int = 2  # the actor and the targets update every policy_delay critic updates


class DelayedDDPG(DeterministicActorCritic):
    """DDPG with delayed actor and target updates, written once for K stacked members."""

    Config = DelayedDDPGConfig
    klper_defaults = {"n_candidates": 4, "sigma": 0.1}

    @classmethod
    def check_config(cls, cfg):
        super().check_config(cfg)
        check_ranges([(cfg.policy_delay >= 1, f"agent.policy_delay must be >= 1, got {cfg.policy_delay}")])

    def __init__(self, cfg, obs_dim, spec, device, generator):
        self._setup(cfg, spec, device, generator)
        action_dim, hidden = spec.low.shape[0], list(cfg.hidden)
        self.actor = Actor(obs_dim, action_dim, hidden, self.spec).to(device)
        self.critic = Critic(obs_dim, action_dim, hidden).to(device)
        self.actor_target, self.critic_target = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        self.modules_to_save = {"actor": self.actor, "critic": self.critic}
        self.modules_to_save |= {"actor_target": self.actor_target, "critic_target": self.critic_target}
        self._stack_up({"actor": (["actor"], cfg.actor_lr, 0.0), "critic": (["critic"], cfg.critic_lr, 0.0)})

    @classmethod
    def update_stack(cls, st, batch, weights, per_sample=None):
        cfg = st.lead.cfg
        s, a, r, s2, term = batch.obs, batch.action, batch.reward, batch.next_obs, batch.terminated
        with torch.no_grad(), st.autocast():  # y = r + gamma (1 - terminated) Q'(s', pi'(s'))
            y = td_target(r, term, full(st.net("critic_target")(s2, st.net("actor_target")(s2))), cfg.gamma, batch.n_steps)
        with st.autocast():
            q = full(st.net("critic")(s, a))
        loss = critic_loss([q], y, weights, per_sample)  # (K,): one loss per member
        optimizer_step(st.optimizers["critic"], loss)
        st.step_done()
        metrics, pi_s = {"loss/critic": loss.detach(), "q/mean": q.detach().mean(-1)}, None
        if st.total_updates % cfg.policy_delay == 0:
            with st.autocast():
                pi_s = st.net("actor")(s)
                actor_loss = -full(st.net("critic").frozen()(s, pi_s)).mean(-1)  # dQ/da only
            optimizer_step(st.optimizers["actor"], actor_loss)
            for name in ("actor", "critic"):
                soft_update(st.params(f"{name}_target"), st.params(name), cfg.tau)
            metrics["loss/actor"] = actor_loss.detach()
        return UpdateResult(td_error=(q - y).detach(), metrics=metrics, policy_actions=None if pi_s is None else full(pi_s.detach()))

    @classmethod
    @torch.no_grad()
    def td_errors_stack(cls, st, batch, members=None):
        actor_t, critic_t, critic = nets(st, ("actor_target", "critic_target", "critic"), members)
        with st.autocast():
            next_q = full(critic_t(batch.next_obs, actor_t(batch.next_obs)))
            y = td_target(batch.reward, batch.terminated, next_q, st.lead.cfg.gamma, batch.n_steps)
            return (full(critic(batch.obs, batch.action)) - y).abs()
