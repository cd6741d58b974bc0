"""Demonstration quality records, moderation flags with their audit log, and the learner's
write-back (per episode and, as credit, per player), on both backends."""

from __future__ import annotations

import numpy as np
import pytest

from app.game.config import LaserConfig, RewardConfig
from app.game.layout import LASER
from app.storage.quality import BEST_STEP_REWARD
from app.storage.records import DemoUsage, PoolError, StateConflict, UnknownId
from tests.storage.helpers import make_steps, start


def far_steps(n: int, seed: int = 0, reward: float = BEST_STEP_REWARD / 2) -> dict[str, np.ndarray]:
    """Steps whose laser sees nothing within the proximity distance, each rewarded ``reward``."""
    steps = make_steps(n, seed)
    steps["next_obs"][:, LASER] = 1.0
    steps["rewards"][:] = reward
    return steps


def played(pool, source="human", outcome="arrived", steps=None, **kwargs) -> int:
    steps = steps if steps is not None else far_steps(10)
    episode = start(pool, source, **kwargs)
    pool.append_steps(episode, **steps)
    pool.end_episode(episode, outcome)
    return episode


def test_an_ended_demonstration_gets_its_record_from_the_stored_steps(pool):
    player = pool.create_player("ann")
    steps = far_steps(4)
    near = RewardConfig().proximity_distance / LaserConfig().range_max
    steps["next_obs"][1, 3] = near * 0.5  # one of four steps inside the proximity distance
    steps["actions"][:] = [[0.0, -1.0], [1.0, -1.0], [1.0, 1.0], [1.0, 1.0]]
    steps["rewards"][:] = [1.0, 2.0, 3.0, -2.0]
    episode = played(pool, steps=steps, player_id=player.id)
    (found,) = pool.demonstration_quality(episode_id=episode)
    q = found["quality"]
    assert q["return_per_step"] == pytest.approx(1.0)
    assert q["proximity_share"] == pytest.approx(0.25)
    # |dv| 1, 0, 0 over a range of 1; |dw| 0, 2, 0 over a range of 2: (1 + 1) / 6
    assert q["action_jitter"] == pytest.approx(2 / 6)
    assert q["score"] == pytest.approx(1.0 * 0.75 * (1 - 2 / 6) * (1.0 / BEST_STEP_REWARD))
    assert found["player_name"] == "ann" and found["learner"] is None
    assert pool.episode_scores([episode, 999]) == {episode: pytest.approx(q["score"])}


def test_outcome_weighs_the_score_and_the_learners_own_episodes_get_none(pool):
    scores = {
        outcome: pool.episode_scores([played(pool, "scripted", outcome)]).popitem()[1]
        for outcome in ("arrived", "timeout", "collided")
    }
    jitter_free = scores["arrived"]
    assert scores["timeout"] == pytest.approx(0.5 * jitter_free) and scores["collided"] == 0.0
    agent = played(pool, "agent")
    open_one = start(pool, "scripted")
    pool.append_steps(open_one, **far_steps(3))
    assert pool.episode_scores([agent, open_one]) == {}
    assert pool.demonstration_quality(episode_id=agent) == []
    (shown,) = pool.demonstration_quality(episode_id=open_one)
    assert shown["quality"] is None and shown["outcome"] is None
    pool.abort_open_episodes(idle_for_s=0)  # a record comes with any way an episode ends
    assert open_one in pool.episode_scores([open_one])


def test_a_drive_the_reward_scores_at_or_below_zero_is_worth_nothing(pool):
    """The progress factor: an idler (a griefer waiting out the clock) and a drive that spends
    its steps in the proximity penalty score 0 however steady; a faster clean drive outranks a
    slower one; the factor stops at 1."""
    score = {
        name: pool.episode_scores(
            [played(pool, "crowd", outcome, far_steps(8, reward=r))]
        ).popitem()[1]
        for name, outcome, r in [
            ("idler", "timeout", -3.0),
            ("hugger", "arrived", -1.0),
            ("slow", "arrived", BEST_STEP_REWARD / 4),
            ("fast", "arrived", BEST_STEP_REWARD / 2),
            ("beyond", "arrived", 3 * BEST_STEP_REWARD),
        ]
    }
    assert score["idler"] == score["hugger"] == 0.0
    assert 0 < score["slow"] < score["fast"] and score["slow"] == pytest.approx(score["fast"] / 2)
    assert score["beyond"] == pytest.approx(score["fast"] * 2) and score["beyond"] <= 1.0


def test_player_summary_averages_the_records(pool):
    ann, bob = pool.create_player("ann"), pool.create_player("bob")
    a = [played(pool, player_id=ann.id, seed=s) for s in range(2)]
    played(pool, outcome="collided", player_id=bob.id)
    rows = {r["name"]: r for r in pool.player_quality()}
    want = np.mean(list(pool.episode_scores(a).values()))
    assert rows["ann"]["mean_score"] == pytest.approx(want) and rows["ann"]["rated_episodes"] == 2
    assert rows["bob"]["mean_score"] == 0.0
    assert [r["name"] for r in pool.player_quality()] == ["ann", "bob"]  # best first
    assert pool.player_quality(world="corridor") == []


