"""The replay baselines LAP, PAL, LaBER, ERE and CER against their papers' formulas: priorities and losses
computed independently, sampling frequencies by chi-square, ERE's window at given updates, CER's
newest row, PAL's expected gradient equal to LAP's, and a strategy's broken loss failing its member only."""

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from scipy import stats

from klperbench.replay.base import SampleContext
from klperbench.replay.cer import CombinedReplay
from klperbench.replay.ere import EmphasizingRecentExperience, annealed_eta, window
from klperbench.replay.laber import LargeBatchReplay, laber_choice
from klperbench.replay.lap import LossAdjustedPER, PrioritizedApproximationLoss, huber, pal_loss
from klperbench.replay.storage import Storage

OBS, ACT = 3, 2


def filled(n: int, capacity: int = 1000) -> Storage:
    rng = np.random.default_rng(0)
    s = Storage(capacity, OBS, ACT)
    for _ in range(n):
        s.add(rng.normal(size=OBS), rng.normal(size=ACT), 0.0, rng.normal(size=OBS), False)
    return s


def make(cls, storage, **cfg):
    strategy = cls(OmegaConf.structured(cls.Config(capacity=storage.capacity, **cfg)), storage, torch.Generator().manual_seed(1), 0)
    for i in range(len(storage)):
        strategy.on_add(i)
    return strategy


CTX = SampleContext(lambda s: torch.zeros(s.shape[0], ACT), torch.full((ACT,), 0.1), torch.full((ACT,), 0.1, dtype=torch.float64), 0, 100)


def chi_square_p(counts: np.ndarray, probabilities: np.ndarray) -> float:
    return stats.chisquare(counts, probabilities * counts.sum()).pvalue


def test_cer_puts_the_newest_row_in_every_batch_and_the_rest_uniform():
    storage = filled(1300)  # wrapped around: the newest row is 299
    cer = make(CombinedReplay, storage)
    counts = np.zeros(1000)
    for _ in range(400):
        idx = cer.sample(64, CTX).indices
        assert idx.shape == (64,) and idx[0].item() == 299
        np.add.at(counts, idx[1:].numpy(), 1)
    assert chi_square_p(counts, np.full(1000, 1e-3)) > 1e-3


def test_ere_window_is_the_papers_formula_over_a_cycle():
    n, eta = 1_000_000, 0.996
    for k in (1, 10, 500, 1000):
        assert window(n, k, 1000, eta, 5000) == max(int(n * eta**k), 5000)
    assert window(n, 1000, 1000, eta, 5000) == int(n * eta**1000) == 18169  # 1.8% of N at the cycle's end
    assert window(n, 250, 250, eta, 5000) == window(n, 1000, 1000, eta, 5000)  # k 1000 / K: a short phase sweeps as far
    assert window(3000, 5, 1000, eta, 5000) == 3000  # never beyond what is stored
    assert annealed_eta(0.996, 1.0, 0, 100) == 0.996 and annealed_eta(0.996, 1.0, 50, 100) == pytest.approx(0.998)


def test_ere_samples_uniformly_from_the_newest_window_and_its_cycle_resumes():
    storage = filled(1000)
    ere = make(EmphasizingRecentExperience, storage, c_min=50, cycle=4, eta0=0.5, eta_final=0.5)
    windows, counts = [], np.zeros(1000)
    for u in range(400):
        b = ere.sample(64, CTX)
        c = window(1000, u % 4 + 1, 4, 0.5, 50)
        windows.append(int(b.info["ere/window"]))
        offsets = (999 - b.indices.numpy()) % 1000
        assert (offsets < c).all()
        if u % 4 == 3:  # the cycle's last update: the smallest window
            np.add.at(counts, offsets, 1)
    assert windows[:4] == [window(1000, k, 4, 0.5, 50) for k in (1, 2, 3, 4)] and windows[4:8] == windows[:4]
    c = windows[3]
    assert chi_square_p(counts[:c], np.full(c, 1 / c)) > 1e-3
    saved = ere.state_dict()
    again = EmphasizingRecentExperience(ere.cfg, storage, torch.Generator(), 0)
    again.load_state_dict(saved)
    assert torch.equal(again.sample(64, CTX).indices, ere.sample(64, CTX).indices)


