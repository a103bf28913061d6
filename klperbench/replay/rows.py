"""The rows a strategy samples, as the update trains on them: n-step returns and relabelled goals
laid over the storage (replay/storage.py) without changing it.

A strategy reads its storage through `get(indices, **gathered)`, `states(indices)` and the ring's
bookkeeping (`ptr`, `capacity`, `ages`, ...). `ReplayRows` answers the same calls, so every strategy
samples n-step, relabelled rows unchanged; a run with n_step = 1 and no relabelling hands the
strategy the storage itself and pays nothing (member.py).

n-step return of row i (buffer.n_step = n), over the rows i, i+1, ... of i's episode:

    k      = min(n, rows from i to its episode's last row or the newest row, inclusive,
                 up to the first that terminates)
    R_i    = sum_{j<k} gamma^j r_{i+j}
    s'_i   = s'_{i+k-1},   terminated_i = terminated_{i+k-1},   y_i = R_i + gamma^k (1 - terminated_i) Q'(s'_i, .)

so the sum stops at an episode's end, bootstraps through a time-limit cut (`truncated`: the last row
is stored non-terminal with its real next state) and never through `terminated` (Gymnasium
semantics); the agents' targets take gamma^k from `Transitions.n_steps` (agents/base.py, td_target).
The sum is taken in float64 and stored as float32, as the rewards are.

Relabelled rows (a Relabeller: replay/relabel.py) carry their new goal g' in their state's goal
slice: `states` writes it there, and `get` reads it back from the `obs` a strategy passes in (KLPER
scores its candidates' relabelled states, then trains on the chosen ones), so a row is trained on the
goal it was scored with. Each of the k rows' reward and termination is recomputed under g' with the
task's compute_reward and compute_terminated (envs/goals.py); rows that keep their stored goal keep
their stored rewards.
"""

from __future__ import annotations

import logging

import numpy as np
import torch

from klperbench.envs.goals import GoalSpec
from klperbench.replay.storage import Storage, Transitions

log = logging.getLogger("klperbench.replay")


