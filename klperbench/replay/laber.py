"""Large Batch Experience Replay (Lahire, Geist and Rachelson, 2022, "Large Batch Experience Replay",
Algorithm 1, LaBER-mean): score a uniform batch m times larger than the one trained on with the
critics' TD errors, draw the b trained rows from it in proportion, and weight them back:

    B_large = m b rows drawn uniformly with replacement                       (m = 4)
    p_i = |delta_i| on B_large, under the current critics                     (priorities)
    B = b rows of B_large drawn with P(i) = p_i / sum_j p_j, with replacement
    w_i = mean_j p_j / p_i                                                     (LaBER-mean's weights)

delta is the agent's TD error without a fresh noise draw (agents' `td_errors_stack`: for TD3 the
larger of the twin critics' |delta| with the unsmoothed target action, for SAC the soft target at
the median next action with log pi in expectation over the policy, agents/sac.py), so scoring
leaves every generator as the update finds it. The critics' pass over the m b rows of every member
of an ensemble runs batched (rl.sample). A large batch whose TD errors are all zero is drawn from
uniformly, with weights 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from klperbench.errors import ConfigError
from klperbench.replay.base import Batch, Proposal, SampleContext, Series, Strategy, StrategyConfig, uniform_indices


@dataclass
class LaBERConfig(StrategyConfig):
    name: str = "laber"
    m: int = 4  # the large batch is m times the trained one


def laber_choice(priorities: torch.Tensor, b: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """b positions in the large batch drawn with P(i) = p_i / sum p, and their weights mean(p) / p_i."""
    p = priorities.double()
    if not p.sum() > 0:  # all zero: nothing to prefer
        return torch.randint(0, p.numel(), (b,), generator=generator, device=p.device), torch.ones(b, device=p.device)
    chosen = torch.multinomial(p / p.sum(), b, replacement=True, generator=generator)
    return chosen, (p.mean() / p[chosen]).float()


class LargeBatchReplay(Strategy):
    """LaBER: a uniform batch m times larger, TD-error priorities on it, b drawn in proportion with LaBER-mean's weights."""

    Config = LaBERConfig
    needs_td_errors = True  # the agent's `td_errors` (the preflight refuses an agent without)

    @classmethod
    def diagnostics(cls) -> list:
        return [Series("laber", "LaBER: priorities and weights")]

    @classmethod
    def check_config(cls, cfg) -> None:
        if cfg.m < 1:
            raise ConfigError(f"buffer.m must be >= 1 (the large batch is m times the trained one), got {cfg.m}")

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        proposal = self.propose(batch_size, ctx)
        return self.choose(proposal, ctx.td_errors(proposal.transitions), ctx)

    def propose(self, batch_size: int, ctx: SampleContext) -> Proposal:
        idx = uniform_indices(self.storage, self.cfg.m * batch_size, self.generator)
        return Proposal(transitions=self.storage.get(idx), payload={"idx": idx, "b": batch_size})

    def choose(self, proposal: Proposal, td_errors: torch.Tensor, ctx: SampleContext) -> Batch:
        idx, b, rows = proposal.payload["idx"], proposal.payload["b"], proposal.transitions
        chosen, weights = laber_choice(td_errors.detach().abs(), b, self.generator)
        data = rows.select(chosen)  # gathered once (and relabelled once, under relabel=her)
        return Batch(
            indices=idx.index_select(0, chosen),
            weights=weights,
            data=data,
            info={
                "laber/priority_mean": td_errors.detach().abs().mean().double(),
                "laber/weight_min": weights.min().double(),
                "laber/weight_max": weights.max().double(),
            },
        )
