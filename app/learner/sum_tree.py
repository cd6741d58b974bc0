"""A binary sum tree over numpy arrays: batched prefix-sum search and batched updates.

The released code renormalised a flat array in O(N) for every sample (REFERENCE.md section 2);
here a batch of B lookups or updates costs O(B log N) plus a constant, and the Python loops run
over the tree's depth, never over the batch.

Layout: ``tree[1]`` is the root, node ``i`` has children ``2i`` and ``2i + 1``, leaf ``j`` sits
at ``size + j`` with ``size`` the capacity rounded up to a power of two; so the two children of
node ``i`` are row ``i`` of ``tree.reshape(-1, 2)`` and one gather fetches both. Parents are
always recomputed as the sum of their children (never patched by deltas), so rounding errors
do not accumulate and duplicate indices in one update need no special care.

Speed: the tree is kept only from level ``DENSE_LEVELS`` (4096 nodes) down: a forest of 4096
sum trees. A search starts with one cumulative sum over those roots and a ``searchsorted`` for
the whole batch, then descends the remaining levels; an update walks only those lower levels.
At a million leaves that is 8 vectorised steps instead of 20 (``navcoach bench learner``
measures it); the nodes above that level are never needed and stay zero.
"""

from __future__ import annotations

import numpy as np

DENSE_LEVELS = 12


class SumTree:
    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"sum tree capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.depth = max(1, int(np.ceil(np.log2(self.capacity))))
        self.size = 1 << self.depth
        self.tree = np.zeros(2 * self.size, dtype=np.float64)
        self._pairs = self.tree.reshape(-1, 2)  # row i holds the children of node i
        self._top = min(self.depth, DENSE_LEVELS)  # level searched by cumsum

    @property
    def total(self) -> float:
        return float(self._roots().sum())

    def _roots(self) -> np.ndarray:
        lo = 1 << self._top
        return self.tree[lo : 2 * lo]

    def total_before(self, stop: int) -> float:
        """The sum of leaves ``[0, stop)`` (one contiguous slice: the replay buffer's
        demonstration region is such a prefix)."""
        return float(self.tree[self.size : self.size + stop].sum())

    def get(self, indices: np.ndarray) -> np.ndarray:
        """The leaf values at ``indices``."""
        return self.tree[self.size + np.asarray(indices, dtype=np.int64)]

    def update(self, indices: np.ndarray, values: np.ndarray, *, checked: bool = True) -> None:
        """Set leaves ``indices`` to ``values``; with duplicates the last value wins.

        ``checked=False`` skips validation, for callers that have validated already (the
        replay buffer, whose indices come from this tree and whose values it checks).
        """
        idx = np.asarray(indices, dtype=np.int64).ravel()
        vals = np.asarray(values, dtype=np.float64).ravel()
        if checked:
            if idx.shape != vals.shape:
                raise ValueError(f"sum tree update: {idx.size} indices but {vals.size} values")
            if idx.size and (idx.min() < 0 or idx.max() >= self.capacity):
                raise IndexError(f"sum tree index out of range [0, {self.capacity})")
            if idx.size and (not np.all(np.isfinite(vals)) or vals.min() < 0):
                raise ValueError("sum tree values must be finite and >= 0")
        if idx.size == 0:
            return
        tree, pairs = self.tree, self._pairs
        node = idx + self.size
        tree[node] = vals  # numpy's fancy assignment keeps the last of repeated indices
        for _ in range(self.depth - self._top):
            node >>= 1
            children = pairs.take(node, axis=0)
            tree[node] = children[:, 0] + children[:, 1]

    def find(self, prefix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each u, the leaf j with cumsum(leaves)[j - 1] <= u < cumsum(leaves)[j], and
        the leaf's value (returned because the caller needs it and it is one gather here).

        Values outside [0, total) are clipped into it, and a leaf of value 0 is never
        returned while the tree holds any positive value (rounding cannot land on one).
        """
        level = self._roots()
        return self._find(np.asarray(prefix, dtype=np.float64).ravel(), level, np.cumsum(level))

    def _find(
        self, u: np.ndarray, level: np.ndarray, csum: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        lo = level.size
        j = np.minimum(np.searchsorted(csum, u, side="right"), lo - 1)
        u = np.maximum(u - (csum[j] - level[j]), 0.0)
        node = j + lo
        tree = self.tree
        for _ in range(self.depth - self._top):
            node <<= 1
            left = tree[node]
            go_right = u >= left
            u -= left * go_right
            node += go_right
        leaf = node - self.size
        values = tree[node]
        if not values.all():  # u fell one ulp past a subtree: take the nearest positive leaf
            zero = values == 0
            leaf[zero] = [self._positive_leaf_at_or_before(i) for i in leaf[zero]]
            values = self.get(leaf)
        return leaf, values

    def _positive_leaf_at_or_before(self, leaf: int) -> int:
        leaves = self.tree[self.size : self.size + self.capacity]
        before = np.flatnonzero(leaves[: leaf + 1] > 0)
        return int(before[-1]) if before.size else int(np.flatnonzero(leaves > 0)[0])

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Stratified proportional sampling, one uniform draw in each of B equal segments;
        returns (leaf indices, leaf values)."""
        level = self._roots()
        csum = np.cumsum(level)
        total = csum[-1]
        if total <= 0:
            raise ValueError("cannot sample from an empty sum tree (total priority is 0)")
        u = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
        return self._find(u, level, csum)
