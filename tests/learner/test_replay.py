"""Replay buffer: importance weights, permanent demonstrations, copies, validation."""

from __future__ import annotations

import numpy as np
import pytest

from app.learner.replay import ReplayBuffer, ReplayError


def rows(n: int, start: float = 0.0, demo: bool = False):
    """n transitions whose reward encodes their arrival order (start, start + 1, ...)."""
    order = np.arange(n, dtype=np.float32) + start
    obs = np.tile(order[:, None], (1, 28)).astype(np.float32)
    return obs, np.zeros((n, 2), np.float32), order, obs + 1, np.zeros(n, bool), np.full(n, demo)


def stored_rewards(buf: ReplayBuffer) -> np.ndarray:
    return buf.column("rewards")[: len(buf), 0]


def test_importance_weights_follow_the_formula():
    buf = ReplayBuffer(8, alpha=0.5, seed=0)
    buf.add(*rows(8))
    p = np.array([1.0, 2.0, 4.0, 8.0, 0.5, 3.0, 1.5, 6.0])
    buf.update_priorities(np.arange(8), p)
    beta = 0.7
    batch = buf.sample(64, beta)
    probs = p**0.5 / np.sum(p**0.5)
    n = len(buf)
    w = (n * probs[batch.indices]) ** -beta
    np.testing.assert_allclose(batch.weights.numpy(), w / w.max(), rtol=1e-5)
    assert batch.weights.max().item() == pytest.approx(1.0)
    assert np.all(buf.sample(64, 0.0).weights.numpy() == 1.0)


def test_new_transitions_enter_at_the_maximum_priority():
    buf = ReplayBuffer(10, alpha=1.0, seed=0)
    buf.add(*rows(4))
    buf.update_priorities(np.arange(4), np.array([0.5, 7.0, 1.0, 2.0]))
    buf.add(*rows(2, start=4))
    np.testing.assert_allclose(buf.tree.get(np.array([4, 5])), [7.0, 7.0])


def test_demonstrations_survive_wrap_around():
    buf = ReplayBuffer(10, alpha=0.3, seed=0)
    buf.add(*rows(3, start=100, demo=True))
    for k in range(20):  # far more agent steps than the ring holds
        buf.add(*rows(1, start=k))
    r = stored_rewards(buf)
    assert len(buf) == 10 and buf.n_demo == 3
    np.testing.assert_array_equal(r[:3], [100, 101, 102])
    assert sorted(r[3:].tolist()) == list(range(13, 20))  # the 7 newest agent steps
    batch = buf.sample(200, 0.5)
    assert batch.is_demo.numpy().tolist() == (batch.indices < 3).tolist()
    assert set(batch.rewards.numpy()[batch.is_demo.numpy()]) <= {100, 101, 102}


def test_demonstrations_arriving_later_keep_agent_steps_while_there_is_room():
    buf = ReplayBuffer(10, alpha=0.3, seed=0)
    buf.add(*rows(4))  # agent steps 0..3
    buf.add(*rows(2, start=100, demo=True))
    r = stored_rewards(buf)
    assert buf.n_demo == 2 and buf.n_agent == 4
    np.testing.assert_array_equal(r[:2], [100, 101])
    assert sorted(r[2:6].tolist()) == [0, 1, 2, 3]
    buf.add(*rows(6, start=4))  # fills and wraps the ring of 8: two old agent steps go
    assert len(buf) == 10
    kept = stored_rewards(buf)[2:].tolist()
    assert len(set(kept)) == 8 and set(range(4, 10)) <= set(kept)
    buf.add(*rows(1, start=102, demo=True))  # full ring: a demo takes an agent step's slot
    r = stored_rewards(buf)
    np.testing.assert_array_equal(r[:3], [100, 101, 102])
    assert buf.n_demo == 3 and buf.n_agent == 7 and len(set(r[3:].tolist())) == 7


def test_too_many_demonstrations_are_refused_with_a_clear_error():
    buf = ReplayBuffer(4, alpha=0.3)
    buf.add(*rows(4, demo=True))
    with pytest.raises(ReplayError, match="full of demonstrations"):
        buf.add(*rows(1))
    with pytest.raises(ReplayError, match="buffer_size"):
        buf.add(*rows(1, demo=True))


