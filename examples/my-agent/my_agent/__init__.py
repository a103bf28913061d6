# my-agent/my_agent/__init__.py
import copy
from dataclasses import dataclass, field

import torch
from torch import nn

from klperbench.agents.base import Agent, AgentConfig, UpdateResult, check_ranges


@dataclass
class PlainDDPGConfig(AgentConfig):  # every field becomes agent.<field>=... on the command line
    name: str = "plain_ddpg"
    start_steps: int = 1_000
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    expl_noise: float = 0.1  # exploration std, a fraction of the action scale


def mlp(sizes: list[int], last: nn.Module) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers += [nn.Linear(sizes[i], sizes[i + 1]), nn.ReLU()]
    return nn.Sequential(*layers[:-1], last)


class PlainDDPG(Agent):
    """DDPG in plain PyTorch (Lillicrap et al., 2016), trained one member at a time."""

    Config = PlainDDPGConfig
    precisions = ("fp32", "fp64")  # fp64 needs to_dtype below; precision=bf16 is refused before the run

    @classmethod
    def check_config(cls, cfg) -> None:
        check_ranges([(cfg.expl_noise >= 0, f"agent.expl_noise must be >= 0, got {cfg.expl_noise}"),
                      (0 < cfg.tau <= 1, f"agent.tau must be in (0, 1], got {cfg.tau}")])

    def __init__(self, cfg, obs_dim, spec, device, generator):
        self.cfg, self.spec, self.generator = cfg, spec.to(device), generator
        action_dim = spec.low.shape[0]
        self.actor = mlp([obs_dim, *cfg.hidden, action_dim], nn.Tanh()).to(device)
        self.critic = mlp([obs_dim + action_dim, *cfg.hidden, 1], nn.Identity()).to(device)
        self.actor_target, self.critic_target = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        self.make_optimizers()

    def make_optimizers(self) -> None:
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=self.cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=self.cfg.critic_lr)

    def to_dtype(self, dtype) -> None:  # precision=fp64
        for m in (self.actor, self.critic, self.actor_target, self.critic_target):
            m.to(dtype)
        self.make_optimizers()

    def pi(self, actor, obs):
        return self.spec.center + self.spec.scale * actor(obs)

    def q(self, critic, obs, action):
        return critic(torch.cat([obs, action], dim=-1)).squeeze(-1)

    @property
    def exploration_std(self):  # (l,), action units: the off-policy measure's unit
        return self.cfg.expl_noise * self.spec.scale

    @torch.no_grad()
    def act(self, obs):
        return self.pi(self.actor, obs.to(self.actor[0].weight.dtype))

    @torch.no_grad()
    def explore(self, obs):
        a = self.act(obs)
        noise = torch.randn(a.shape, generator=self.generator, device=a.device) * self.exploration_std
        return torch.maximum(torch.minimum(a + noise, self.spec.high), self.spec.low)

    def update(self, batch, weights):
        dtype = self.actor[0].weight.dtype
        s, a, r, s2, done = (x.to(dtype) for x in (batch.obs, batch.action, batch.reward, batch.next_obs, batch.terminated))
        with torch.no_grad():  # `terminated` alone stops bootstrapping; a time-limit cut is stored as 0
            y = r + self.cfg.gamma * (1 - done) * self.q(self.critic_target, s2, self.pi(self.actor_target, s2))
        td = self.q(self.critic, s, a) - y
        critic_loss = (td.pow(2) if weights is None else weights.to(dtype) * td.pow(2)).mean()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        actor_loss = -self.q(self.critic, s, self.pi(self.actor, s)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        with torch.no_grad():
            for target, source in ((self.actor_target, self.actor), (self.critic_target, self.critic)):
                for pt, ps in zip(target.parameters(), source.parameters()):
                    pt.lerp_(ps, self.cfg.tau)
        return UpdateResult(td_error=td.detach(), metrics={"loss/critic": critic_loss.detach(), "loss/actor": actor_loss.detach()})

    def state_dict(self):
        return {"modules": [m.state_dict() for m in (self.actor, self.critic, self.actor_target, self.critic_target)],
                "optimizers": [self.actor_opt.state_dict(), self.critic_opt.state_dict()],
                "generator": self.generator.get_state()}

    def load_state_dict(self, state):
        for m, saved in zip((self.actor, self.critic, self.actor_target, self.critic_target), state["modules"]):
            m.load_state_dict(saved)
        self.actor_opt.load_state_dict(state["optimizers"][0])
        self.critic_opt.load_state_dict(state["optimizers"][1])
        self.generator.set_state(state["generator"])