def test_lap_samples_in_proportion_to_clipped_priorities_and_takes_the_huber_loss():
    storage = filled(200)
    lap = make(LossAdjustedPER, storage)
    td = torch.linspace(-6, 6, 200)
    lap.update(torch.arange(200), td)
    expected = np.maximum(np.abs(td.numpy().astype(np.float64)), 1.0) ** 0.4
    counts = np.zeros(200)
    for _ in range(500):
        b = lap.sample(256, CTX)
        assert b.weights is None  # LAP uses no importance weights
        np.add.at(counts, b.indices.numpy(), 1)
    assert chi_square_p(counts, expected / expected.sum()) > 1e-3
    assert lap.max_priority == pytest.approx(6**0.4)
    lap.on_add(5)  # a new row enters at the running maximum
    assert lap.tree.leaves(np.array([5]))[0] == pytest.approx(6**0.4)
    again = LossAdjustedPER(lap.cfg, storage, torch.Generator(), 0)  # the checkpointed state: tree, maximum, generators
    again.load_state_dict(lap.state_dict())
    assert torch.equal(again.sample(64, CTX).indices, lap.sample(64, CTX).indices) and again.max_priority == lap.max_priority
    x = torch.tensor([[-3.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.5]])
    torch.testing.assert_close(lap.critic_loss(x), torch.tensor([3.0, 0.5, 0.125, 0.0, 0.125, 0.5, 2.5]))
    torch.testing.assert_close(lap.critic_loss(torch.stack([x[0], 2 * x[0]])), huber(x[0]) + huber(2 * x[0]))


def test_pal_loss_is_the_papers_and_its_lambda_the_batch_mean_priority():
    pal = make(PrioritizedApproximationLoss, filled(50))
    td = torch.tensor([[0.5, -2.0, 3.0], [0.2, -4.0, 1.0]])  # two critics
    lam = np.mean(np.maximum(np.abs([0.5, 4.0, 3.0]), 1) ** 0.4)  # the larger |delta| of the two, clipped at 1
    per_critic = lambda d: np.where(np.abs(d) <= 1, 0.5 * d**2, np.abs(d) ** 1.4 / 1.4)  # noqa: E731
    expected = (per_critic(td[0].numpy()) + per_critic(td[1].numpy())) / lam
    np.testing.assert_allclose(pal.critic_loss(td).numpy(), expected, rtol=1e-6)
    assert pal.sample(32, CTX).weights is None