def test_inputs_are_copied_and_checked():
    buf = ReplayBuffer(5, alpha=0.3)
    obs, act, rew, nxt, term, demo = rows(2)
    buf.add(obs, act, rew, nxt, term, demo)
    obs[:] = 99.0
    assert buf.column("obs")[0, 0] == 0.0
    batch = buf.sample(4, 0.5)
    batch.obs[:] = -1.0  # a batch is a copy too
    assert buf.column("obs")[0, 0] == 0.0
    with pytest.raises(ReplayError, match="obs has shape"):
        buf.add(np.zeros((2, 27)), act, rew, nxt, term, demo)
    bad = rew.copy()
    bad[0] = np.nan
    with pytest.raises(ReplayError, match="rewards holds NaN"):
        buf.add(obs, act, bad, nxt, term, demo)
    with pytest.raises(ReplayError, match="priorities"):
        buf.update_priorities(np.array([0]), np.array([0.0]))
    with pytest.raises(ReplayError, match="out of range"):
        buf.update_priorities(np.array([3]), np.array([1.0]))


def test_alpha_zero_is_uniform_replay():
    buf = ReplayBuffer(20, alpha=0.0, seed=3)
    buf.add(*rows(20))
    buf.update_priorities(np.arange(20), np.linspace(0.1, 100, 20))
    batch = buf.sample(40, 0.4)
    assert np.all(batch.weights.numpy() == 1.0)
    np.testing.assert_allclose(buf.tree.get(np.arange(20)), 1.0)


def test_a_demo_share_cap_bounds_the_demonstrations_in_batches_and_fixes_their_weights():
    """900 demonstrations and 100 agent steps at equal priority: uncapped, 90% of a batch are
    demonstrations; capped at 0.25, a quarter, and each row's importance weight follows its
    real probability (0.25 / 900 for a demonstration, 0.75 / 100 for an agent step)."""
    free = ReplayBuffer(1000, alpha=1.0, seed=0)
    capped = ReplayBuffer(1000, alpha=1.0, seed=0, demo_share_max=0.25)
    for buf in (free, capped):
        buf.add(*rows(900, demo=True))
        buf.add(*rows(100, start=900))
    assert free.sample(20_000, 0.0).is_demo.numpy().mean() == pytest.approx(0.9, abs=0.01)
    batch = capped.sample(20_000, 1.0)
    demo = batch.is_demo.numpy()
    assert demo.mean() == pytest.approx(0.25, abs=0.01)
    probs = np.where(demo, 0.25 / 900, 0.75 / 100)
    w = probs**-1.0
    np.testing.assert_allclose(batch.weights.numpy(), w / w.max(), rtol=1e-6)
    # the samples spread over the whole of each region
    assert np.unique(batch.indices[demo]).size > 800
    assert np.unique(batch.indices[~demo]).size == 100


def test_a_demo_share_cap_that_does_not_bind_changes_nothing():
    """With fewer demonstrations than the cap, or none held out from sampling, the batch is
    the uncapped one (the same draws from the same generator)."""
    free = ReplayBuffer(100, alpha=1.0, seed=3)
    capped = ReplayBuffer(100, alpha=1.0, seed=3, demo_share_max=0.5)
    for buf in (free, capped):
        buf.add(*rows(20, demo=True))
        buf.add(*rows(80, start=20))
    np.testing.assert_array_equal(free.sample(64, 0.5).indices, capped.sample(64, 0.5).indices)
    only_demos = ReplayBuffer(10, alpha=1.0, demo_share_max=0.5)
    only_demos.add(*rows(10, demo=True))
    assert only_demos.sample(16, 0.5).is_demo.numpy().all()  # nothing else to draw


@pytest.mark.parametrize("share", [0.0, -0.1, 1.5])
def test_a_demo_share_cap_outside_0_1_is_refused(share):
    with pytest.raises(ReplayError, match="demo_share_max must be in"):
        ReplayBuffer(10, alpha=1.0, demo_share_max=share)
