"""Preallocated FIFO storage of transitions (s, a, r, s', terminated), and of the episodes they form.

Beside the five fields every update reads, each row records where it stands in its episode: the
episode's number (`episode`), the row's step in it (`step`, 0 for the reset's first transition) and,
once the episode has ended (terminated or truncated), the row of its last transition (`episode_end`;
-1 while the episode is in progress). Rows of one episode are contiguous in the ring (one env per
storage), so the rows after row i in its episode are i + 1, ..., episode_end[i] (mod capacity), and
they are newer than i, never overwritten before it. n-step returns and hindsight relabelling
(replay/rows.py) read these; the update's five fields are untouched by them.

A goal task (gymnasium-robotics) also keeps, per row, the goal its next state achieved
(`next_achieved_goal`, the gripper's or object's position for Fetch): the desired goal is a slice
of the flat observation the agent sees (envs/robotics.py, GoalSpec), so relabelling rewrites that
slice and recomputes the reward from the achieved goal. Tasks without goals store no goal field.

The tensors are allocated once at full capacity. On the CPU the environment's numpy arrays are
written straight into a numpy view of the storage tensors (one memcpy per field, no tensor created per
step). On an accelerator the rows are written to a host mirror and copied to the device in one block
per `flush()`, which the training loop calls once before each sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class Transitions:
    """A batch of stored transitions, each field with a leading batch axis."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    # The number of rewards summed in `reward` (an n-step return, replay/rows.py): the target bootstraps
    # with gamma ** n_steps (agents/base.py, td_target). None: one reward, gamma.
    n_steps: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.obs.shape[0]

    def select(self, rows: torch.Tensor) -> Transitions:
        """The transitions at positions `rows` of this batch (a 1-D long tensor)."""
        return Transitions(*(None if v is None else v.index_select(0, rows) for v in (getattr(self, f) for f in _ALL)))


_FIELDS = ("obs", "action", "reward", "next_obs", "terminated")
_ALL = (*_FIELDS, "n_steps")
EPISODE_FIELDS = ("episode", "step", "episode_end")  # int32 (12 bytes a row), on the host (see the module doc)


def stack_transitions(batches: list[Transitions]) -> Transitions:
    """K batches of the same size as one with a leading member axis: fields (K, b, ...) (views for K = 1).
    n_steps is stacked where any member has it (ones for a member without)."""
    if len(batches) == 1:
        return Transitions(*(None if v is None else v.unsqueeze(0) for v in (getattr(batches[0], f) for f in _ALL)))
    out = [torch.stack([getattr(b, f) for b in batches]) for f in _FIELDS]
    if any(b.n_steps is not None for b in batches):
        out.append(torch.stack([b.n_steps if b.n_steps is not None else torch.ones_like(b.reward) for b in batches]))
    return Transitions(*out)


def ages_in_ring(indices: torch.Tensor, newest: int | torch.Tensor, capacity: int) -> torch.Tensor:
    """(newest - i) mod capacity for rows i of a ring whose newest row is `newest` (an int, or a tensor
    broadcasting against `indices`), with the one wrap added back: int64 `%` took 110 us on 2,048
    indices, a tenth of KLPER's choosing."""
    ages = newest - indices
    return torch.where(ages < 0, ages + capacity, ages)


