"""KLPER (Algorithm 1): train on the candidate batch whose Batch Generating Policy is closest to the
current policy, and the control variants that make the comparison honest.

Each update draws N candidate batches of b transitions in one index draw, runs the current actor on
all N*b states in one forward pass without gradients, forms A_dot = actor(S) - A (Eq. 10), and scores
every candidate at once with kappa = KL(N(mu, Sigma) || N(0, V)) (Eqs. 11, 12, 14; see `kl.py`).

| name              | reference V (`buffer.reference`)       | trains on (`buffer.select`) |
|-------------------|----------------------------------------|-----------------------------|
| klper             | sigma * I (the paper; isotropic)       | argmin kappa (min)          |
| klper_true_noise  | diag(exploration std^2) (exploration_noise) | argmin kappa (min)     |
| klper_random      | sigma * I                              | a random candidate (random) |
| klper_max         | sigma * I                              | argmax kappa (max)          |
| klper_youngest    | sigma * I (scored, not used)           | the youngest rows, by mean age (youngest) |

The variants are the same class with other defaults, so `buffer=klper buffer.select=random` is
`klper_random` and ablations can sweep `buffer.select` and `buffer.reference` directly.

`klper_random` does the same sampling work as `klper` but trains on uniformly distributed batches;
`klper_max` trains on the most off-policy candidate; `klper_youngest` on the candidate whose rows were
stored most recently on average (the smallest mean age in env steps), the control that separates a
preference for recent data from one for on-policy data. With N=1 every variant trains on exactly the
batches `uniform` draws under the same seed (the same single index draw).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
from omegaconf import II

from klperbench.errors import ConfigError
from klperbench.replay.base import Batch, Histogram, Proposal, SampleContext, Series, Strategy, StrategyConfig, uniform_indices
from klperbench.replay.kl import gaussian_kl_to_diagonal, moments, offpolicy_from_moments
from klperbench.replay.storage import ages_in_ring

SELECTIONS = ("min", "max", "random", "youngest")
REFERENCES = ("isotropic", "exploration_noise")
ACTION_UNITS = ("raw", "normalized")


@dataclass
class KLPERConfig(StrategyConfig):
    name: str = "klper"
    # N and sigma default to the agent's declared `klper_defaults` (the paper's: DDPG 4 and 0.1, TD3 8
    # and 0.2; SAC: TD3's), resolved from ${agent.name} by the config resolver kb_klper_default.
    n_candidates: int = II("kb_klper_default:n_candidates,${agent.name}")
    sigma: float = II("kb_klper_default:sigma,${agent.name}")  # variance of the isotropic reference N(0, sigma I)
    select: str = "min"  # which candidate trains: min (KLPER), max, random, youngest (the smallest mean age)
    reference: str = "isotropic"  # N(0, sigma I), or exploration_noise: N(0, diag(exploration std^2))
    # A_dot in the env's action units (raw, the paper) or divided by the action scale per dimension
    # (normalized), so that sigma means the same on every task (InvertedPendulum's scale is 3).
    action_units: str = "raw"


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


@dataclass
class YoungestConfig(KLPERConfig):
    name: str = "klper_youngest"
    select: str = "youngest"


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
        self.n_candidates = int(cfg.n_candidates)
        self.selection, self.reference = cfg.select, cfg.reference

    @classmethod
    def check_config(cls, cfg) -> None:
        if int(cfg.n_candidates) < 1:
            raise ConfigError(f"buffer.n_candidates must be >= 1, got {cfg.n_candidates}")
        if cfg.select not in SELECTIONS:
            raise ConfigError(f"buffer.select={cfg.select!r}; choose one of {', '.join(SELECTIONS)}")
        if cfg.action_units not in ACTION_UNITS:
            raise ConfigError(f"buffer.action_units={cfg.action_units!r}; choose one of {', '.join(ACTION_UNITS)}")
        if cfg.reference not in REFERENCES:
            raise ConfigError(f"buffer.reference={cfg.reference!r}; choose one of {', '.join(REFERENCES)}")
        if cfg.reference == "isotropic" and not float(cfg.sigma) > 0:
            raise ConfigError(f"buffer.sigma must be > 0 (a variance), got {cfg.sigma}")

    @classmethod
    def diagnostics(cls) -> list:
        return [
            Histogram("klper/candidate_kl", "KL histogram of candidates", "KL quantiles of candidates"),
            Series("klper/selected_kl", "KL of the selected candidate"),
            Series("klper/offpolicy", "Off-policy measure: selected vs median candidate", "ratio", "below 1: less off-policy"),
            Series("klper/age", "Mean age (env steps since stored): selected vs median candidate", "ratio", "below 1: newer data"),
            Series("klper/warmup", "Warm-up (random-action) fraction: selected vs median candidate", "difference", "below 0: fewer"),
        ]

    def units(self, ctx: SampleContext) -> torch.Tensor | None:
        """The per-dimension divisor of A_dot for scoring: the action scale (normalized), or None (raw)."""
        if self.cfg.action_units == "normalized" and ctx.action_scale is not None:
            return ctx.action_scale
        return None

    def reference_variance(self, ctx: SampleContext) -> torch.Tensor:
        """Diagonal of the reference covariance V, shape (l,), in the units A_dot is scored in."""
        if self.reference == "exploration_noise":
            unit = self.units(ctx)
            std = ctx.exploration_std if unit is None else ctx.exploration_std / unit
            return std.double() ** 2
        return torch.full_like(ctx.diagnostic_var, float(self.cfg.sigma))

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        proposal = self.propose(batch_size, ctx)
        with torch.no_grad():
            actions = ctx.policy(proposal.states)
        return self.choose(proposal, actions, ctx)

    def propose(self, batch_size: int, ctx: SampleContext) -> Proposal:
        """N candidate batches of b transitions in one index draw: their states, to score."""
        n, b = self.n_candidates, batch_size
        idx = uniform_indices(self.storage, n * b, self.generator)
        states = self.storage.states(idx)  # under relabel=her, with each candidate row's new goal (replay/rows.py)
        stored_actions = self.storage.field("action").index_select(0, idx)
        return Proposal(states, {"idx": idx, "stored_actions": stored_actions, "n": n, "b": b})

    def choose(self, proposal: Proposal, actions: torch.Tensor, ctx: SampleContext) -> Batch:
        """Score the N candidates with the policy's actions on their states and pick one (Eqs. 10-14)."""
        p = proposal.payload
        n, b, idx, states, stored_actions = p["n"], p["b"], p["idx"], proposal.states, p["stored_actions"]
        a_dot = (actions - stored_actions).view(n, b, -1)  # Eq. 10
        ref_var, unit = self.reference_variance(ctx), self.units(ctx)
        mu, cov = moments(a_dot if unit is None else a_dot / unit)  # Eqs. 11 and 12 for all N candidates
        scores = gaussian_kl_to_diagonal(mu, cov, ref_var)  # Eq. 14, (N,)
        chosen = (
            self.youngest(idx.view(n, b)) if self.selection == "youngest" else int(select_candidate(scores, self.selection, self.generator))
        )
        indices = idx.view(n, b)[chosen]
        data = self.storage.get(indices, obs=states.view(n, b, -1)[chosen], action=stored_actions.view(n, b, -1)[chosen])
        std = ctx.exploration_std  # None: an agent that declares none has no off-policy measure
        if std is not None and unit is not None:
            std = std / unit  # in A_dot's scoring units
        record = CandidateRecord(
            idx.view(n, b), self.storage.ptr - 1, self.storage.capacity, ctx.step - ctx.warmup_steps, chosen, mu, cov, std
        )
        # the chosen rows' policy actions for the loop's KL diagnostic: a copy, since the loop keeps it
        # until a flush, and a view would keep all N candidates' actions alive under it
        policy_actions = actions.view(n, b, -1)[chosen].clone()
        info = {"klper/candidate_kl": scores, "klper/selected_kl": scores[chosen]}
        return Batch(indices=indices, info=info, data=data, policy_actions=policy_actions, deferred=record)

    def youngest(self, rows: torch.Tensor) -> int:
        """The candidate (of rows (N, b)) with the smallest mean age in env steps since its rows were
        stored, as `klper/age` measures it: the first of equals."""
        return int(ages_in_ring(rows, self.storage.ptr - 1, self.storage.capacity).double().mean(-1).argmin())

    @staticmethod
    def batched_info(deferred: list[CandidateRecord]) -> dict[str, torch.Tensor]:
        """What separates candidates besides their KL, for n updates at once: each candidate's mean age
        (env steps since its rows were stored), the fraction of its rows stored during the random
        warm-up (env step < warmup_steps) and its off-policy measure (kl.offpolicy_from_moments), for
        the chosen candidate and the true median over the N: {name/selected, name/median: (n,)}."""
        first = deferred[0]
        rows = torch.stack([d.rows for d in deferred])  # (n, N, b)
        per_update = lambda values: torch.tensor(values, device=rows.device).view(-1, 1, 1)  # noqa: E731
        ages = ages_in_ring(rows, per_update([d.newest for d in deferred]), first.capacity).double()
        warm = ages > per_update([d.since_warmup for d in deferred])  # stored before env step warmup_steps
        per_candidate = {"klper/age": ages.mean(-1), "klper/warmup": warm.double().mean(-1)}
        if first.std is not None:
            mu, cov = torch.stack([d.mu for d in deferred]), torch.stack([d.cov for d in deferred])
            std = torch.stack([d.std for d in deferred]).unsqueeze(1)  # (n, 1, l)
            per_candidate["klper/offpolicy"] = offpolicy_from_moments(mu, torch.diagonal(cov, dim1=-2, dim2=-1), rows.shape[-1], std)
        return chosen_and_median(per_candidate, torch.tensor([d.chosen for d in deferred], device=rows.device))


