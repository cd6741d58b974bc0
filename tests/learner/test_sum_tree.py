"""The sum tree against a brute-force cumulative sum, and sampling against p^alpha."""

from __future__ import annotations

import numpy as np
import pytest

from app.learner.replay import ReplayBuffer
from app.learner.sum_tree import SumTree


def brute_find(leaves: np.ndarray, u: np.ndarray) -> np.ndarray:
    csum = np.cumsum(leaves)
    return np.searchsorted(csum, u, side="right")


@pytest.mark.parametrize("capacity", [1, 2, 3, 17, 1000, 5000, 2**13 + 5])
def test_prefix_search_matches_brute_force(capacity):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    leaves = rng.uniform(0.1, 3.0, capacity)
    leaves[rng.random(capacity) < 0.2] = 0.0  # zero leaves must never be found
    leaves[0] = max(leaves[0], 0.5)
    tree.update(np.arange(capacity), leaves)
    assert tree.total == pytest.approx(leaves.sum())
    u = rng.uniform(0, leaves.sum(), 2000)
    found, values = tree.find(u)
    np.testing.assert_array_equal(values, leaves[found])
    expected = brute_find(leaves, u)
    # only rounding at a boundary may disagree, and then to a neighbouring positive leaf
    assert np.mean(found == expected) > 0.999
    assert np.all(leaves[found] > 0)


def test_batched_updates_with_duplicates_keep_every_sum_exact():
    rng = np.random.default_rng(1)
    capacity = 3000
    tree = SumTree(capacity)
    leaves = np.zeros(capacity)
    for _ in range(50):
        idx = rng.integers(0, capacity, 256)
        idx[:20] = idx[0]  # many duplicates of one index in a batch
        vals = rng.uniform(0, 5, 256)
        tree.update(idx, vals)
        # reference: numpy's sequential semantics, the last write of a duplicate wins
        for i, v in zip(idx, vals, strict=True):
            leaves[i] = v
        assert np.allclose(tree.get(np.arange(capacity)), leaves)
    # every kept internal node (from the dense level down) equals the sum of its children
    t = tree.tree
    internal = np.arange(1 << tree._top, tree.size)
    assert np.allclose(t[internal], t[2 * internal] + t[2 * internal + 1])
    assert tree.total == pytest.approx(leaves.sum())
    u = rng.uniform(0, leaves.sum(), 500)
    assert np.mean(tree.find(u)[0] == brute_find(leaves, u)) > 0.999


def test_out_of_range_values_and_indices_are_refused():
    tree = SumTree(10)
    with pytest.raises(IndexError):
        tree.update(np.array([10]), np.array([1.0]))
    with pytest.raises(ValueError, match="finite"):
        tree.update(np.array([1]), np.array([np.nan]))
    with pytest.raises(ValueError, match="empty"):
        tree.sample(4, np.random.default_rng(0))


def test_sampling_frequencies_match_p_alpha():
    """Chi-square goodness of fit of sampled slots against p^alpha / sum p^alpha (fixed seed)."""
    n, alpha, draws, batch = 50, 0.6, 400, 256
    buf = ReplayBuffer(n, alpha=alpha, seed=123)
    rng = np.random.default_rng(7)
    obs = rng.random((n, 28), dtype=np.float32)
    buf.add(
        obs,
        rng.random((n, 2), dtype=np.float32),
        np.zeros(n, np.float32),
        obs,
        np.zeros(n, bool),
        np.zeros(n, bool),
    )
    p = rng.uniform(0.2, 10.0, n)
    buf.update_priorities(np.arange(n), p)
    counts = np.zeros(n)
    for _ in range(draws):
        counts += np.bincount(buf.sample(batch, beta=0.4).indices, minlength=n)
    expected = p**alpha / np.sum(p**alpha) * draws * batch
    chi2 = np.sum((counts - expected) ** 2 / expected)
    # 49 degrees of freedom: the 99.9% quantile is about 85.4. Stratified sampling is less
    # noisy than i.i.d. draws, so a correct tree sits far below; a wrong exponent far above.
    assert chi2 < 85.4
    wrong = p / p.sum() * draws * batch  # alpha = 1 would be clearly rejected
    assert np.sum((counts - wrong) ** 2 / wrong) > 1000


def test_total_before_sums_a_prefix_of_the_leaves():
    tree = SumTree(10)
    tree.update(np.arange(10), np.arange(10, dtype=float))
    assert tree.total_before(0) == 0.0
    assert tree.total_before(4) == 0 + 1 + 2 + 3
    assert tree.total_before(10) == tree.total