class ReplayRows:
    """The storage as the update sees it (module doc). Everything else is the storage's."""

    def __init__(self, storage: Storage, n_step: int = 1, gamma: float = 0.99, relabeller=None, goals: GoalSpec | None = None):
        if n_step < 1:
            raise ValueError(f"n_step must be >= 1, got {n_step}")
        if relabeller is not None and goals is None:
            raise ValueError("relabelling needs the task's GoalSpec")
        self.storage, self.n_step, self.gamma = storage, int(n_step), float(gamma)
        self.relabeller, self.goals = relabeller, goals
        self._warned = False

    def __getattr__(self, name):  # ptr, capacity, size, device, field, ages, newest_indices, ...
        return getattr(self.storage, name)

    def __len__(self) -> int:
        return len(self.storage)

    def states(self, indices: torch.Tensor) -> torch.Tensor:
        """The states of rows `indices`, the relabelled ones with their new goal (a fresh draw)."""
        obs = self.storage.states(indices)
        if self.relabeller is None:
            return obs
        mask, goals = self.relabeller.relabel(indices.cpu())
        if not bool(mask.any()):
            return obs
        obs = obs.clone()
        rows = mask.nonzero().squeeze(1).to(obs.device)
        obs[rows, self.goals.goal_slice] = goals[mask].to(obs.device, obs.dtype)
        return obs

    def get(self, indices: torch.Tensor, **gathered: torch.Tensor) -> Transitions:
        """The rows at `indices`, n-step and relabelled (module doc); `obs` passed in is used as it is,
        with the goal it holds."""
        given = "obs" in gathered
        if self.relabeller is not None and not given:
            gathered["obs"] = self.states(indices)
        base = self.storage.get(indices, **gathered)
        goal = None
        if self.relabeller is not None:
            sl = self.goals.goal_slice
            stored = self.storage.field("obs").index_select(0, indices)[:, sl]
            new = (base.obs[:, sl] != stored).any(1)
            if bool(new.any()):
                goal = (new.cpu(), base.obs[:, sl].cpu())
            elif given and not self._warned:
                self._warn_stored_goals(len(indices))
        if self.n_step == 1 and goal is None:
            return base
        return self._returns(indices, base, goal)

    def _warn_stored_goals(self, n: int) -> None:
        """Say once that a strategy passed states with their stored goals where relabelling would have
        given most of them new ones (fraction x n >= 20 rows expected, all missing: (1 - f)^n < e^-20):
        it reads states from `field("obs")`, not `states(indices)`, and trains on the stored goals."""
        fraction = float(getattr(self.relabeller.cfg, "fraction", 0.0))
        if fraction * n >= 20:
            self._warned = True
            log.warning(
                "the strategy handed back %d rows whose states all keep their stored goals, under relabelling "
                "(fraction %.2f): it reads states with storage.field('obs'); storage.states(indices) gives them "
                "relabelled (docs/goals.md)",
                n,
                fraction,
            )

    def _returns(self, indices: torch.Tensor, base: Transitions, goal) -> Transitions:
        """R_i, s'_i, terminated_i and k of the module doc, for every row (k = 1 where n = 1)."""
        idx = indices.cpu()
        cap, n = self.storage.capacity, self.n_step
        window = (idx.unsqueeze(1) + torch.arange(n)) % cap  # (b, n) rows i + j
        left = self.storage.rows_to_episode_end(idx)  # rows after i in its episode, so far
        valid = torch.arange(n).unsqueeze(0) <= left.unsqueeze(1)  # (b, n): row i + j is in i's episode
        rewards = self.storage.field("reward").index_select(0, window.reshape(-1).to(self.storage.device)).cpu().view(window.shape)
        terms = self.storage.field("terminated").index_select(0, window.reshape(-1).to(self.storage.device)).cpu().view(window.shape)
        rewards, terms = rewards.double(), terms.clone()
        if goal is not None:
            rewards, terms = self._relabelled(window, valid, rewards, terms, *goal)
        # stop after the first terminating row: valid rows up to and including it
        ended_before = torch.cumsum(terms * valid, 1) - terms * valid > 0
        valid &= ~ended_before
        k = valid.sum(1)  # >= 1: row i itself
        discounts = self.gamma ** torch.arange(n, dtype=torch.float64)
        ret = (rewards * discounts * valid).sum(1).to(base.reward.dtype)
        last = window.gather(1, (k - 1).unsqueeze(1)).squeeze(1)
        device = base.obs.device
        next_obs = base.next_obs if n == 1 else self.storage.field("next_obs").index_select(0, last.to(device))
        if goal is not None:
            new, g = goal
            next_obs = next_obs.clone()
            rows = new.nonzero().squeeze(1).to(device)
            next_obs[rows, self.goals.goal_slice] = g[new].to(device, next_obs.dtype)
        term = terms.gather(1, (k - 1).unsqueeze(1)).squeeze(1)
        n_steps = None if n == 1 else k.to(base.reward.dtype).to(device)
        return Transitions(base.obs, base.action, ret.to(device), next_obs, term.to(device, base.terminated.dtype), n_steps)

    def _relabelled(self, window, valid, rewards, terms, new: torch.Tensor, goal: torch.Tensor):
        """Rewards and terminations of the relabelled rows' windows under their new goals."""
        rows = new.nonzero().squeeze(1)
        w, v = window[rows], valid[rows]  # (m, n)
        achieved = self.storage.episode_field("next_achieved_goal").index_select(0, w[v]).numpy()
        g = goal[rows].unsqueeze(1).expand(-1, w.shape[1], -1)[v].numpy()
        r = torch.zeros(w.shape, dtype=torch.float64)
        t = torch.zeros(w.shape, dtype=terms.dtype)
        r[v] = torch.from_numpy(self.goals.rewards(achieved, g).astype(np.float64))
        t[v] = torch.from_numpy(self.goals.terminations(achieved, g))
        rewards, terms = rewards.clone(), terms.clone()
        rewards[rows], terms[rows] = r, t
        return rewards, terms

    def state_dict(self) -> dict:
        return {} if self.relabeller is None else {"relabeller": self.relabeller.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        if self.relabeller is not None:
            self.relabeller.load_state_dict(state["relabeller"])
