"""Hindsight copies against the real world: a copy is what ``NavEnv`` gives on the same start,
noise and actions with the goal placed where the copy says; a stored demonstration's copies
are those of the episode the world plays again from its seed and actions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.game.config import RewardConfig
from app.game.env import NavEnv
from app.game.layout import GOAL_DISTANCE, GOAL_HEADING
from app.game.reward import COLLIDED
from app.game.worlds import load_world
from app.learner.hindsight import relabel, relabel_trace, trace_steps
from app.learner.trainer import HINDSIGHT_IDS, _Window
from tests.learner.helpers import SHORT_ENV, store_scripted_episode, tiny_config
from tests.learner.test_trainer import make_trainer, own_transitions, sqlite_pool  # noqa: F401


def drive(env: NavEnv, seed: int, actions: np.ndarray, goal=None):
    """One episode of fixed actions (the same start and laser noise for a seed, whatever
    the goal); returns its rows and poses."""
    options = {} if goal is None else {"goal": list(goal)}
    obs, info = env.reset(seed=seed, options=options)
    poses, rows = [info["pose"]], []
    for action in actions:
        nxt, reward, term, trunc, info = env.step(action)
        terms = info["reward_components"]
        goal_free = reward - terms["progress"] - terms["arrival"]
        rows.append((obs, action, nxt, reward, goal_free, info["outcome"] == COLLIDED, term))
        poses.append(info["pose"])
        obs = nxt
        if term or trunc:
            break
    return rows, np.asarray(poses)


def test_a_copy_is_the_episode_the_world_gives_for_its_goal():
    env = NavEnv("cluttered", SHORT_ENV)
    rng = np.random.default_rng(3)
    actions = np.stack([np.full(40, 1.0), rng.uniform(-0.6, 0.6, 40)], axis=1).astype(np.float32)
    try:
        rows, poses = drive(env, 11, actions)
        obs, acts, nxt, _, goal_free, collided, _ = (np.asarray(c) for c in zip(*rows, strict=True))
        copies = relabel(
            poses,
            obs,
            acts,
            nxt,
            goal_free,
            collided,
            RewardConfig(),
            np.arange(19, len(rows), 4),
            0.0,
        )
        assert len(copies) >= 3, "goals 19 or more steps of 2.6 cm on lie outside the radius"
        for copy in copies:
            replay, _ = drive(env, 11, actions, goal=copy.goal)
            r_obs, _, r_next, r_reward, _, _, r_term = (
                np.asarray(c) for c in zip(*replay, strict=True)
            )
            n = len(copy.actions)
            assert len(replay) == n, "the world arrives where the copy ends"
            np.testing.assert_allclose(copy.obs, r_obs, atol=1e-6)
            np.testing.assert_allclose(copy.next_obs, r_next, atol=1e-6)
            np.testing.assert_allclose(copy.rewards, r_reward, rtol=1e-5, atol=1e-3)
            assert copy.terminated.tolist() == r_term.tolist() == [False] * (n - 1) + [True]
            assert copy.rewards[-1] == pytest.approx(
                RewardConfig().arrival_reward + goal_free[n - 1]
            )
    finally:
        env.close()


def test_a_collision_inside_the_new_goal_radius_is_no_arrival():
    """Collision outranks arrival, as in ``compute_reward``: the copy keeps the crash."""
    poses = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.6, 0.0, 0.0], [0.9, 0.0, 0.0]])
    obs = np.zeros((3, 28), np.float32)
    goal_free = np.array([0.0, 0.0, -200.0])
    collided = np.array([False, False, True])
    (copy,) = relabel(
        poses, obs, np.zeros((3, 2)), obs, goal_free, collided, RewardConfig(), [2], 0.0
    )  # the goal is the crash's position
    assert copy.goal == (0.9, 0.0)
    # the start is 0.9 m away; step 0 ends at 0.6 m, step 1 at 0.3 m: inside the radius
    assert len(copy.actions) == 2 and copy.terminated.tolist() == [False, True]
    assert copy.rewards[1] == pytest.approx(RewardConfig().arrival_reward)
    (crash,) = relabel(
        poses[[0, 0, 0, 3]],
        obs,
        np.zeros((3, 2)),
        obs,
        goal_free,
        collided,
        RewardConfig(),
        [2],
        0.0,
    )  # the robot stands 0.9 m away, then crashes onto the goal
    assert crash.terminated.tolist() == [False, False, True]
    assert crash.rewards[2] == pytest.approx(-200.0 + 420.0 * 0.9)
    assert crash.obs[:, GOAL_DISTANCE] == pytest.approx(0.9 / 20.0)
    assert np.abs(crash.obs[:, GOAL_HEADING]).max() == 0.0


def test_a_copy_starts_at_the_worlds_shortest_mission_from_its_goal():
    """Leading steps nearer the goal than ``min_distance`` (or inside its radius) are dropped,
    and a robot circling on the spot makes no copy at all: it would "arrive" by circling."""
    line = np.array([[0.1 * i, 0.0, 0.0] for i in range(31)])  # 3 m straight ahead
    obs = np.zeros((40, 28), np.float32)

    def steps(n):
        return obs[:n], np.zeros((n, 2)), obs[:n], np.zeros(n), np.zeros(n, bool), RewardConfig()

    (copy,) = relabel(line, *steps(30), [29], 1.0)
    assert copy.goal == pytest.approx((3.0, 0.0))
    assert copy.obs[0, GOAL_DISTANCE] == pytest.approx(3.0 / 20.0)  # 3 m >= 1 m: step 0
    # back from x = 1 to 0, then on to x = 3, the goal: it starts at x = 0.5, 2.5 m away
    there_and_back = np.array([[abs(1.0 - 0.1 * i) if i < 10 else 0.1 * (i - 10), 0.0, 0.0]
                               for i in range(41)])  # fmt: skip
    (late,) = relabel(there_and_back, *steps(40), [39], 2.5)
    assert late.obs[0, GOAL_DISTANCE] == pytest.approx(2.5 / 20.0)
    assert len(late.actions) == 31  # steps 5-35: step 35 ends at x = 2.6, inside 0.5 m
    angle = np.linspace(0.0, 4 * np.pi, 31)
    circle = np.stack([0.3 * np.cos(angle), 0.3 * np.sin(angle), angle + np.pi / 2], axis=1)
    assert relabel(circle, *steps(30), np.arange(30), 1.0) == []
    assert relabel(line[:3], *steps(2), [0, 1], 0.0) == []  # every start inside 0.5 m


def test_a_run_adds_its_copies_to_the_buffer_never_to_the_pool(
    sqlite_pool,  # noqa: F811
    tmp_path,
    monkeypatch,
):
    """An untrained actor moves about 0.5 m in a 40-step episode; a 0.1 m goal radius and
    missions from 0.2 m leave most of its positions to be goals. The ``hindsight_fraction``
    metric is the share of copies in the sampled batch."""
    env_config = replace(SHORT_ENV, reward=replace(SHORT_ENV.reward, goal_radius=0.1))
    world = replace(load_world("cluttered"), start_goal_distance=(0.2, 8.5))
    config = tiny_config("ddpg", hindsight_goals=2, eval_every=0, n_step=3, gamma=0.9)
    run_id = sqlite_pool.create_run("cluttered", "ddpg", config.to_dict())
    trainer = make_trainer(sqlite_pool, run_id, "ddpg", config, 120, 0, tmp_path)
    trainer.env_config = env_config
    trainer.resume()
    trainer.env = NavEnv(world, env_config)
    try:
        while trainer.env_steps < 120:
            trainer._env_step()
    finally:
        trainer.env.close()
    assert own_transitions(sqlite_pool, run_id) == 120
    assert trainer.episodes == 3 and trainer.hindsight_episodes >= 4
    buffer = trainer.buffer
    copies = buffer._episode[: len(buffer)] < HINDSIGHT_IDS
    assert buffer.n_agent > 120 and copies.sum() == buffer.n_agent - 120
    # each copy ends once, at its goal (or a crash there), with its own episode id
    ids = buffer._episode[: len(buffer)][copies]
    ended = buffer.column("terminated")[: len(buffer)][copies, 0] == 1
    assert ended.sum() == len(set(ids.tolist())) == trainer.hindsight_episodes
    assert (trainer.copy_slots[: len(buffer)] == copies).all()

    sampled, sample = [], buffer.sample

    def recorded_sample(*args):
        sampled.append(sample(*args))
        return sampled[-1]

    monkeypatch.setattr(buffer, "sample", recorded_sample)
    window = _Window(0.0)
    trainer._gradient_step(window)
    share = copies[sampled[0].indices].mean()
    assert 0 < share < 1 and window.means()["hindsight_fraction"] == pytest.approx(share)


def test_a_stored_demonstration_is_relabelled_from_its_poses_and_reward_terms(
    sqlite_pool,  # noqa: F811
):
    store_scripted_episode(sqlite_pool, seed=5, trace=True)
    store_scripted_episode(sqlite_pool, seed=6)  # stored without poses, as before replays
    with_trace, without = (sqlite_pool.episode_trace(i) for i in (1, 2))
    n = len(with_trace.steps)
    assert trace_steps(with_trace) == n - 1 and trace_steps(without) == 0
    assert relabel_trace(without, RewardConfig(), [0], 0.0) == []

    env = NavEnv("cluttered", SHORT_ENV)
    try:  # the same seed and actions replay the stored episode, with its first pose
        rows, poses = drive(env, 5, with_trace.actions)
    finally:
        env.close()
    np.testing.assert_allclose(poses[1:], with_trace.poses, atol=1e-9)
    obs, acts, nxt, _, goal_free, collided, _ = (np.asarray(c) for c in zip(*rows, strict=True))
    goal_steps = np.arange(18, n - 1, 4)
    expected = relabel(
        poses[1:],
        obs[1:],
        acts[1:],
        nxt[1:],
        goal_free[1:],
        collided[1:],
        RewardConfig(),
        goal_steps,
        0.0,
    )
    copies = relabel_trace(with_trace, RewardConfig(), goal_steps, 0.0)
    assert len(copies) == len(expected) >= 3
    for copy, want in zip(copies, expected, strict=True):
        assert copy.goal == want.goal
        for name in ("obs", "actions", "next_obs", "terminated"):
            np.testing.assert_array_equal(getattr(copy, name), getattr(want, name))
        np.testing.assert_allclose(copy.rewards, want.rewards, rtol=1e-6, atol=1e-4)


def test_demonstration_copies_wait_for_the_episode_end_and_follow_its_moderation(
    sqlite_pool,  # noqa: F811
    tmp_path,
):
    """Copies of a finished demonstration are demonstrations mapped to its pool episode;
    one still being played is relabelled at the first tail after it ends; excluding the
    episode holds its copies out with its steps."""
    env_config = replace(SHORT_ENV, reward=replace(SHORT_ENV.reward, goal_radius=0.1))
    finished = store_scripted_episode(sqlite_pool, seed=5, env_config=env_config, trace=True)
    playing = store_scripted_episode(
        sqlite_pool, seed=6, env_config=env_config, trace=True, end=False
    )
    config = tiny_config("ddpgfd", hindsight_goals=3, hindsight_demos=True, n_step=3)
    run_id = sqlite_pool.create_run("cluttered", "ddpgfd", config.to_dict())
    trainer = make_trainer(sqlite_pool, run_id, "ddpgfd", config, 120, 0, tmp_path)
    trainer.env_config = env_config
    trainer._min_goal_distance = lambda: 0.2  # the scripted robot drives about 1 m in 40 steps
    trainer.resume()
    buffer, slots = trainer.buffer, trainer.demos.episodes
    copy_rows = buffer.n_demo - finished - playing
    assert copy_rows > 0 and trainer.unrelabelled_demos == {2}
    assert (slots[finished + playing : buffer.n_demo] == 1).all()
    assert trainer.copy_slots[finished + playing : buffer.n_demo].all()
    assert not trainer.copy_slots[: finished + playing].any()

    sqlite_pool.end_episode(2, "timeout")
    trainer._tail_demos()
    assert trainer.unrelabelled_demos == set() and buffer.n_demo > finished + playing + copy_rows
    assert (slots[finished + playing + copy_rows : buffer.n_demo] == 2).all()

    sqlite_pool.exclude("episode", 1, operator="test", reason="copies go with their episode")
    trainer._tail_demos()
    held = slots[: buffer.n_demo] == 1
    assert buffer.n_held_out == held.sum() == finished + copy_rows
