"""KLPER (Algorithm 1): train on the candidate batch whose Batch Generating Policy is closest to the
current policy, and the control variants that make the comparison honest.

Each update draws N candidate batches of b transitions in one index draw, runs the current actor on
all N*b states in one forward pass without gradients, forms A_dot = actor(S) - A (Eq. 11), and scores
every candidate at once with kappa = KL(N(mu, Sigma) || N(0, V)) (Eqs. 12, 13, 15; see `kl.py`).

| name              | reference V (`buffer.reference`)       | trains on (`buffer.select`) |
|-------------------|----------------------------------------|-----------------------------|
| klper             | sigma * I (the paper; isotropic)       | argmin kappa (min)          |
| klper_true_noise  | diag(exploration std^2) (exploration_noise) | argmin kappa (min)     |
| klper_random      | sigma * I                              | a random candidate (random) |
| klper_max         | sigma * I                              | argmax kappa (max)          |

The variants are the same class with other defaults, so `buffer=klper buffer.select=random` is
`klper_random` and ablations can sweep `buffer.select` and `buffer.reference` directly.

`klper_random` does the same sampling work as `klper` but trains on uniformly distributed batches;
`klper_max` trains on the most off-policy candidate. With N=1 every variant trains on exactly the
batches `uniform` draws under the same seed (the same single index draw).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from omegaconf import II

from klperbench.errors import ConfigError
from klperbench.logging.rerun_sink import series_view
from klperbench.replay.base import Batch, SampleContext, Strategy, StrategyConfig, uniform_indices
from klperbench.replay.kl import kl_score


SELECTIONS = ("min", "max", "random")
REFERENCES = ("isotropic", "exploration_noise")

# The paper's N and sigma per agent (Implementation Details): DDPG 4 and 0.1, TD3 8 and 0.2. Any other
# agent gets TD3's. Resolved from ${agent.name} by the config resolver kb_klper_default, so agents
# carry no KLPER fields.
PAPER_DEFAULTS = {"ddpg": {"n_candidates": 4, "sigma": 0.1}, "td3": {"n_candidates": 8, "sigma": 0.2}}


def paper_default(key: str, agent_name: str):
    """Resolver kb_klper_default: the paper's value of `key` (n_candidates, sigma) for that agent."""
    return PAPER_DEFAULTS.get(str(agent_name), PAPER_DEFAULTS["td3"])[key]


@dataclass
class KLPERConfig(StrategyConfig):
    name: str = "klper"
    # N and sigma default to the paper's for the agent (DDPG: 4 and 0.1, TD3: 8 and 0.2).
    n_candidates: int = II("kb_klper_default:n_candidates,${agent.name}")
    sigma: float = II("kb_klper_default:sigma,${agent.name}")  # variance of the isotropic reference N(0, sigma I)
    select: str = "min"  # which candidate trains: min (KLPER), max, random
    reference: str = "isotropic"  # N(0, sigma I), or exploration_noise: N(0, diag(exploration std^2))


@dataclass
class TrueNoiseConfig(KLPERConfig):
    name: str = "klper_true_noise"
    reference: str = "exploration_noise"


@dataclass
class RandomConfig(KLPERConfig):
    name: str = "klper_random"
    select: str = "random"


@dataclass
class MaxConfig(KLPERConfig):
    name: str = "klper_max"
    select: str = "max"


def select_candidate(scores: torch.Tensor, rule: str, generator: torch.Generator) -> torch.Tensor:
    """Index of the trained candidate among N scores: 'min' (KLPER), 'max', or 'random'."""
    if rule == "min":
        return torch.argmin(scores)
    if rule == "max":
        return torch.argmax(scores)
    if scores.shape[0] == 1:
        return torch.zeros((), dtype=torch.long, device=scores.device)  # N=1: no draw, as uniform
    if rule == "random":
        return torch.randint(0, scores.shape[0], (), generator=generator, device=scores.device)
    raise ValueError(f"unknown selection rule {rule!r}")


class KLPER(Strategy):
    """Batch prioritized replay via KL divergence (the paper's KLPER)."""

    Config = KLPERConfig

    def __init__(self, cfg, storage, generator, seed):
        super().__init__(cfg, storage, generator, seed)
        self.check_config(cfg)
        self.n_candidates = int(cfg.n_candidates)
        self.selection, self.reference = cfg.select, cfg.reference

    @classmethod
    def check_config(cls, cfg) -> None:
        if int(cfg.n_candidates) < 1:
            raise ConfigError(f"buffer.n_candidates must be >= 1, got {cfg.n_candidates}")
        if cfg.select not in SELECTIONS:
            raise ConfigError(f"buffer.select={cfg.select!r}; choose one of {', '.join(SELECTIONS)}")
        if cfg.reference not in REFERENCES:
            raise ConfigError(f"buffer.reference={cfg.reference!r}; choose one of {', '.join(REFERENCES)}")
        if cfg.reference == "isotropic" and not float(cfg.sigma) > 0:
            raise ConfigError(f"buffer.sigma must be > 0 (a variance), got {cfg.sigma}")

    @classmethod
    def views(cls) -> list:
        import rerun.blueprint as rrb

        return [
            rrb.BarChartView(origin="/klper/candidate_kl_hist", name="KL histogram of candidates"),
            series_view("/klper/candidate_kl_quantiles", "KL quantiles of candidates"),
            series_view("/klper/selected_kl", "KL of the selected candidate"),
        ]

    def reference_variance(self, ctx: SampleContext) -> torch.Tensor:
        """Diagonal of the reference covariance V, shape (l,)."""
        if self.reference == "exploration_noise":
            return ctx.exploration_std.double() ** 2
        return torch.full_like(ctx.diagnostic_var, float(self.cfg.sigma))

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        n, b = self.n_candidates, batch_size
        idx = uniform_indices(self.storage, n * b, self.generator)
        states = self.storage.field("obs").index_select(0, idx)
        stored_actions = self.storage.field("action").index_select(0, idx)
        with torch.no_grad():
            a_dot = (ctx.policy(states) - stored_actions).view(n, b, -1)  # Eq. 11
        ref_var = self.reference_variance(ctx)
        scores = kl_score(a_dot, ref_var)  # Eq. 15 for all N candidates, (N,)
        chosen = select_candidate(scores, self.selection, self.generator)
        indices = idx.view(n, b)[chosen]
        if torch.equal(ref_var, ctx.diagnostic_var):
            trained_kl = scores[chosen]
        else:
            trained_kl = kl_score(a_dot[chosen].unsqueeze(0), ctx.diagnostic_var)[0]
        data = self.storage.get(indices, obs=states.view(n, b, -1)[chosen], action=stored_actions.view(n, b, -1)[chosen])
        return Batch(
            indices=indices,
            info={"klper/candidate_kl": scores, "klper/selected_kl": scores[chosen]},
            kl=trained_kl,
            data=data,
        )


class KLPERTrueNoise(KLPER):
    """KL to the distribution A_dot truly has when the stored action came from the current policy:
    N(0, diag(exploration_std^2)) in the agent's action units (std 0.1 of the action scale gives
    variance 0.01 * scale^2). `buffer.sigma` is unused."""

    Config = TrueNoiseConfig


class KLPERRandom(KLPER):
    """Control: N candidates scored as KLPER does, then one chosen uniformly at random."""

    Config = RandomConfig


class KLPERMax(KLPER):
    """Control: train on the candidate with the largest KL (the most off-policy batch)."""

    Config = MaxConfig
