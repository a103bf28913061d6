"""An example third-party replay strategy for klperbench.

`recent` trains on transitions drawn uniformly from the newest `window` rows of the storage (a
sliding window, as in "Combined Experience Replay" / recency-biased replay studies). Install this
package next to klperbench and select it with `klperbench buffer=recent buffer.window=5000`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from klperbench.errors import ConfigError
from klperbench.replay.base import Batch, SampleContext, Series, Strategy, StrategyConfig


@dataclass
class RecentConfig(StrategyConfig):
    name: str = "recent"
    window: int = 10_000  # how many of the newest transitions are eligible


class RecentReplay(Strategy):
    """Uniform replay restricted to the `window` most recent transitions."""

    Config = RecentConfig

    def __init__(self, cfg, storage, generator, seed):
        super().__init__(cfg, storage, generator, seed)
        if cfg.window < 1:
            raise ConfigError(f"buffer.window must be >= 1, got {cfg.window}")

    @classmethod
    def diagnostics(cls) -> list:
        # every 0-d info key under recent/: a view in the recording, a figure in klperbench-report
        return [Series("recent", "Recent: the window sampled from")]

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        storage = self.storage
        n = min(int(self.cfg.window), len(storage))
        # offsets back from the newest row, wrapped around the ring
        offset = torch.randint(1, n + 1, (batch_size,), generator=self.generator, device=storage.device)
        indices = (storage.ptr - offset) % storage.capacity
        return Batch(indices=indices, info={"recent/window": torch.tensor(float(n))})
