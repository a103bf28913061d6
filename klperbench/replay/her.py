"""Hindsight experience replay (Andrychowicz et al., 2017): a sampled transition (s_t, a_t, s_{t+1})
of episode (s_0, ..., s_T) is replayed, with probability `fraction`, with the desired goal replaced
by a goal achieved in its own episode:

    future   g' = achieved_goal(s_{t'}), t' uniform in {t+1, ..., T}   (the paper's default, "future")
    final    g' = achieved_goal(s_T)
    episode  g' = achieved_goal(s_{t'}), t' uniform in {1, ..., T}

Rows store the achieved goal of their next state, so row j of the episode holds achieved_goal(s_{j+1}):
`future` draws row j uniform in {t, ..., T-1}, the current row included, which is s_{t+1}. The paper,
OpenAI baselines' her_sampler (`t_samples + 1 + offset`) and stable-baselines3's HerReplayBuffer
(`randint(current index, episode length)` on next_achieved_goal) all pick from these same T - t goals.
`episode` draws from the rows still stored: s_0's achieved goal is not kept (nor is it in SB3).

fraction: 0.8 is the paper's k = 4 replayed goals per real one, 1 - 1/(1 + k). Each row is relabelled
independently with this probability (as baselines' her_sampler does); stable-baselines3 relabels
exactly int(0.8 b) of each batch. A Bernoulli draw per row composes with any sampling strategy (KLPER
scores each candidate row with its own goal), and its expected fraction is the same.

The episode in progress: its rows are sampled (every strategy samples all stored rows) and relabelled
with goals from the rows stored so far (`final`: the newest). Stable-baselines3 samples only finished
episodes; with 50-step Fetch episodes that is the newest 0-49 rows of the buffer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from klperbench.errors import ConfigError
from klperbench.replay.relabel import RelabelConfig, Relabeller


@dataclass
class HERConfig(RelabelConfig):
    name: str = "her"
    goal_selection: str = "future"  # future, final or episode (module doc)
    fraction: float = 0.8  # of sampled rows relabelled: the paper's k = 4, 1 - 1/(1 + k)


class HindsightRelabeller(Relabeller):
    """HER (Andrychowicz et al., 2017): goals achieved later in the episode (future, final, episode)."""

    Config = HERConfig
    selections: ClassVar[tuple[str, ...]] = ("future", "final", "episode")  # a subclass adds its own: `select_<name>`

    def __init__(self, cfg, storage, generator):
        super().__init__(cfg, storage, generator)

    @classmethod
    def check_config(cls, cfg) -> None:
        if cfg.goal_selection not in cls.selections:
            raise ConfigError(
                f"relabel.goal_selection={cfg.goal_selection!r} is not a goal selection; choose one of {', '.join(cls.selections)}"
            )
        if not 0.0 <= cfg.fraction <= 1.0:
            raise ConfigError(f"relabel.fraction must be in [0, 1] (the share of sampled rows given a new goal), got {cfg.fraction}")

    def relabel(self, indices: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Bernoulli(fraction) per row, then the selection's goal row; both draws are made for every
        row, so the generator advances by the same amount whatever is relabelled."""
        n = len(indices)
        mask = torch.rand(n, generator=self.generator) < self.cfg.fraction
        u = torch.rand(n, generator=self.generator, dtype=torch.float64)
        rows = getattr(self, f"select_{self.cfg.goal_selection}")(indices, u)
        return mask, self.storage.episode_field("next_achieved_goal").index_select(0, rows)

    # -- goal selections: rows whose next_achieved_goal is g', from u ~ U[0, 1) per row -------------
    def select_future(self, indices: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        after = self.storage.rows_to_episode_end(indices)  # rows i..last: last - i + 1 of them
        return (indices + (u * (after + 1)).long().clamp(max=after)) % self.storage.capacity

    def select_final(self, indices: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return (indices + self.storage.rows_to_episode_end(indices)) % self.storage.capacity

    def select_episode(self, indices: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        start = self.storage.episode_start(indices)
        count = (indices - start) % self.storage.capacity + self.storage.rows_to_episode_end(indices) + 1
        return (start + (u * count).long().clamp(max=count - 1)) % self.storage.capacity