class Storage:
    """Ring buffer of `capacity` transitions; the oldest is overwritten once full."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, device: torch.device | str = "cpu", goal_dim: int = 0):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.action_dim = int(action_dim)
        self.device = torch.device(device)
        shapes = {
            "obs": (capacity, obs_dim),
            "action": (capacity, action_dim),
            "reward": (capacity,),
            "next_obs": (capacity, obs_dim),
            "terminated": (capacity,),
        }
        on_cpu = self.device.type == "cpu"
        # Host tensors (pinned when a device copy exists) whose numpy views take each step's arrays.
        self._host = {
            k: torch.zeros(s, dtype=torch.float32, pin_memory=not on_cpu and torch.cuda.is_available()) for k, s in shapes.items()
        }
        self._host_np = {k: t.numpy() for k, t in self._host.items()}
        self._data = self._host if on_cpu else {k: t.to(self.device) for k, t in self._host.items()}
        # Episode bookkeeping and the achieved goals: host only, read by replay/rows.py.
        self.goal_dim = int(goal_dim)
        if capacity >= 2**31:
            raise ValueError(f"capacity must be < 2**31 (rows are numbered in int32), got {capacity}")
        self._episodes = {k: torch.full((capacity,), -1, dtype=torch.int32) for k in EPISODE_FIELDS}
        if self.goal_dim:
            self._episodes["next_achieved_goal"] = torch.zeros((capacity, self.goal_dim), dtype=torch.float32)
        self._episodes_np = {k: t.numpy() for k, t in self._episodes.items()}
        self.episode_count = 0  # the number of the episode in progress
        self.episode_step = 0  # its next row's step
        self.ptr = 0  # next row to write
        self.size = 0  # rows holding data
        self._dirty_from = 0  # first row not yet copied to the device (accelerator only)
        self._dirty_count = 0

    # -- writing ------------------------------------------------------------------------------
    def add(self, obs, action, reward: float, next_obs, terminated: bool, truncated: bool = False, next_achieved_goal=None) -> int:
        """Store one transition; returns its row index. `terminated or truncated` ends its episode
        (Gymnasium's two flags); only `terminated` is stored for the target, which bootstraps through
        a truncation. `next_achieved_goal`: the goal s' achieved, for a goal task's storage."""
        i = self.ptr
        h = self._host_np
        h["obs"][i] = obs
        h["action"][i] = action
        h["reward"][i] = reward
        h["next_obs"][i] = next_obs
        h["terminated"][i] = float(terminated)
        self._record_episode(i, terminated or truncated, next_achieved_goal)
        if self._data is not self._host:
            if self._dirty_count == 0:
                self._dirty_from = i
            self._dirty_count = min(self._dirty_count + 1, self.capacity)
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return i

    def _record_episode(self, i: int, ended: bool, next_achieved_goal) -> None:
        """Row i's episode, step and (once its episode ends) the episode's last row, for all its rows."""
        e = self._episodes_np
        e["episode"][i], e["step"][i], e["episode_end"][i] = self.episode_count, self.episode_step, -1
        if self.goal_dim:
            if next_achieved_goal is None:
                raise ValueError("a goal task's storage needs each transition's next_achieved_goal")
            e["next_achieved_goal"][i] = next_achieved_goal
        if not ended:
            self.episode_step += 1
            return
        n = min(self.episode_step + 1, self.capacity)  # the episode's rows still stored
        e["episode_end"][(np.arange(i - n + 1, i + 1)) % self.capacity] = i
        self.episode_count += 1
        self.episode_step = 0

    def flush(self) -> None:
        """Copy rows written since the last flush to the device (no-op on the CPU)."""
        if self._data is self._host or self._dirty_count == 0:
            return
        start, n = self._dirty_from, self._dirty_count
        first = min(n, self.capacity - start)
        for k in _FIELDS:
            self._data[k][start : start + first].copy_(self._host[k][start : start + first], non_blocking=True)
            if n > first:
                self._data[k][: n - first].copy_(self._host[k][: n - first], non_blocking=True)
        self._dirty_count = 0

    # -- reading ------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.size

    def field(self, name: str) -> torch.Tensor:
        """The whole preallocated tensor of one field (rows >= len(self) hold zeros or stale data)."""
        return self._data[name]

    def episode_field(self, name: str) -> torch.Tensor:
        """The whole host tensor of `episode`, `step`, `episode_end` or `next_achieved_goal` (module doc)."""
        return self._episodes[name]

    def rows_to_episode_end(self, indices: torch.Tensor) -> torch.Tensor:
        """How many rows follow each of `indices` (host) in its episode: to its last row once the
        episode has ended, to the newest row while it is in progress (episode_end = -1)."""
        end = self._episodes["episode_end"].index_select(0, indices)
        end = torch.where(end < 0, torch.full_like(end, (self.ptr - 1) % self.capacity), end)
        return (end - indices) % self.capacity

    def episode_start(self, indices: torch.Tensor) -> torch.Tensor:
        """The first row of each row's episode still stored: row i - step_i, or, where the ring has
        overwritten it (it holds a later episode), the oldest row."""
        start = (indices - self._episodes["step"].index_select(0, indices)) % self.capacity
        episodes = self._episodes["episode"]
        kept = episodes.index_select(0, start) == episodes.index_select(0, indices)
        return torch.where(kept, start, torch.full_like(start, self.ptr % self.capacity))

    def states(self, indices: torch.Tensor) -> torch.Tensor:
        """The states s of rows `indices`, as the policy scores them (KLPER's candidates; a relabelling
        view, replay/rows.py, gives them with their new goals)."""
        return self._data["obs"].index_select(0, indices)

    def get(self, indices: torch.Tensor, **gathered: torch.Tensor) -> Transitions:
        """Gather the transitions at `indices` (a 1-D long tensor on the storage's device).

        Fields the caller already gathered for these rows (e.g. `obs=`, `action=`, as KLPER does for
        its candidates) are passed in and used as they are, so no row is gathered twice.
        """
        d = self._data
        return Transitions(*(gathered[k] if k in gathered else d[k].index_select(0, indices) for k in _FIELDS))

    def ages(self, indices: torch.Tensor) -> torch.Tensor:
        """How many rows were added after each of `indices`: 0 for the newest row. With one row per env
        step, a row of age a was stored a env steps before the newest."""
        return ages_in_ring(indices, self.ptr - 1, self.capacity)

    def newest_indices(self, n: int) -> torch.Tensor:
        """Row indices of the `n` most recent transitions, oldest first."""
        n = min(n, self.size)
        return (torch.arange(self.ptr - n, self.ptr, device=self.device) % self.capacity).long()

    # -- state ------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The filled rows, from the host copy (which holds every row, flushed to a device or not).

        A full storage's tensors are saved as they are (a slice would be cloned, since torch.save
        writes a view's whole underlying storage): no second copy of a 1M-row buffer in memory."""
        n = self.size
        whole = lambda t: t if n == self.capacity else t[:n].clone()  # noqa: E731
        return {
            "capacity": self.capacity,
            "ptr": self.ptr,
            "size": n,
            **{k: whole(self._host[k]) for k in _FIELDS},
            "episodes": {k: whole(t) for k, t in self._episodes.items()},
            "episode_count": self.episode_count,
            "episode_step": self.episode_step,
        }

    def load_state_dict(self, state: dict) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"storage capacity {state['capacity']} does not match {self.capacity}")
        n = int(state["size"])
        for k in _FIELDS:
            self._host[k][:n].copy_(state[k])
            if self._data is not self._host:
                self._data[k][:n].copy_(state[k])
        self.ptr, self.size = int(state["ptr"]), n
        self._dirty_count = 0
        # A checkpoint from before episodes were recorded: its rows' episodes are unknown (-1), which
        # only n-step returns and relabelling read, and neither existed then.
        episodes = state.get("episodes", {})
        for k, t in self._episodes.items():
            if k in episodes:
                t[:n].copy_(episodes[k])
            elif k != "next_achieved_goal":
                t.fill_(-1)
            else:
                raise ValueError("this checkpoint's storage holds no achieved goals, which this goal task's storage needs")
        self.episode_count, self.episode_step = int(state.get("episode_count", 0)), int(state.get("episode_step", 0))
