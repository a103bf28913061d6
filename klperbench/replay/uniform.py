"""Uniform replay: each update trains on b transitions drawn uniformly with replacement."""

from __future__ import annotations

from klperbench.replay.base import Batch, SampleContext, Strategy, uniform_indices


class Uniform(Strategy):
    """Vanilla experience replay (the paper's "Vanilla ER")."""

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        return Batch(indices=uniform_indices(self.storage, batch_size, self.generator))
