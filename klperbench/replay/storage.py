"""Preallocated FIFO storage of transitions (s, a, r, s', terminated).

The tensors are allocated once at full capacity. On the CPU the environment's numpy arrays are
written straight into a numpy view of the storage tensors (one memcpy per field, no tensor created per
step). On an accelerator the rows are written to a host mirror and copied to the device in one block
per `flush()`, which the training loop calls once before each sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Transitions:
    """A batch of stored transitions, each field with a leading batch axis."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor

    def __len__(self) -> int:
        return self.obs.shape[0]


_FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


def stack_transitions(batches: list[Transitions]) -> Transitions:
    """K batches of the same size as one with a leading member axis: fields (K, b, ...) (views for K = 1)."""
    if len(batches) == 1:
        return Transitions(*(getattr(batches[0], f).unsqueeze(0) for f in _FIELDS))
    return Transitions(*(torch.stack([getattr(b, f) for b in batches]) for f in _FIELDS))


def ages_in_ring(indices: torch.Tensor, newest: int | torch.Tensor, capacity: int) -> torch.Tensor:
    """(newest - i) mod capacity for rows i of a ring whose newest row is `newest` (an int, or a tensor
    broadcasting against `indices`), with the one wrap added back: int64 `%` took 110 us on 2,048
    indices, a tenth of KLPER's choosing."""
    ages = newest - indices
    return torch.where(ages < 0, ages + capacity, ages)


class Storage:
    """Ring buffer of `capacity` transitions; the oldest is overwritten once full."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, device: torch.device | str = "cpu"):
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
        self.ptr = 0  # next row to write
        self.size = 0  # rows holding data
        self._dirty_from = 0  # first row not yet copied to the device (accelerator only)
        self._dirty_count = 0

    # -- writing ------------------------------------------------------------------------------
    def add(self, obs, action, reward: float, next_obs, terminated: bool) -> int:
        """Store one transition; returns its row index."""
        i = self.ptr
        h = self._host_np
        h["obs"][i] = obs
        h["action"][i] = action
        h["reward"][i] = reward
        h["next_obs"][i] = next_obs
        h["terminated"][i] = float(terminated)
        if self._data is not self._host:
            if self._dirty_count == 0:
                self._dirty_from = i
            self._dirty_count = min(self._dirty_count + 1, self.capacity)
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return i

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
        return {
            "capacity": self.capacity,
            "ptr": self.ptr,
            "size": n,
            **{k: self._host[k] if n == self.capacity else self._host[k][:n].clone() for k in _FIELDS},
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
