"""The Relabeller interface: which sampled rows train on another goal than the one they were stored
with, and which goal. It sits between the storage and the sampling strategy (replay/rows.py), so
every strategy, uniform to KLPER, samples relabelled rows without knowing it:

    strategy draws rows i                      (uniform, PER's sum tree, KLPER's N candidates, ...)
    mask, goals = relabeller.relabel(i)        which rows get a new goal g', and g'
    s[goal], s'[goal] <- g'                    the desired goal's slice of the flat observation
    r  <- compute_reward(achieved_goal(s'), g')          (envs/goals.py)
    terminated <- compute_terminated(achieved_goal(s'), g')

Relabellers are entry points of the group `klperbench.relabellers`, selected by `relabel=<name>`
(`none` by default, `her` for hindsight experience replay: replay/her.py); a plugin subclasses
Relabeller (or HindsightRelabeller, to add a goal selection) and declares a dataclass `Config`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from klperbench.replay.storage import Storage


@dataclass
class RelabelConfig:
    """Fields every relabeller config has."""

    name: str = "none"


class Relabeller:
    """Base class. `relabel` returns, for 1-D long row indices (on the host), a bool mask of the rows
    given a new goal and the goals (n, goal_dim) float32 (rows outside the mask: ignored)."""

    Config: ClassVar[type] = RelabelConfig
    relabels: ClassVar[bool] = True  # False: the `none` relabeller, which leaves the storage as it is

    def __init__(self, cfg: Any, storage: Storage, generator: torch.Generator):
        self.cfg, self.storage, self.generator = cfg, storage, generator

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """Raise klperbench.errors.ConfigError for impossible values (called before anything is written)."""

    def relabel(self, indices: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])


class NoRelabelling(Relabeller):
    """No relabelling: every row trains on the goal it was stored with (the default)."""

    relabels = False


REQUIRED_METHODS = ("relabel", "state_dict", "load_state_dict")
