"""Emphasizing Recent Experience (Wang and Ross, 2019, "Boosting Soft Actor-Critic: Emphasizing Recent
Experience without Forgetting the Past", Eq. 1): update k of a phase of K updates draws uniformly from
the newest c_k stored transitions,

    c_k = max(N eta^(k 1000 / K), c_min),   k = 1, ..., K         (N: the transitions stored)
    eta_t = eta_0 + (eta_T - eta_0) t / T                         (annealed over the run, Sec. 3)

with the paper's eta_0 = 0.996, eta_T = 1 and c_min = 5,000. The paper runs its K updates after each
episode of K steps; here there is one update per env step, so a phase is a fixed cycle of
`buffer.cycle` updates (K = 1000, the MuJoCo episode length): update u has k = (u mod K) + 1. Each
cycle then sweeps the window from the whole storage down to N eta^1000 (0.018 N at eta = 0.996), as the
paper's phase after a 1000-step episode does, whether or not episodes terminate early.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from klperbench.errors import ConfigError
from klperbench.replay.base import Batch, SampleContext, Series, Strategy, StrategyConfig


@dataclass
class EREConfig(StrategyConfig):
    name: str = "ere"
    eta0: float = 0.996  # eta at the run's start
    eta_final: float = 1.0  # eta at its end (eta_T), annealed linearly; = eta0 to hold eta fixed
    c_min: int = 5_000  # the smallest window
    cycle: int = 1_000  # K: updates per phase (the paper's episode of K steps)


def window(n: int, k: int, cycle: int, eta: float, c_min: int) -> int:
    """c_k = max(N eta^(k 1000 / K), c_min), at most N (ERE, Eq. 1)."""
    return min(n, max(int(n * eta ** (k * 1000.0 / cycle)), c_min))


def annealed_eta(eta0: float, eta_final: float, step: int, total_steps: int) -> float:
    """eta_t = eta_0 + (eta_T - eta_0) t / T."""
    return eta0 + (eta_final - eta0) * min(1.0, step / max(1, total_steps))


class EmphasizingRecentExperience(Strategy):
    """ERE: uniform over the newest c_k transitions, the window shrinking within each phase (Wang and Ross, 2019)."""

    Config = EREConfig

    def __init__(self, cfg, storage, generator, seed):
        super().__init__(cfg, storage, generator, seed)
        self.updates = 0  # samples drawn so far: update u is k = (u mod K) + 1 of its phase

    @classmethod
    def diagnostics(cls) -> list:
        return [Series("ere", "ERE: window and eta")]

    @classmethod
    def check_config(cls, cfg) -> None:
        for key in ("eta0", "eta_final"):
            if not 0 < getattr(cfg, key) <= 1:
                raise ConfigError(f"buffer.{key} must be in (0, 1], got {getattr(cfg, key)}")
        if cfg.c_min < 1:
            raise ConfigError(f"buffer.c_min must be >= 1, got {cfg.c_min}")
        if cfg.cycle < 1:
            raise ConfigError(f"buffer.cycle must be >= 1 (updates per phase), got {cfg.cycle}")

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        k = self.updates % self.cfg.cycle + 1
        self.updates += 1
        eta = annealed_eta(self.cfg.eta0, self.cfg.eta_final, ctx.step, ctx.total_steps)
        c = window(len(self.storage), k, self.cfg.cycle, eta, self.cfg.c_min)
        offsets = torch.randint(0, c, (batch_size,), generator=self.generator, device=self.storage.device)
        newest = (self.storage.ptr - 1 - offsets) % self.storage.capacity  # offset 0: the newest row
        return Batch(indices=newest, info={"ere/window": torch.tensor(float(c)), "ere/eta": torch.tensor(eta)})

    def state_dict(self) -> dict:
        return {**super().state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.updates = int(state["updates"])
