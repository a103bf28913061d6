"""TD3 and DDPG targets: terminated stops bootstrapping, truncated does not."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from klperbench.agents.adam import Adam
from klperbench.agents.base import ActionSpec, soft_update, td_target
from klperbench.agents.ddpg import DDPG, DDPGConfig
from klperbench.agents.stack import member_slice
from klperbench.agents.td3 import TD3, TD3Config
from klperbench.replay.storage import Transitions

OBS, ACT, B = 5, 2, 6
GAMMA = 0.9


def batch(terminated):
    g = torch.Generator().manual_seed(0)
    return Transitions(
        obs=torch.randn(B, OBS, generator=g),
        action=torch.rand(B, ACT, generator=g) * 2 - 1,
        reward=torch.randn(B, generator=g),
        next_obs=torch.randn(B, OBS, generator=g),
        terminated=torch.tensor(terminated, dtype=torch.float32),
    )


SPEC = ActionSpec(-torch.ones(ACT), torch.ones(ACT))
TERMINATED = [1, 0, 1, 0, 0, 1]


def test_td_target_formula():
    r, term, q = torch.tensor([1.0, 2.0]), torch.tensor([1.0, 0.0]), torch.tensor([10.0, 10.0])
    assert td_target(r, term, q, 0.99).tolist() == pytest.approx([1.0, 2.0 + 9.9])


def test_ddpg_critic_loss_uses_bootstrap_only_when_not_terminated():
    torch.manual_seed(0)
    agent = DDPG(
        OmegaConf.structured(DDPGConfig(gamma=GAMMA, hidden=[16, 16])), OBS, SPEC, torch.device("cpu"), torch.Generator().manual_seed(0)
    )
    bt = batch(TERMINATED)
    with torch.no_grad():
        q_next = agent.critic_target(bt.next_obs, agent.actor_target(bt.next_obs))
        y = bt.reward + GAMMA * (1 - bt.terminated) * q_next
        expected = ((agent.critic(bt.obs, bt.action) - y) ** 2).mean()
        # a terminated transition's target is its reward alone
        assert torch.allclose(y[bt.terminated == 1], bt.reward[bt.terminated == 1])
    result = agent.update(bt, None)
    assert result.metrics["loss/critic"].item() == pytest.approx(expected.item(), rel=1e-6)


def test_td3_target_is_clipped_double_q_with_terminated_mask():
    torch.manual_seed(0)
    cfg = OmegaConf.structured(TD3Config(gamma=GAMMA, hidden=[16, 16], policy_noise=0.0, noise_clip=0.0))
    agent = TD3(cfg, OBS, SPEC, torch.device("cpu"), torch.Generator().manual_seed(0))
    bt = batch(TERMINATED)
    weights = torch.linspace(0.2, 1.0, B)
    with torch.no_grad():
        a2 = agent.actor_target(bt.next_obs)
        q_next = torch.minimum(agent.critic1_target(bt.next_obs, a2), agent.critic2_target(bt.next_obs, a2))
        y = bt.reward + GAMMA * (1 - bt.terminated) * q_next
        q1, q2 = agent.critic1(bt.obs, bt.action), agent.critic2(bt.obs, bt.action)
        expected = (weights * (q1 - y) ** 2).mean() + (weights * (q2 - y) ** 2).mean()
        expected_td = torch.maximum((q1 - y).abs(), (q2 - y).abs())
    result = agent.update(bt, weights)
    assert result.metrics["loss/critic"].item() == pytest.approx(expected.item(), rel=1e-6)
    torch.testing.assert_close(result.td_error, expected_td)


def test_td3_delays_actor_and_target_updates():
    torch.manual_seed(0)
    agent = TD3(
        OmegaConf.structured(TD3Config(hidden=[8], policy_delay=2)), OBS, SPEC, torch.device("cpu"), torch.Generator().manual_seed(0)
    )
    before = [p.clone() for p in agent.actor.parameters()]
    target_before = [p.clone() for p in agent.critic1_target.parameters()]
    agent.update(batch(TERMINATED), None)
    assert all(torch.equal(a, b) for a, b in zip(before, agent.actor.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(target_before, agent.critic1_target.parameters()))
    agent.update(batch(TERMINATED), None)
    assert not all(torch.equal(a, b) for a, b in zip(before, agent.actor.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(target_before, agent.critic1_target.parameters()))


@pytest.mark.parametrize("cls,config", [(TD3, TD3Config), (DDPG, DDPGConfig)])
def test_actor_step_follows_dq_da_and_leaves_the_critic_gradient_alone(cls, config):
    """The actor's loss -mean Q1(s, pi(s)) reaches the actor through dQ1/da (Adam's first step moves
    each weight by lr * sign of its gradient); the critic's gradient after the update is that of the
    critic loss alone (the actor's loss does not add to it: the critic is frozen in the actor step)."""
    import copy

    torch.manual_seed(0)
    extra = {"policy_delay": 1, "policy_noise": 0.0, "noise_clip": 0.0} if cls is TD3 else {}
    agent = cls(
        OmegaConf.structured(config(hidden=[8, 8], gamma=GAMMA, **extra)), OBS, SPEC, torch.device("cpu"), torch.Generator().manual_seed(0)
    )
    critic_name = "critic1" if cls is TD3 else "critic"
    names = ("critic1", "critic2") if cls is TD3 else ("critic",)
    ref = copy.deepcopy(agent)
    bt = batch(TERMINATED)
    with torch.no_grad():
        a2 = ref.actor_target(bt.next_obs)
        targets = [ref.modules_to_save[n + "_target"] for n in names]
        y = bt.reward + GAMMA * (1 - bt.terminated) * torch.stack([t(bt.next_obs, a2) for t in targets]).min(0).values
    ref_critics = [ref.modules_to_save[n] for n in names]
    critic_loss = sum(((c(bt.obs, bt.action) - y) ** 2).mean() for c in ref_critics)
    grads = torch.autograd.grad(critic_loss, [p for c in ref_critics for p in c.parameters()])
    actor_before = [p.clone() for p in agent.actor.parameters()]
    agent.update(bt, None)
    stacked = [(p, t) for n in names for p, t in zip(agent.stack.params(n), agent.stack.net(n).transposed)]
    for g, (p, transposed) in zip(grads, stacked):
        torch.testing.assert_close(member_slice(p.grad, 0, transposed), g)
    critic = copy.deepcopy(agent.modules_to_save[critic_name])  # the updated critic the actor step used
    actor = copy.deepcopy(ref.actor)
    actor_loss = -critic(bt.obs, actor(bt.obs)).mean()
    actor_grads = torch.autograd.grad(actor_loss, list(actor.parameters()))
    for before, after, g in zip(actor_before, agent.actor.parameters(), actor_grads):
        moved = (after - before).detach()
        big = g.abs() > 1e-6
        assert big.any() and torch.equal(torch.sign(moved[big]), -torch.sign(g[big]))


def test_soft_update_formula():
    src, dst = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    expected = [0.1 * s + 0.9 * d for s, d in zip(src.parameters(), dst.parameters())]
    soft_update(list(dst.parameters()), list(src.parameters()), 0.1)
    for e, d in zip(expected, dst.parameters()):
        torch.testing.assert_close(d, e)


def test_actions_respect_bounds_and_exploration_scale():
    spec = ActionSpec(torch.tensor([-3.0, 0.0]), torch.tensor([3.0, 1.0]))
    agent = TD3(OmegaConf.structured(TD3Config(hidden=[8])), OBS, spec, torch.device("cpu"), torch.Generator().manual_seed(0))
    torch.testing.assert_close(agent.exploration_std, torch.tensor([0.3, 0.05]))
    a = agent.explore(torch.randn(2000, OBS) * 100)  # large inputs push the actor to its bounds
    assert (a[:, 0] >= -3).all() and (a[:, 0] <= 3).all() and (a[:, 1] >= 0).all() and (a[:, 1] <= 1).all()
    obs = torch.zeros(1, OBS).expand(20000, OBS)  # the actor's output at 0 lies well inside the bounds
    noise = agent.explore(obs) - agent.act(obs)
    torch.testing.assert_close(noise.std(0), torch.tensor([0.3, 0.05]), rtol=0.03, atol=0)
    torch.testing.assert_close(noise.mean(0), torch.zeros(2), rtol=0, atol=0.01)


class Countdown(gym.Env):
    """obs = [step in episode, episode number]; terminates when the action's first entry > 0.8,
    and a TimeLimit of 10 truncates the rest."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.ep = 0, getattr(self, "ep", -1) + 1
        return np.array([0.0, self.ep]), {}

    def step(self, action):
        self.t += 1
        return np.array([float(self.t), self.ep]), 1.0, bool(action[0] > 0.8), False, {}


def test_loop_stores_terminated_not_truncated(compose, tmp_path):
    from klperbench.run.train import Trainer

    gym.register(id="KlperbenchTest/Countdown-v0", entry_point=Countdown, max_episode_steps=10)
    cfg = compose(
        [
            "env.id=KlperbenchTest/Countdown-v0",
            "env.name=countdown",
            "train.total_steps=400",
            "train.start_steps=399",
            "train.eval_every=400",
            "train.eval_episodes=1",
            "agent.batch_size=8",
            "buffer=uniform",
            "buffer.capacity=1000",
            "log.progress=none",
        ]
    )
    trainer = Trainer(cfg, tmp_path)
    trainer.run()
    s = trainer.storage
    obs, nxt, term, act = (s.field(k)[: len(s)].numpy() for k in ("obs", "next_obs", "terminated", "action"))
    np.testing.assert_array_equal(term, (act[:, 0] > 0.8).astype(np.float32))
    truncated = (nxt[:, 0] == 10) & (term == 0)
    assert truncated.sum() > 5  # some episodes ran into the time limit...
    # ...stored as non-terminal, with the episode's true last observation as next state
    np.testing.assert_array_equal(nxt[truncated][:, 1], obs[truncated][:, 1])
    np.testing.assert_array_equal(nxt[:, 0], obs[:, 0] + 1)


def test_ddpg_critic_weight_decay_is_l2_on_the_critic_only():
    """agent.critic_weight_decay (the original DDPG's 1e-2): Adam's L2 term on the critic's parameters;
    default 0 (the KLPER paper, "Our DDPG")."""
    assert DDPGConfig().critic_weight_decay == 0.0
    agent = DDPG(
        OmegaConf.structured(DDPGConfig(hidden=[8], critic_weight_decay=1e-2)),
        OBS,
        SPEC,
        torch.device("cpu"),
        torch.Generator().manual_seed(0),
    )
    assert [g["weight_decay"] for g in agent.optimizers["critic"].param_groups] == [1e-2]
    assert [g["weight_decay"] for g in agent.optimizers["actor"].param_groups] == [0.0]
    # with zero gradient, one Adam step moves each parameter by -lr * sign(w theta) (bias-corrected m/sqrt(v))
    p = torch.nn.Parameter(torch.tensor([0.5, -2.0]))
    opt = Adam([p], lr=0.1, weight_decay=1e-2)
    p.grad = torch.zeros(2)
    opt.step()
    assert p.detach().tolist() == pytest.approx([0.4, -1.9], abs=1e-6)


def test_bad_ddpg_weight_decay_is_refused():
    from klperbench.errors import ConfigError

    with pytest.raises(ConfigError, match="agent.critic_weight_decay must be >= 0, got -0.1"):
        DDPG.check_config(DDPGConfig(critic_weight_decay=-0.1))
