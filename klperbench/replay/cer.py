"""Combined experience replay (Zhang and Sutton, 2017, "A Deeper Look at Experience Replay", Sec. 5):
every batch holds the newest transition, the other b - 1 drawn uniformly with replacement.

    B = {newest row} + uniform(b - 1)

The newest row is the one the env step before this update stored (`storage.ptr - 1`), so each new
transition is trained on at least once, whatever the replay capacity.
"""

from __future__ import annotations

import torch

from klperbench.replay.base import Batch, SampleContext, Strategy, uniform_indices


class CombinedReplay(Strategy):
    """Combined experience replay: the newest transition in every batch (Zhang and Sutton, 2017)."""

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        rest = uniform_indices(self.storage, batch_size - 1, self.generator)
        return Batch(indices=torch.cat([self.storage.newest_indices(1), rest]))
