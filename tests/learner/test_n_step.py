"""n-step returns in the replay buffer: sums along each episode's own steps, never across an
episode's end, an overwritten slot or another player's interleaved steps."""

from __future__ import annotations

import numpy as np
import pytest

from app.learner.config import LearnerConfig, LearnerConfigError
from app.learner.replay import ReplayBuffer, ReplayError


def steps(rewards, *, demo=False, ended=False, tag=0.0):
    """One episode's consecutive steps: obs k is ``tag + k``, next_obs ``tag + k + 1``; the
    last step terminates when ``ended``."""
    n = len(rewards)
    k = np.arange(n, dtype=np.float32) + tag
    obs = np.tile(k[:, None], (1, 28))
    terminated = np.zeros(n, bool)
    terminated[-1] = ended
    return [
        obs,
        np.zeros((n, 2), np.float32),
        np.asarray(rewards, np.float32),
        obs + 1,
        terminated,
        np.full(n, demo),
    ]


def every_slot(buf: ReplayBuffer):
    """A batch holding every filled slot (uniform replay, many draws), one row per slot."""
    batch = buf.sample(4000, 0.0)
    first = {}
    for row, slot in enumerate(batch.indices.tolist()):
        first.setdefault(slot, row)
    assert sorted(first) == list(range(len(buf)))
    return {
        slot: (
            batch.rewards[row].item(),
            batch.next_obs[row, 0].item(),
            batch.terminated[row].item(),
            batch.horizon[row].item(),
        )
        for slot, row in first.items()
    }


def test_rewards_sum_along_the_episode_and_stop_at_its_end():
    buf = ReplayBuffer(16, alpha=0.0, n_step=3, gamma=0.5, seed=0)
    buf.add(*steps([1, 2, 4, 8, 16], ended=True), episode_ids=np.full(5, 7))
    got = every_slot(buf)
    assert got[0] == (1 + 0.5 * 2 + 0.25 * 4, 3.0, 0.0, 3.0)
    assert got[2] == (4 + 0.5 * 8 + 0.25 * 16, 5.0, 1.0, 3.0)
    assert got[3] == (8 + 0.5 * 16, 5.0, 1.0, 2.0)  # the collision ends the sum
    assert got[4] == (16, 5.0, 1.0, 1.0)


def test_interleaved_players_and_later_calls_link_by_episode():
    """Two players' steps alternate in the pool, and an episode goes on in a later call."""
    buf = ReplayBuffer(16, alpha=0.0, n_step=2, gamma=0.5, seed=0)
    a, b = steps([1, 2, 3], demo=True), steps([10, 20, 30], demo=True, tag=100)
    order = [0, 0, 1, 1, 2, 2]  # a0 b0 a1 b1 a2 b2
    mixed = [np.stack([(a, b)[i % 2][f][order[i]] for i in range(6)]) for f in range(6)]
    buf.add(*mixed, episode_ids=np.array([1, 2, 1, 2, 1, 2]))
    buf.add(*steps([40], demo=True, tag=103), episode_ids=np.array([2]))
    got = every_slot(buf)
    assert got[0] == (1 + 0.5 * 2, 2.0, 0.0, 2.0)  # a0 + a1, not b0
    assert got[1] == (10 + 0.5 * 20, 102.0, 0.0, 2.0)
    assert got[5] == (30 + 0.5 * 40, 104.0, 0.0, 2.0)  # b2 + b3 from the later call
    assert got[4] == (3, 3.0, 0.0, 1.0)  # a's next step has not arrived yet: bootstrap


def test_a_successor_overwritten_by_the_ring_is_not_followed():
    buf = ReplayBuffer(4, alpha=0.0, n_step=3, gamma=0.5, seed=0)
    buf.add(*steps([1, 2, 3]), episode_ids=np.full(3, 1))
    buf.add(*steps([50, 60]), episode_ids=np.full(2, 2))  # the ring overwrites slot 0
    got = every_slot(buf)
    assert got[0] == (60, 2.0, 0.0, 1.0)  # episode 2's second step, alone in its slot
    assert got[2] == (3, 3.0, 0.0, 1.0)  # episode 1's last step: its successor was never added
    assert got[3] == (50 + 0.5 * 60, 2.0, 0.0, 2.0)  # slot 3 links on into slot 0