def test_exclude_and_restore_keep_the_data_and_log_who_when_why(pool):
    ann = pool.create_player("ann")
    mine = played(pool, player_id=ann.id)
    other = played(pool, "scripted")
    before = pool.moderation_version()
    entry = pool.exclude("player", ann.id, operator="op-1", reason="drives into walls")
    assert (entry["action"], entry["operator"], entry["reason"]) == (
        "exclude",
        "op-1",
        "drives into walls",
    )
    assert pool.moderation_version() != before
    assert pool.excluded_episodes("cluttered") == [mine]
    pool.exclude("episode", other, operator="op-1", reason="idles")
    assert pool.excluded_episodes("cluttered") == [mine, other]
    assert pool.excluded_episodes("corridor") == []
    with pytest.raises(StateConflict, match="already excluded"):
        pool.exclude("episode", other, operator="op-1", reason="again")
    pool.restore("player", ann.id, operator="op-2", reason="appealed")
    assert pool.excluded_episodes("cluttered") == [other]
    with pytest.raises(StateConflict, match="not excluded"):
        pool.restore("player", ann.id, operator="op-2", reason="twice")
    log = pool.moderation_log()
    assert [(e["target"], e["action"], e["operator"]) for e in log] == [
        ("player", "restore", "op-2"),
        ("episode", "exclude", "op-1"),
        ("player", "exclude", "op-1"),
    ]
    assert [e["id"] for e in pool.moderation_log(target="episode", target_id=other)] == [
        log[1]["id"]
    ]
    assert sum(len(b) for b in pool.read_transitions()) == 20  # nothing left the pool
    shown = {e["episode_id"]: e for e in pool.demonstration_quality()}
    assert shown[other]["excluded"] and not shown[mine]["player_excluded"]


def test_moderation_refuses_what_it_cannot_act_on_and_writes_nothing(pool):
    agent = played(pool, "agent")
    with pytest.raises(UnknownId):
        pool.exclude("player", 999, operator="op", reason="x")
    with pytest.raises(UnknownId):
        pool.restore("episode", 999, operator="op", reason="x")
    with pytest.raises(StateConflict, match="learner's own"):
        pool.exclude("episode", agent, operator="op", reason="x")
    with pytest.raises(StateConflict, match="not excluded"):
        pool.restore("episode", played(pool, "scripted"), operator="op", reason="never")
    with pytest.raises(PoolError, match="reason"):
        pool.exclude("episode", agent, operator="op", reason="   ")
    with pytest.raises(PoolError, match="target"):
        pool.exclude("run", 1, operator="op", reason="x")
    assert pool.moderation_log() == [] and pool.moderation_version() == (0, 0)


def usage(ids, samples, td) -> DemoUsage:
    return DemoUsage(np.array(ids), np.array(samples), np.array(td, dtype=float))


def test_checkpoint_write_back_sums_per_episode_and_credits_per_player(pool):
    ann, bob = pool.create_player("ann"), pool.create_player("bob")
    a1, a2 = played(pool, player_id=ann.id), played(pool, player_id=ann.id, seed=2)
    b1 = played(pool, "scripted", player_id=bob.id)
    nobody = played(pool, "scripted")
    run = pool.create_run("cluttered", "ddpgfd", {})
    first = pool.add_checkpoint(
        run, 100, "/c/1", demo_usage=usage([a1, a2, b1, nobody], [3, 4, 5, 6], [3, 8, 5, 6])
    )
    second = pool.add_checkpoint(run, 200, "/c/2", demo_usage=usage([a1], [2], [1.0]))
    pool.add_checkpoint(run, 300, "/c/3", demo_usage=usage([], [], []))
    credit = pool.run_credit(run)
    assert [(c["checkpoint_id"], c["players"]) for c in credit[:2]] == [
        (first, {ann.id: 7, bob.id: 5}),
        (second, {ann.id: 2}),
    ]
    assert credit[2]["players"] == {}
    learned = {e["episode_id"]: e["learner"] for e in pool.demonstration_quality()}
    assert learned[a1]["samples"] == 5 and learned[a1]["td_error"] == pytest.approx(4 / 5)
    assert learned[a2]["td_error"] == pytest.approx(2.0) and learned[a1]["run_id"] == run
    board = {r.name: r.used_in_training for r in pool.leaderboard("cluttered")}
    assert board == {"ann": 9, "bob": 5}
    stats = pool.player_stats(ann.id)
    assert stats["used_in_training"] == 9 and stats["worlds"]["cluttered"]["used_in_training"] == 9
    assert {r["name"]: r["used_in_training"] for r in pool.player_quality()} == {"ann": 9, "bob": 5}


def test_bad_write_back_is_refused_with_the_checkpoint(pool):
    run = pool.create_run("cluttered", "ddpgfd", {})
    episode = played(pool, "scripted")
    for bad in (
        usage([episode], [0], [1.0]),
        usage([episode, episode], [1, 1], [1.0, 1.0]),
        usage([episode], [1], [float("nan")]),
        usage([episode + 100], [1], [1.0]),
    ):
        with pytest.raises(PoolError):
            pool.add_checkpoint(run, 100, "/c/1", demo_usage=bad)
    assert pool.checkpoints(run) == [] and pool.run_credit(run) == []