def test_pals_expected_gradient_under_uniform_sampling_is_laps_under_its_sampling():
    """Theorem 3 of the LAP paper, on a constructed set of TD errors: d/d delta of E_uniform[L_PAL]
    equals E_{i ~ LAP}[d L_Huber / d delta_i], with lambda the set's mean priority."""
    delta = torch.tensor([-5.0, -1.5, -0.7, -0.1, 0.0, 0.3, 0.9, 1.2, 2.0, 8.0], dtype=torch.float64, requires_grad=True)
    alpha = 0.4
    priority = delta.detach().abs().clamp_min(1) ** alpha
    lam = priority.mean()
    (uniform_pal,) = torch.autograd.grad((pal_loss(delta, alpha) / lam).mean(), delta)
    p = priority / priority.sum()
    (lap_expected,) = torch.autograd.grad((p * huber(delta)).sum(), delta)
    torch.testing.assert_close(uniform_pal, lap_expected, rtol=1e-12, atol=1e-15)
    pal = make(PrioritizedApproximationLoss, filled(20))
    (through_strategy,) = torch.autograd.grad(pal.critic_loss(delta.unsqueeze(0)).mean(), delta)
    torch.testing.assert_close(through_strategy, uniform_pal, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("cls", [LossAdjustedPER, PrioritizedApproximationLoss])
def test_td3_trains_each_critic_on_the_strategys_loss(cls):
    """One TD3 update with the strategy's loss: the recorded critic loss is mean_i of its per-sample
    loss of both critics' TD errors, computed here from the networks before the update."""
    from klperbench.agents.base import ActionSpec
    from klperbench.agents.td3 import TD3, TD3Config
    from klperbench.replay.storage import Transitions

    torch.manual_seed(0)
    cfg = OmegaConf.structured(TD3Config(hidden=[16], policy_noise=0.0, noise_clip=0.0))
    agent = TD3(cfg, OBS, ActionSpec(-torch.ones(ACT), torch.ones(ACT)), torch.device("cpu"), torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(2)
    bt = Transitions(
        torch.randn(32, OBS, generator=g),
        torch.rand(32, ACT, generator=g) * 2 - 1,
        5 * torch.randn(32, generator=g),
        torch.randn(32, OBS, generator=g),
        torch.zeros(32),
    )
    strategy = make(cls, filled(50))
    with torch.no_grad():
        a2 = agent.actor_target(bt.next_obs)
        y = bt.reward + 0.99 * torch.minimum(agent.critic1_target(bt.next_obs, a2), agent.critic2_target(bt.next_obs, a2))
        td = torch.stack([agent.critic1(bt.obs, bt.action) - y, agent.critic2(bt.obs, bt.action) - y])
    expected = strategy.critic_loss(td).mean()
    result = agent.update(bt, None, strategy.critic_loss)
    assert result.metrics["loss/critic"].item() == pytest.approx(expected.item(), rel=1e-6)
    assert result.metrics["loss/critic"].item() != pytest.approx(td.pow(2).sum(0).mean().item(), rel=1e-3)


# Ensembles of the baselines: tests/launch/test_ensemble.py holds every strategy's member to its solo run
# bit for bit in fp32, under TD3, DDPG and SAC (LAP's and PAL's losses, LaBER's scoring pass, ERE's
# and CER's sampling). In float64 a member is not exact for LaBER: its weights mean(p) / p_i magnify
# the batched update's rounding (K members sum in another order than one, issue #39), and at 900
# steps its member had left its solo run (an evaluation return of 66 against 72).


@pytest.mark.parametrize(
    "broken,message",
    [
        (
            lambda self, td: td.pow(2),
            "buffer=pal: critic_loss returned (2, 64) for TD errors of shape (2, 64); it must return one loss per sample, shape (64,)",
        ),
        (lambda self, td: td.sum(0) * float("nan"), "buffer=pal: critic_loss returned a NaN or inf"),
    ],
)
def test_a_strategy_whose_loss_is_broken_fails_its_member_and_the_others_finish(compose, tmp_path, monkeypatch, broken, message):
    from klperbench.run.train import Trainer

    monkeypatch.setattr(PrioritizedApproximationLoss, "critic_loss", broken)
    base = [
        "env=inverted_pendulum",
        "train.total_steps=600",
        "train.start_steps=200",
        "train.eval_every=300",
        "train.eval_episodes=1",
        "agent.batch_size=64",
        "log.progress=none",
    ]
    uniform_alone = Trainer(compose([*base, "buffer=uniform"]), tmp_path / "alone").run()
    results = Trainer.group([(compose([*base, f"buffer={b}"]), tmp_path / b) for b in ("pal", "uniform")]).run_all()
    assert results[0].error is not None and message in str(results[0].error)
    assert results[1].error is None
    assert [e["env_step"] for e in results[1].evaluations] == [0, 300, 600]
    assert len(uniform_alone.evaluations) == 3


def test_laber_draws_in_proportion_to_td_errors_with_laber_means_weights():
    p = torch.tensor([0.0, 0.5, 1.0, 2.0, 4.5, 8.0])
    chosen, weights = laber_choice(p, 200_000, torch.Generator().manual_seed(0))
    counts = np.bincount(chosen.numpy(), minlength=6)
    assert counts[0] == 0 and chi_square_p(counts[1:], (p[1:] / p.sum()).numpy()) > 1e-3
    torch.testing.assert_close(weights, (p.mean() / p[chosen]).float())
    chosen, weights = laber_choice(torch.zeros(6), 50, torch.Generator().manual_seed(0))  # nothing to prefer: uniform, weights 1
    assert torch.equal(weights, torch.ones(50))


def test_laber_scores_its_large_batch_with_the_critics_td_errors():
    """TD3's TD errors of the m b candidates (the unsmoothed target, computed here from the networks)
    are LaBER's priorities; the trained rows and weights follow from them and the strategy's generator."""
    from klperbench.agents.base import ActionSpec
    from klperbench.agents.td3 import TD3, TD3Config

    torch.manual_seed(0)
    agent = TD3(
        OmegaConf.structured(TD3Config(hidden=[16])),
        OBS,
        ActionSpec(-torch.ones(ACT), torch.ones(ACT)),
        torch.device("cpu"),
        torch.Generator().manual_seed(0),
    )
    storage = filled(300)
    laber = make(LargeBatchReplay, storage, m=4)
    ctx = SampleContext(agent.act, agent.exploration_std, torch.full((ACT,), 0.1, dtype=torch.float64), 0, 100, None, agent.td_errors)
    draws = torch.Generator().manual_seed(1)
    b = laber.sample(16, ctx)
    idx = torch.randint(0, 300, (64,), generator=draws)
    t = storage.get(idx)
    with torch.no_grad():
        y = t.reward + 0.99 * (1 - t.terminated) * torch.minimum(
            agent.critic1_target(t.next_obs, agent.actor_target(t.next_obs)),
            agent.critic2_target(t.next_obs, agent.actor_target(t.next_obs)),
        )
        td = torch.maximum((agent.critic1(t.obs, t.action) - y).abs(), (agent.critic2(t.obs, t.action) - y).abs())
    chosen, weights = laber_choice(td, 16, draws)
    assert torch.equal(b.indices, idx[chosen])
    torch.testing.assert_close(b.weights, weights)
    torch.testing.assert_close(b.data.obs, storage.get(idx[chosen]).obs)