def test_agent_steps_moved_by_arriving_demonstrations_keep_their_links():
    buf = ReplayBuffer(10, alpha=0.0, n_step=3, gamma=0.5, seed=0)
    buf.add(*steps([1, 2, 3, 4]), episode_ids=np.full(4, -1))
    buf.add(*steps([100, 200], demo=True, tag=50), episode_ids=np.full(2, 9))  # moves 2 steps
    buf.add(*steps([5], tag=4), episode_ids=np.full(1, -1))  # the episode goes on
    own = buf.column("rewards")[2 : len(buf), 0].tolist()
    assert sorted(own) == [1, 2, 3, 4, 5]
    got = every_slot(buf)
    first = next(s for s in got if buf.column("rewards")[s, 0] == 1)
    assert got[first] == (1 + 0.5 * 2 + 0.25 * 3, 3.0, 0.0, 3.0)
    third = next(s for s in got if buf.column("rewards")[s, 0] == 3)
    assert got[third] == (3 + 0.5 * 4 + 0.25 * 5, 5.0, 0.0, 3.0)
    assert got[0] == (100 + 0.5 * 200, 52.0, 0.0, 2.0)


def test_demonstrations_only_sum_their_own_rows_and_own_steps_stay_one_step():
    buf = ReplayBuffer(16, alpha=0.0, n_step=3, gamma=0.5, seed=0, n_step_demos_only=True)
    buf.add(*steps([1, 2, 4, 8], demo=True), episode_ids=np.full(4, 3))
    buf.add(*steps([10, 20, 40], tag=50), episode_ids=np.full(3, -1))
    got = every_slot(buf)
    assert got[0] == (1 + 0.5 * 2 + 0.25 * 4, 3.0, 0.0, 3.0)  # a demonstration sums
    assert [got[s] for s in (4, 5, 6)] == [
        (10, 51.0, 0.0, 1.0),
        (20, 52.0, 0.0, 1.0),
        (40, 53.0, 0.0, 1.0),
    ]  # the agent's own rows are the stored one-step ones


def test_one_step_rows_are_the_stored_ones():
    linked = ReplayBuffer(8, alpha=0.0, seed=3)
    plain = ReplayBuffer(8, alpha=0.0, seed=3)
    linked.add(*steps([1, 2, 3, 4]), episode_ids=np.full(4, 1))
    plain.add(*steps([1, 2, 3, 4]))
    a, b = linked.sample(32, 0.0), plain.sample(32, 0.0)
    for x, y in zip(a[:-1], b[:-1], strict=True):
        np.testing.assert_array_equal(x.numpy(), y.numpy())
    assert np.all(a.horizon.numpy() == 1.0)


def test_bad_n_step_settings_are_refused():
    with pytest.raises(ReplayError, match="n_step must be >= 1"):
        ReplayBuffer(8, alpha=0.0, n_step=0)
    with pytest.raises(ReplayError, match="needs a discount"):
        ReplayBuffer(8, alpha=0.0, n_step=3)
    buf = ReplayBuffer(8, alpha=0.0, n_step=3, gamma=0.9)
    with pytest.raises(ReplayError, match="episode_ids has shape"):
        buf.add(*steps([1, 2]), episode_ids=np.array([1]))
    assert len(buf) == 0  # nothing half-written
    with pytest.raises(LearnerConfigError, match="'n_step' must be > 0"):
        LearnerConfig(n_step=0)
    with pytest.raises(LearnerConfigError, match="cannot be combined"):
        LearnerConfig(n_step=3, crash_bootstrap_penalty=-10.0)
    with pytest.raises(LearnerConfigError, match="'n_step_demos_only' needs 'n_step' > 1"):
        LearnerConfig(n_step_demos_only=True)
