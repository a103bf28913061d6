"""SAC (agents/sac.py) against independent computations: the tanh-Gaussian density, the policy's
spread, one whole update written plainly from the paper's equations, and KLPER's scores for SAC."""

import copy
import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from scipy import integrate

from klperbench.agents.base import ActionSpec
from klperbench.agents.sac import SAC, SACConfig, expected_log_prob, policy_spread, squashed_sample
from klperbench.replay.base import SampleContext
from klperbench.replay.kl import offpolicy_measure
from klperbench.replay.klper import KLPER, KLPERTrueNoise
from klperbench.replay.storage import Storage, Transitions

OBS, ACT, B = 5, 2, 8
GAMMA = 0.9


def make(seed=0, spec=None, dtype=torch.float64, **cfg):
    torch.manual_seed(seed)
    agent = SAC(
        OmegaConf.structured(SACConfig(hidden=[16, 16], gamma=GAMMA, **cfg)),
        OBS,
        spec or ActionSpec(-torch.ones(ACT), torch.ones(ACT)),
        torch.device("cpu"),
        torch.Generator().manual_seed(seed),
    )
    if dtype is torch.float64:
        agent.to_dtype(torch.float64)
    return agent


def batch(seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(100 + seed)
    return Transitions(
        torch.randn(B, OBS, generator=g, dtype=dtype),
        torch.rand(B, ACT, generator=g, dtype=dtype) * 2 - 1,
        torch.randn(B, generator=g, dtype=dtype),
        torch.randn(B, OBS, generator=g, dtype=dtype),
        torch.tensor([1, 0, 0, 1, 0, 0, 0, 1], dtype=dtype),
    )


def test_log_probability_is_the_tanh_gaussian_density():
    """log pi of tanh(u) equals torch.distributions' tanh-transformed Normal, stays finite where
    1 - tanh(u)^2 underflows, and its density integrates to 1 over (-1, 1)."""
    g = torch.Generator().manual_seed(0)
    mu, log_std = torch.randn(500, 3, generator=g, dtype=torch.float64), torch.randn(500, 3, generator=g, dtype=torch.float64) * 0.5
    eps = torch.randn(500, 3, generator=g, dtype=torch.float64)
    a, logp = squashed_sample(mu, log_std, eps)
    dist = torch.distributions.TransformedDistribution(torch.distributions.Normal(mu, log_std.exp()), [torch.distributions.TanhTransform()])
    torch.testing.assert_close(a, torch.tanh(mu + log_std.exp() * eps))
    u = mu + log_std.exp() * eps
    textbook = torch.distributions.Normal(mu, log_std.exp()).log_prob(u) - torch.log(1 - torch.tanh(u) ** 2)
    inside = (u.abs() < 5).all(-1)  # where 1 - tanh(u)^2 keeps its digits in float64
    assert inside.sum() > 400
    torch.testing.assert_close(logp[inside], textbook.sum(-1)[inside], rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(logp, dist.log_prob(a).sum(-1), rtol=1e-6, atol=1e-6)  # its atanh(a) loses digits near |a| = 1
    _, far = squashed_sample(torch.tensor([[40.0]]), torch.tensor([[0.0]]), torch.tensor([[0.0]]))
    assert torch.isfinite(far).all()
    for m, s in ((0.3, 0.5), (-1.2, 0.1), (2.0, 1.5)):

        def density(x, m=m, s=s):
            u = math.atanh(x)
            _, lp = squashed_sample(torch.tensor([[m]]), torch.tensor([[math.log(s)]]), torch.tensor([[(u - m) / s]]))
            return math.exp(lp.item())

        assert integrate.quad(density, -1, 1, limit=200, points=[math.tanh(m)])[0] == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("sigma,rtol", [(0.05, 1e-9), (0.3, 1e-9), (1.0, 1e-5), (2.0, 5e-3), (math.exp(2), 0.1)])
def test_policy_spread_is_the_deviations_root_mean_square(sigma, rtol):
    """scale * sqrt(E[(tanh(mu + sigma eps) - tanh(mu))^2]) over eps ~ N(0, 1), averaged over states:
    against scipy's adaptive quadrature, to the accuracy HERMITE_NODES states for each sigma."""
    mu = torch.tensor([[[0.0, 1.5], [-2.0, 0.3], [0.7, -3.0]]], dtype=torch.float64)
    log_std = torch.full_like(mu, math.log(sigma))
    scale = torch.tensor([[[1.0, 3.0]]], dtype=torch.float64)

    def second_moment(m):
        f = lambda e: (math.tanh(m + sigma * e) - math.tanh(m)) ** 2 * math.exp(-e * e / 2) / math.sqrt(2 * math.pi)  # noqa: E731
        return integrate.quad(f, -40, 40, limit=400, points=[0.0, -m / sigma])[0]

    expected = [scale[0, 0, j].item() * math.sqrt(np.mean([second_moment(mu[0, i, j].item()) for i in range(3)])) for j in range(2)]
    np.testing.assert_allclose(policy_spread(mu, log_std, scale)[0].numpy(), expected, rtol=rtol)


def textbook_expected_log_prob(m: float, s: float) -> float:
    """E_eps[log pi(tanh(m + s eps))] of one dimension by scipy's adaptive quadrature, with
    log(1 - tanh(u)^2) = -2 log cosh u = 2 (log 2 - |u| - log1p(exp(-2 |u|)))."""

    def f(e):
        u = m + s * e
        log_normal = -0.5 * e * e - math.log(s) - 0.5 * math.log(2 * math.pi)
        return (log_normal - 2 * (math.log(2) - abs(u) - math.log1p(math.exp(-2 * abs(u))))) * math.exp(-e * e / 2) / math.sqrt(2 * math.pi)

    return integrate.quad(f, -40, 40, limit=400, points=[0.0, -m / s])[0]


@pytest.mark.parametrize("sigma,atol", [(0.05, 1e-12), (0.3, 1e-12), (1.0, 1e-7), (2.0, 5e-4), (math.exp(2), 0.05)])
def test_expected_log_prob_is_the_mean_of_what_sampling_gives(sigma, atol):
    """E[log pi] over the policy's draws, summed over dimensions: against scipy's quadrature of the
    textbook density, to the accuracy HERMITE_NODES gives each sigma (measured: 4e-16, 4e-8, 2e-4 and
    0.03 nats at sigma 0.3, 1, 2 and e^2, log sigma's upper clamp); the mean over 200,000 of
    squashed_sample's own draws lies within 4 standard errors of it (plus that accuracy); and for a
    narrow policy it lies 1/2 nat per dimension below log pi at eps = 0, LaBER's score before."""
    mu = torch.tensor([[0.0, 1.5], [-2.0, 0.3], [0.7, -3.0]], dtype=torch.float64)
    log_std = torch.full_like(mu, math.log(sigma))
    expected = [sum(textbook_expected_log_prob(mu[i, j].item(), sigma) for j in range(2)) for i in range(3)]
    np.testing.assert_allclose(expected_log_prob(mu, log_std).numpy(), expected, rtol=0, atol=atol)
    eps = torch.randn(200_000, 3, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    _, logp = squashed_sample(mu.expand_as(eps), log_std.expand_as(eps), eps)
    error = logp.std(0) / math.sqrt(eps.shape[0])
    assert ((logp.mean(0) - expected_log_prob(mu, log_std)).abs() < 4 * error + atol).all()
    if sigma < 0.1:  # tanh nearly linear over the policy's spread: the gap is E[eps^2] / 2 per dimension
        _, at_mode = squashed_sample(mu, log_std, torch.zeros_like(mu))
        np.testing.assert_allclose((at_mode - expected_log_prob(mu, log_std)).numpy(), 2 * 0.5, atol=0.01)


def test_laber_scores_sac_rows_with_the_soft_target_in_expectation():
    """td_errors (LaBER's scores): max_j |Q_j(s, a) - y| with y = r + gamma (1 - terminated)
    (min_j Q'_j(s', a') - alpha E[log pi(.|s')]) at the median next action a' = tanh(mu(s')) (the box
    is [-1, 1]), computed here with scipy's quadrature for the expectation."""
    agent = make(seed=3)
    bt = batch(seed=1)
    with torch.no_grad():
        mu, log_std = agent.actor(bt.next_obs)
        a2 = torch.tanh(mu)
        alpha = agent.modules_to_save["log_alpha"].log_alpha.exp()
        e_logp = torch.tensor(
            [sum(textbook_expected_log_prob(mu[i, j].item(), log_std[i, j].exp().item()) for j in range(ACT)) for i in range(B)],
            dtype=torch.float64,
        )
        q_next = torch.minimum(agent.critic1_target(bt.next_obs, a2), agent.critic2_target(bt.next_obs, a2))
        y = bt.reward + GAMMA * (1 - bt.terminated) * (q_next - alpha * e_logp)
        expected = torch.maximum((agent.critic1(bt.obs, bt.action) - y).abs(), (agent.critic2(bt.obs, bt.action) - y).abs())
    torch.testing.assert_close(agent.td_errors(bt), expected, rtol=0, atol=1e-6)  # sigma near 1 here: quadrature to about 1e-7


def reference_update(agent, bt, weights, eps, eps_next):
    """One SAC update from the module doc's equations with plain modules and torch.optim.Adam."""
    actor, q1, q2 = copy.deepcopy(agent.actor), copy.deepcopy(agent.critic1), copy.deepcopy(agent.critic2)
    q1t, q2t = copy.deepcopy(agent.critic1_target), copy.deepcopy(agent.critic2_target)
    log_alpha = torch.nn.Parameter(agent.modules_to_save["log_alpha"].log_alpha.detach().clone())
    opt = {
        "actor": torch.optim.Adam(actor.parameters(), lr=3e-4),
        "critic": torch.optim.Adam([*q1.parameters(), *q2.parameters()], lr=3e-4),
        "alpha": torch.optim.Adam([log_alpha], lr=3e-4),
    }

    def sample(s, e):
        mu, log_std = actor(s)
        std = log_std.exp()
        u = mu + std * e
        logp = torch.distributions.Normal(mu, std).log_prob(u).sum(-1) - torch.log(1 - torch.tanh(u) ** 2).sum(-1)
        return torch.tanh(u), logp

    a_pi, logp = sample(bt.obs, eps)
    alpha = log_alpha.detach().exp()
    for name, loss in [("alpha", -(log_alpha * (logp + agent.target_entropy).detach()).mean())]:
        opt[name].zero_grad()
        loss.backward()
        opt[name].step()
    with torch.no_grad():
        a2, logp2 = sample(bt.next_obs, eps_next)
        y = bt.reward + GAMMA * (1 - bt.terminated) * (torch.minimum(q1t(bt.next_obs, a2), q2t(bt.next_obs, a2)) - alpha * logp2)
    critic_loss = 0.5 * ((weights * (q1(bt.obs, bt.action) - y) ** 2).mean() + (weights * (q2(bt.obs, bt.action) - y) ** 2).mean())
    opt["critic"].zero_grad()
    critic_loss.backward()
    opt["critic"].step()
    actor_loss = (alpha * logp - torch.minimum(q1(bt.obs, a_pi), q2(bt.obs, a_pi))).mean()
    opt["actor"].zero_grad()
    actor_loss.backward()
    opt["actor"].step()
    with torch.no_grad():
        for t, s in ((q1t, q1), (q2t, q2)):
            for pt, ps in zip(t.parameters(), s.parameters()):
                pt.mul_(1 - 0.005).add_(0.005 * ps)
    return (
        {"actor": actor, "critic1": q1, "critic2": q2, "critic1_target": q1t, "critic2_target": q2t},
        log_alpha,
        {"loss/critic": critic_loss.item(), "loss/actor": actor_loss.item(), "alpha": alpha.item(), "entropy": -logp.mean().item()},
    )


def test_one_update_is_the_papers_equations():
    """Parameters of every network, log alpha and the losses after one update, with PER weights and
    terminated rows, against `reference_update` fed the same noise draws (float64, to 1e-10)."""
    agent = make(seed=3)
    bt, weights = batch(), torch.linspace(0.5, 1.5, B, dtype=torch.float64)
    draws = torch.Generator().manual_seed(3)  # the agent's generator: the policy sample on s, then on s'
    eps, eps_next = torch.randn(B, ACT, generator=draws), torch.randn(B, ACT, generator=draws)
    modules, log_alpha, losses = reference_update(agent, bt, weights, eps.double(), eps_next.double())
    result = agent.update(bt, weights)
    for name, module in modules.items():
        for (key, expected), got in zip(module.state_dict().items(), agent.modules_to_save[name].state_dict().values()):
            torch.testing.assert_close(got, expected, rtol=0, atol=1e-10, msg=f"{name}.{key}")
    torch.testing.assert_close(agent.modules_to_save["log_alpha"].log_alpha, log_alpha.detach(), rtol=0, atol=1e-12)
    for name, value in losses.items():
        assert result.metrics[name].item() == pytest.approx(value, rel=1e-10), name
    assert log_alpha.item() < 0  # a fresh policy's entropy is above -|A|: the temperature fell


@pytest.mark.parametrize("alpha", [0.0, 0.2])
def test_a_fixed_temperature_is_not_learned_and_enters_the_soft_target(alpha):
    """agent.alpha=c: no log alpha, no temperature step; y = r + gamma (1 - d) (min Q'(s', a') - c log pi(a'|s')),
    recovered here from the TD errors max_j |Q_j(s, a) - y| with the same noise draws."""
    agent = make(seed=4, alpha=alpha)
    assert "log_alpha" not in agent.modules_to_save and "alpha" not in agent.optimizers
    bt = batch(1)
    draws = torch.Generator().manual_seed(4)
    torch.randn(B, ACT, generator=draws)  # the sample on s, drawn first
    eps_next = torch.randn(B, ACT, generator=draws).double()
    with torch.no_grad():
        mu, log_std = agent.actor(bt.next_obs)
        a2, logp2 = squashed_sample(mu, log_std, eps_next)
        soft = torch.minimum(agent.critic1_target(bt.next_obs, a2), agent.critic2_target(bt.next_obs, a2)) - alpha * logp2
        y = bt.reward + GAMMA * (1 - bt.terminated) * soft
        expected = torch.maximum((agent.critic1(bt.obs, bt.action) - y).abs(), (agent.critic2(bt.obs, bt.action) - y).abs())
    result = agent.update(bt, None)
    torch.testing.assert_close(result.td_error, expected, rtol=0, atol=1e-12)
    assert result.metrics["alpha"].item() == alpha and "loss/alpha" not in result.metrics


def test_mean_action_exploration_and_spread_in_the_action_box():
    """act is center + scale * tanh(mu); explore samples pi inside the box, and its deviation from the
    median action has the root mean square `exploration_std` reports (1 on-policy: the off-policy measure)."""
    spec = ActionSpec(torch.tensor([-3.0, 0.0]), torch.tensor([3.0, 1.0]))
    agent = make(seed=1, spec=spec, dtype=torch.float32)
    obs = torch.randn(4000, OBS)
    mu, _ = agent.actor(obs)
    torch.testing.assert_close(agent.act(obs), spec.center + spec.scale * torch.tanh(mu.detach()))
    a = agent.explore(obs)
    assert ((a >= spec.low) & (a <= spec.high)).all()
    agent.update(Transitions(obs[:256], a[:256], torch.zeros(256), obs[:256], torch.zeros(256)), None)
    mu, log_std = (x.detach() for x in agent.actor(obs))
    spread = policy_spread(mu, log_std, spec.scale.view(1, -1))
    a_dot = (agent.act(obs) - agent.explore(obs)).unsqueeze(0)
    assert offpolicy_measure(a_dot, spread).item() == pytest.approx(1.0, abs=0.05)
    torch.testing.assert_close(
        agent.exploration_std.float(), policy_spread(*agent.actor(obs[:256]), spec.scale.view(1, -1)).float(), rtol=0.05, atol=0
    )  # the spread on the (pre-update) batch, close to the updated policy's


def storage_of(agent, n=400, seed=0):
    rng = np.random.default_rng(seed)
    s = Storage(1000, OBS, ACT)
    for i in range(n):
        o = rng.normal(size=OBS).astype(np.float32)
        a = np.clip(rng.normal(scale=0.1 + i / n, size=ACT), -1, 1)
        s.add(o, a, 0.0, rng.normal(size=OBS), False)
    return s


def numpy_mean_action(agent, obs):
    """The actor's median action from its weights with numpy: tanh of the first half of the last layer."""
    layers = [m for m in agent.actor.net if isinstance(m, torch.nn.Linear)]
    h = obs.astype(np.float64)
    for i, layer in enumerate(layers):
        h = h @ layer.weight.detach().double().numpy().T + layer.bias.detach().double().numpy()
        if i < len(layers) - 1:
            h = np.maximum(h, 0)
    return np.tanh(h[:, :ACT])


def numpy_kl(a_dot, var):
    mu, cov = a_dot.mean(0), np.cov(a_dot, rowvar=False, ddof=1)
    return 0.5 * (np.trace(cov / var) + (mu**2 / var).sum() - ACT + np.log(var).sum() - np.linalg.slogdet(cov)[1])


@pytest.mark.parametrize("cls,reference", [(KLPER, "isotropic"), (KLPERTrueNoise, "exploration_noise")])
def test_klper_scores_sac_candidates_by_the_mean_action(cls, reference):
    """A_dot = center + scale * tanh(mu(s)) - a (the module doc of replay/klper.py); the reference is
    0.2 I, or diag(exploration_std^2) with SAC's spread: candidate scores and the choice against numpy."""
    agent = make(seed=2, dtype=torch.float32)
    storage = storage_of(agent)
    strategy = cls(OmegaConf.structured(cls.Config(n_candidates=6, sigma=0.2, capacity=1000)), storage, torch.Generator().manual_seed(4), 0)
    ctx = SampleContext(agent.act, agent.exploration_std, torch.full((ACT,), 0.1, dtype=torch.float64), 0, 10)
    draws = torch.Generator().manual_seed(4)
    b = strategy.sample(32, ctx)
    idx = torch.randint(0, len(storage), (6 * 32,), generator=draws).view(6, 32).numpy()
    obs, actions = storage.field("obs").numpy(), storage.field("action").numpy().astype(np.float64)
    var = np.full(ACT, 0.2) if reference == "isotropic" else agent.exploration_std.double().numpy() ** 2
    scores = np.array([numpy_kl(numpy_mean_action(agent, obs[c]) - actions[c], var) for c in idx])
    np.testing.assert_allclose(b.info["klper/candidate_kl"].numpy(), scores, rtol=1e-4)
    assert b.indices.tolist() == idx[np.argmin(scores)].tolist()