class CandidateRecord(NamedTuple):
    """One update's inputs of KLPER.batched_info, kept until the flush (a few small tensors, views of
    what the scoring made)."""

    rows: torch.Tensor  # (N, b) the candidates' storage rows
    newest: int  # the storage's newest row at the draw
    capacity: int
    since_warmup: int  # env step - warmup_steps: a row older than this was stored in the warm-up
    chosen: int
    mu: torch.Tensor  # (N, l) A_dot's mean (Eq. 11), in scoring units
    cov: torch.Tensor  # (N, l, l) its covariance (Eq. 12)
    std: torch.Tensor | None  # (l,) the exploration std in scoring units; None: no off-policy measure


def true_median(x: torch.Tensor) -> torch.Tensor:
    """The median over the last axis, the mean of the two middle values for even n (torch.median returns
    the lower one: the 4th of 8 candidates, which would alone put a random pick above it). One sort of
    the N values: torch.quantile did the same in about ten times the time, 3 calls of it a third of
    KLPER's choosing (benchmarks/README.md)."""
    v, n = x.double().sort(dim=-1).values, x.shape[-1]
    return ((v[..., (n - 1) // 2] + v[..., n // 2]) / 2).to(x.dtype)


def chosen_and_median(per_candidate: dict[str, torch.Tensor], chosen: torch.Tensor) -> dict[str, torch.Tensor]:
    """{name/selected, name/median} of per-candidate values (n, N) of n updates: the chosen (n,)
    candidate's and the true median over the N, all from one stacked sort."""
    table = torch.stack(list(per_candidate.values()))  # (values, n, N)
    selected = table.gather(-1, chosen.view(1, -1, 1).expand(table.shape[0], -1, 1)).squeeze(-1)
    median = true_median(table)
    return {f"{k}/{which}": v[i] for i, k in enumerate(per_candidate) for which, v in (("selected", selected), ("median", median))}


class KLPERTrueNoise(KLPER):
    """KLPER with the reference N(0, diag(exploration std^2)) instead of N(0, sigma I).

    That is the distribution A_dot truly has when the stored action came from the current policy, in
    the agent's action units (std 0.1 of the action scale gives variance 0.01 * scale^2).
    `buffer.sigma` is unused."""

    Config = TrueNoiseConfig


class KLPERRandom(KLPER):
    """Control: N candidates scored as KLPER does, then one chosen uniformly at random."""

    Config = RandomConfig


class KLPERMax(KLPER):
    """Control: train on the candidate with the largest KL (the most off-policy batch)."""

    Config = MaxConfig


class KLPERYoungest(KLPER):
    """Control: N candidates scored as KLPER does, then the one whose rows are youngest on average trains
    (an age preference without the KL rule)."""

    Config = YoungestConfig
