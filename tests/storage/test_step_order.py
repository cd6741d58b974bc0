"""Steps land in order or not at all: a batch must continue its episode (a retry of a stored
batch is a no-op, a gap is refused), an episode that cannot be continued ends truncated, a
retried start finds its episode by key, and the write probe tells a locked database apart."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.storage.pool import PoolError, StepGap
from tests.storage.helpers import make_steps, sqlite_write_lock, start


def test_batches_must_continue_the_episode(pool):
    episode = start(pool)
    first, second = make_steps(4, seed=1), make_steps(3, seed=2)
    assert pool.append_steps(episode, **first, first_step=0) == 4
    assert pool.append_steps(episode, **first, first_step=0) == 0  # a retry: already stored
    with pytest.raises(StepGap, match="holds steps 0..3") as gap:
        pool.append_steps(episode, **second, first_step=5)
    assert gap.value.stored == 4
    with pytest.raises(PoolError, match="overlaps"):
        pool.append_steps(episode, **make_steps(3), first_step=2)
    assert pool.append_steps(episode, **second, first_step=4) == 3
    (batch,) = list(pool.read_transitions())
    np.testing.assert_array_equal(batch.obs, np.concatenate([first["obs"], second["obs"]]))
    assert pool.get_episode(episode)["steps"] == 7


def test_a_retried_batch_of_an_ended_episode_is_still_a_no_op(pool):
    episode = start(pool)
    steps = make_steps(2, terminal=True)
    pool.append_steps(episode, **steps, first_step=0)
    pool.end_episode(episode, "collided")
    assert pool.append_steps(episode, **steps, first_step=0) == 0
    with pytest.raises(PoolError, match="already ended"):
        pool.append_steps(episode, **make_steps(1), first_step=2)


def test_truncate_ends_the_episode_at_its_last_contiguous_step(pool):
    episode = start(pool)
    pool.append_steps(episode, **make_steps(5), first_step=0)
    summary = pool.truncate_episode(episode)
    assert (summary.outcome, summary.steps) == ("truncated", 5)
    (batch,) = list(pool.read_transitions())
    assert batch.truncated.tolist() == [False] * 4 + [True]
    assert pool.get_episode(episode)["outcome"] == "truncated"
    assert pool.leaderboard("cluttered") == []
    empty = start(pool)
    assert pool.truncate_episode(empty).steps == 0


def test_a_start_retried_with_its_key_finds_the_episode(pool):
    key = "a" * 32
    first = start(pool, key=key)
    assert start(pool, key=key) == first
    assert start(pool, key="b" * 32) != first
    assert pool.episode_counts()["scripted"] == 2
    with pytest.raises(PoolError, match="key must be at most"):
        start(pool, key="c" * 33)


def test_write_probe_sees_another_process_holding_the_write_lock(pool, db_url):
    assert pool.write_probe(0.5) is None
    if not db_url.startswith("sqlite"):
        return  # PostgreSQL's cut connection is probed in tests/server/test_writes_survive
    with sqlite_write_lock(pool.engine.url.database):
        started = time.monotonic()
        reason = pool.write_probe(0.3)
        assert reason is not None and "locked" in reason
        assert time.monotonic() - started < 2.0
        assert pool.ping()  # reads still work: why a read-only ping is not enough
    assert pool.write_probe(0.5) is None
