"""Loss-adjusted prioritized replay and its uniform twin (Fujimoto, Meger and Precup, 2020, "An
Equivalence between Loss Functions and Non-Uniform Sampling in Experience Replay").

LAP (Eqs. 16-17): sample in proportion to max(|delta|, 1)^alpha, train on the Huber loss, no
importance weights,
    P(i) = max(|delta_i|, 1)^alpha / sum_j max(|delta_j|, 1)^alpha,      alpha = 0.4
    L_Huber(delta) = delta^2 / 2  if |delta| <= 1,  |delta|  otherwise  (kappa = 1, as the paper writes it:
                     Huber's gradient; the value lacks Huber's -1/2 above 1, which no gradient sees)
PAL (Eq. 18): sample uniformly and train on the loss whose expected gradient equals LAP's (Theorem 3),
    L_PAL(delta) = (1 / lambda) * ( delta^2 / 2  if |delta| <= 1,  |delta|^(1+alpha) / (1+alpha)  otherwise )
    lambda = mean_j max(|delta_j|, 1)^alpha        over the batch (the reference code's estimate), no gradient
For TD3 and SAC delta_i of the priority and of lambda is the larger of the two critics' |delta| (the
agent's td_error), and each critic's loss is the loss of its own delta, summed over the critics.
New transitions enter LAP at the running maximum priority, as in PER.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from klperbench.errors import ConfigError
from klperbench.replay.base import Batch, SampleContext, Series, Strategy, StrategyConfig, uniform_indices
from klperbench.replay.sumtree import SumTree

MIN_PRIORITY = 1.0  # the paper's clip of |delta| from below, and the Huber threshold kappa


@dataclass
class LAPConfig(StrategyConfig):
    name: str = "lap"
    alpha: float = 0.4


@dataclass
class PALConfig(StrategyConfig):
    name: str = "pal"
    alpha: float = 0.4


def huber(td: torch.Tensor) -> torch.Tensor:
    """L_Huber with kappa = 1, as the LAP paper writes it (see the module doc)."""
    a = td.abs()
    return torch.where(a <= MIN_PRIORITY, 0.5 * td.pow(2), MIN_PRIORITY * a)


def pal_loss(td: torch.Tensor, alpha: float) -> torch.Tensor:
    """L_PAL times lambda: delta^2 / 2 below 1, |delta|^(1+alpha) / (1+alpha) above (Eq. 18)."""
    a = td.abs()
    return torch.where(a <= MIN_PRIORITY, 0.5 * td.pow(2), a.pow(1.0 + alpha) / (1.0 + alpha))


def lap_priority(td_error: torch.Tensor, alpha: float) -> torch.Tensor:
    """max(|delta|, 1)^alpha (Eq. 16's numerator)."""
    return td_error.abs().clamp_min(MIN_PRIORITY).pow(alpha)


def check_alpha(cfg) -> None:
    if not cfg.alpha >= 0:
        raise ConfigError(f"buffer.alpha must be >= 0, got {cfg.alpha}")


class LossAdjustedPER(Strategy):
    """LAP: priorities max(|delta|, 1)^alpha, the Huber critic loss, no importance weights (Fujimoto et al., 2020)."""

    Config = LAPConfig

    def __init__(self, cfg, storage, generator, seed):
        super().__init__(cfg, storage, generator, seed)
        self.tree = SumTree(storage.capacity)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0x1A9]))
        self.max_priority = 1.0  # running maximum of max(|delta|, 1)^alpha

    @classmethod
    def check_config(cls, cfg) -> None:
        check_alpha(cfg)

    @classmethod
    def diagnostics(cls) -> list:
        return [Series("lap", "LAP: priorities")]

    def on_add(self, index: int) -> None:
        self.tree.set_one(index, self.max_priority)

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        idx = self.tree.sample(batch_size, self.rng, len(self.storage))
        return Batch(
            indices=torch.from_numpy(idx).to(self.storage.device),
            info={"lap/priority_max": torch.tensor(self.max_priority), "lap/priority_total": torch.tensor(self.tree.total)},
        )

    def update(self, indices: torch.Tensor, td_error: torch.Tensor) -> None:
        p = lap_priority(td_error.detach().double(), self.cfg.alpha).cpu().numpy()
        self.max_priority = max(self.max_priority, float(p.max()))
        self.tree.set_many(indices.cpu().numpy(), p)

    def critic_loss(self, td: torch.Tensor) -> torch.Tensor:
        return huber(td).sum(0)

    def state_dict(self) -> dict:
        return {
            **super().state_dict(),
            "tree": torch.from_numpy(self.tree.tree.copy()),
            "max_priority": self.max_priority,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.tree.tree[:] = state["tree"].numpy()
        self.max_priority = float(state["max_priority"])
        self.rng.bit_generator.state = state["rng"]


class PrioritizedApproximationLoss(Strategy):
    """PAL: uniform replay with the loss whose expected gradient is LAP's (Fujimoto et al., 2020)."""

    Config = PALConfig

    @classmethod
    def check_config(cls, cfg) -> None:
        check_alpha(cfg)

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        return Batch(indices=uniform_indices(self.storage, batch_size, self.generator))

    def critic_loss(self, td: torch.Tensor) -> torch.Tensor:
        lam = lap_priority(td.detach().abs().amax(0), self.cfg.alpha).mean()  # lambda over the batch, no gradient
        return pal_loss(td, self.cfg.alpha).sum(0) / lam
