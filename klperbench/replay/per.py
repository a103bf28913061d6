"""Proportional prioritized experience replay (Schaul et al., 2016), with a vectorised sum tree.

P(i) = p_i^alpha / sum_k p_k^alpha                         (PER, Eq. 1; KLPER paper, Eq. 7)
w_i  = (n * P(i))^-beta / max_j w_j                          (importance weights, max over the batch)
beta = beta0 + (1 - beta0) * min(1, step / total_steps)      (linear annealing to 1 over the run)
p_i  = |delta_i| + eps after each update; new transitions enter at the running maximum of p.

For TD3 the priority uses max(|delta_1|, |delta_2|) over the twin critics (the agent reports it as
its td_error), as in the LAP/PAL reference code: a transition either critic fits badly stays likely
to be replayed, and the larger error is the one the clipped-double-Q target leaves uncorrected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from klperbench.errors import ConfigError
from klperbench.replay.base import Batch, SampleContext, Series, Strategy, StrategyConfig
from klperbench.replay.sumtree import SumTree


@dataclass
class PERConfig(StrategyConfig):
    name: str = "per"
    alpha: float = 0.6
    beta0: float = 0.4
    eps: float = 1e-6


def beta_schedule(beta0: float, step: int, total_steps: int) -> float:
    """beta annealed linearly from beta0 at step 0 to 1 at total_steps, then held at 1."""
    return beta0 + (1.0 - beta0) * min(1.0, step / max(1, total_steps))


def importance_weights(probabilities: np.ndarray, n: int, beta: float) -> np.ndarray:
    """w_i = (n P(i))^-beta, normalised by the batch maximum so that max w = 1."""
    w = (n * probabilities) ** (-beta)
    return w / w.max()


class PrioritizedReplay(Strategy):
    """Proportional prioritized replay (Schaul et al., 2016): sum tree, alpha, annealed beta."""

    Config = PERConfig

    def __init__(self, cfg, storage, generator, seed):
        super().__init__(cfg, storage, generator, seed)
        self.tree = SumTree(storage.capacity)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0x9E5]))
        self.max_priority = 1.0  # running maximum of p = |delta| + eps, before the alpha power
        self.beta = cfg.beta0

    @classmethod
    def check_config(cls, cfg) -> None:
        if not cfg.alpha >= 0:
            raise ConfigError(f"buffer.alpha must be >= 0, got {cfg.alpha}")
        if not 0 <= cfg.beta0 <= 1:
            raise ConfigError(f"buffer.beta0 must be in [0, 1], got {cfg.beta0}")
        if not cfg.eps > 0:
            raise ConfigError(f"buffer.eps must be > 0, got {cfg.eps}")

    @classmethod
    def diagnostics(cls) -> list:
        return [Series("per", "PER: beta and priorities")]

    def on_add(self, index: int) -> None:
        self.tree.set_one(index, self.max_priority**self.cfg.alpha)

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        n = len(self.storage)
        idx = self.tree.sample(batch_size, self.rng, n)
        probabilities = self.tree.leaves(idx) / self.tree.total
        self.beta = beta_schedule(self.cfg.beta0, ctx.step, ctx.total_steps)
        weights = importance_weights(probabilities, n, self.beta)
        device = self.storage.device
        return Batch(
            indices=torch.from_numpy(idx).to(device),
            weights=torch.from_numpy(weights.astype(np.float32)).to(device),
            info={
                "per/beta": torch.tensor(self.beta),
                "per/priority_max": torch.tensor(self.max_priority),
                "per/priority_total": torch.tensor(self.tree.total),
                "per/weight_min": torch.tensor(float(weights.min())),
            },
        )

    def update(self, indices: torch.Tensor, td_error: torch.Tensor) -> None:
        p = td_error.detach().abs().double().cpu().numpy() + self.cfg.eps
        self.max_priority = max(self.max_priority, float(p.max()))
        self.tree.set_many(indices.cpu().numpy(), p**self.cfg.alpha)

    def state_dict(self) -> dict:
        return {
            **super().state_dict(),
            "tree": torch.from_numpy(self.tree.tree.copy()),
            "max_priority": self.max_priority,
            "beta": self.beta,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.tree.tree[:] = state["tree"].numpy()
        self.max_priority = float(state["max_priority"])
        self.beta = float(state["beta"])
        self.rng.bit_generator.state = state["rng"]
