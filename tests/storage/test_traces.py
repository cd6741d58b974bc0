"""Poses and reward terms: stored with the steps that the game records them for, read back
exactly (replays and the mission-end card rely on it), NULL for steps stored without."""

from __future__ import annotations

import numpy as np
import pytest

from app.game.reward import COMPONENTS
from app.storage.pool import PoolError
from tests.storage.helpers import make_steps, start


def _traced(n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    terms = np.zeros((n, len(COMPONENTS)), np.float32)
    terms[:, 0] = rng.normal(size=n)  # progress every step
    terms[::3, COMPONENTS.index("proximity")] = -80.0  # near an obstacle every third step
    return {
        **make_steps(n, seed),
        "rewards": terms.sum(axis=1),
        "poses": rng.uniform(-10, 10, (n, 3)),
        "reward_terms": terms,
    }


def test_poses_and_terms_round_trip_and_sum_per_term(pool):
    episode = start(pool)
    first, second = _traced(5, 1), _traced(4, 2)
    pool.append_steps(episode, **first)
    pool.append_steps(episode, **second)
    pool.end_episode(episode, "timeout")

    trace = pool.episode_trace(episode)
    assert trace.episode["id"] == episode and trace.steps.tolist() == list(range(9))
    poses = np.concatenate([first["poses"], second["poses"]])
    assert np.array_equal(trace.poses, poses)  # float64: exactly what was given
    terms = np.concatenate([first["reward_terms"], second["reward_terms"]])
    assert np.array_equal(trace.reward_terms, terms)
    assert np.array_equal(trace.actions, np.concatenate([first["actions"], second["actions"]]))

    summed = pool.reward_terms([episode])
    assert summed["steps"] == summed["recorded"] == 9
    proximity = summed["terms"]["proximity"]
    assert proximity == {"sum": -80.0 * 4, "steps": 4}  # rows 0, 3 of 5 and 0, 3 of 4
    progress = summed["terms"]["progress"]
    assert progress["sum"] == pytest.approx(float(terms[:, 0].astype(np.float64).sum()))
    assert summed["terms"]["arrival"] == {"sum": 0.0, "steps": 0}


def test_steps_without_poses_read_as_nan_and_count_as_unrecorded(pool):
    episode = start(pool, "agent")
    pool.append_steps(episode, **make_steps(3))
    pool.append_steps(episode, **_traced(2, 3))
    trace = pool.episode_trace(episode)
    assert np.isnan(trace.poses[:3]).all() and not np.isnan(trace.poses[3:]).any()
    summed = pool.reward_terms([episode])
    assert (summed["steps"], summed["recorded"]) == (5, 2)


def test_unknown_episode_has_no_trace_and_bad_traces_are_refused(pool):
    assert pool.episode_trace(12345) is None
    episode = start(pool)
    bad_pose = {**_traced(2, 4), "poses": np.zeros((2, 2))}
    with pytest.raises(PoolError, match=r"poses must have shape \(2, 3\)"):
        pool.append_steps(episode, **bad_pose)
    bad_terms = _traced(2, 5)
    bad_terms["reward_terms"][1, 2] = np.nan
    with pytest.raises(PoolError, match="reward_terms must be finite"):
        pool.append_steps(episode, **bad_terms)
    assert pool.episode_trace(episode).steps.size == 0  # nothing was written


def test_leaderboard_rows_name_their_best_episode(pool):
    ada = pool.create_player("ada").id
    worse, best = start(pool, "human", player_id=ada), start(pool, "human", player_id=ada)
    for episode, reward in ((worse, 1.0), (best, 9.0)):
        pool.append_steps(episode, **{**make_steps(1), "rewards": np.array([reward], np.float32)})
        pool.end_episode(episode, "timeout")
    assert [(r.name, r.episode_id) for r in pool.leaderboard("cluttered")] == [("ada", best)]
