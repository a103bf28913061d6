"""A sum tree over priorities with vectorised batch sampling and batch updates (no per-sample loop).

Layout: a complete binary tree in one float64 array; node 1 is the root, node k has children 2k and
2k+1, and leaf i (0-based) is node `n_leaves + i`, where n_leaves is the next power of two >= capacity.
Each internal node holds the sum of its children, so the root is the total priority.
"""

from __future__ import annotations

import numpy as np


class SumTree:
    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.n_leaves = 1 << max(0, (self.capacity - 1).bit_length())
        self.depth = self.n_leaves.bit_length() - 1  # edges from the root to a leaf
        self.tree = np.zeros(2 * self.n_leaves, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def leaves(self, indices: np.ndarray) -> np.ndarray:
        """Priorities stored at leaf `indices`."""
        return self.tree[self.n_leaves + np.asarray(indices)]

    def set_one(self, index: int, value: float) -> None:
        """Set one leaf and its ancestors (the per-step path: scalar arithmetic beats array calls)."""
        tree = self.tree
        node = self.n_leaves + int(index)
        tree[node] = value
        node >>= 1
        while node >= 1:
            tree[node] = tree[2 * node] + tree[2 * node + 1]
            node >>= 1

    def set_many(self, indices: np.ndarray, values: np.ndarray) -> None:
        """Set leaves `indices` to `values` and recompute their ancestors, one tree level at a time.

        With repeated indices the last value wins. Parents are recomputed from their children (never
        by adding deltas), so no rounding error accumulates over a long run.
        """
        nodes = self.n_leaves + np.asarray(indices, dtype=np.int64)
        tree = self.tree
        tree[nodes] = values
        for _ in range(self.depth):
            nodes = nodes >> 1
            tree[nodes] = tree[2 * nodes] + tree[2 * nodes + 1]

    def find(self, mass: np.ndarray) -> np.ndarray:
        """Leaf index i for each prefix mass u: the i with sum(p_<i) <= u < sum(p_<=i).

        All masses descend the tree together, one level per iteration.
        """
        tree = self.tree
        u = np.asarray(mass, dtype=np.float64).copy()
        nodes = np.ones(u.shape, dtype=np.int64)
        for _ in range(self.depth):
            left = 2 * nodes
            left_mass = tree[left]
            go_right = u >= left_mass
            u -= np.where(go_right, left_mass, 0.0)
            nodes = left + go_right
        return nodes - self.n_leaves

    def sample(self, n: int, rng: np.random.Generator, size: int) -> np.ndarray:
        """n leaves drawn with probability p_i / total, stratified: draw k uses mass in [k, k+1) * total/n.

        `size` is the number of filled leaves; an index that rounding pushes past them is clipped back.
        """
        total = self.total
        if not total > 0:
            raise ValueError("cannot sample from a sum tree whose total priority is 0")
        mass = (np.arange(n) + rng.random(n)) * (total / n)
        return np.minimum(self.find(mass), size - 1)
