"""``navcoach crowd`` against a real server over real sockets: every persona's steps are
stored as ``crowd`` with the persona in the episode's meta, exactly as many as were played,
never on the leaderboard; a quitter leaves aborted missions and comes back."""

from __future__ import annotations

import asyncio

from app.cli import main
from app.client.crowd import CrowdProgress, play_crowd, play_player
from app.client.personas import PERSONAS, Quitter
from app.game.config import EnvConfig
from tests.server.conftest import SHORT_EPISODE_STEPS
from tests.server.game_server import running_server, wait_for


def crowd_episodes(pool, n: int) -> list[dict]:
    def closed() -> list[dict] | None:
        found = [e for e in pool.recent_episodes(100) if e["source"] == "crowd" and e["outcome"]]
        return found if len(found) >= n else None

    return wait_for(closed)


def test_every_persona_is_stored_as_crowd_with_its_persona_and_never_ranked(crowd_live):
    base, app = crowd_live
    mix = dict.fromkeys(PERSONAS, 1 / len(PERSONAS))
    run = asyncio.run(play_crowd(base, mix, len(PERSONAS), 1, seed=4, progress_s=1.0))
    assert [p.error for p in run.players] == [None] * len(PERSONAS)
    assert sorted(p.persona for p in run.players) == sorted(PERSONAS)
    assert run.steps > 0 and run.stored == run.steps
    pool = app.state.pool
    episodes = crowd_episodes(pool, len(PERSONAS))
    assert sorted(e["meta"]["persona"] for e in episodes) == sorted(PERSONAS)
    by_name = {e["player_name"]: e for e in episodes}
    for player in run.players:
        episode = by_name[f"crowd-{player.persona}-{player.index}"]
        assert episode["meta"]["persona"] == player.persona
        assert episode["steps"] == player.steps and [episode["outcome"]] == player.outcomes
    assert pool.leaderboard("cluttered") == []
    demos = list(pool.read_transitions(sources=["crowd"]))
    assert sum(len(b.ids) for b in demos) == run.steps and all(b.is_demo.all() for b in demos)
    assert run.rates()  # measured (the 10 steps/s target is navcoach bench crowd's, not a test's)


def test_a_quitter_leaves_mid_mission_and_comes_back_for_the_next(live):
    base, app = live
    quitter = Quitter(quit_chance=1.0, quit_after_steps=(5, 8))
    result = asyncio.run(
        play_player(base, 0, quitter, 7, world="cluttered", missions=2, progress=CrowdProgress())
    )
    assert result.error is None and result.outcomes == ["quit", "quit"]
    episodes = crowd_episodes(app.state.pool, 2)
    assert [e["outcome"] for e in episodes] == ["aborted", "aborted"]
    # it looks at the step count when it decides, once per reaction time (at most 0.5 s,
    # 5 steps), and a step under way may still land: 5 to 8 + 6 steps
    assert all(5 <= e["steps"] <= 14 for e in episodes), [e["steps"] for e in episodes]
    assert sum(e["steps"] for e in episodes) == result.steps


def test_a_step_budget_ends_the_recording_mid_mission_near_the_budget(tmp_path):
    """Players leave mid-mission once the crowd has played its budget: a recording holds
    what was asked for, plus at most one reaction time and a key release per player."""
    budget, players = 60, 2
    with running_server(tmp_path, max_players=players, env_config=EnvConfig(max_steps=400)) as (
        base,
        app,
    ):
        run = asyncio.run(
            play_crowd(base, {"expert": 1.0}, players, 100, steps=budget, progress_s=1.0)
        )
        assert [p.error for p in run.players] == [None] * players
        assert budget <= run.steps <= budget + players * 10, run.steps
        assert run.stored == run.steps
        assert all(p.outcomes[-1] == "quit" for p in run.players)
        episodes = crowd_episodes(app.state.pool, players)
        assert "aborted" in {e["outcome"] for e in episodes}


def test_the_progress_line_counts_towards_the_budget_when_there_is_one():
    progress = CrowdProgress(steps=1200, budget=30_000)
    progress.outcomes["arrived"] += 2
    assert "10 players, 1200/30000 steps" in progress.line(10, 100_000)
    assert "missions 2: arrived 2" in progress.line(10, 100_000)
    assert "missions 2/20: arrived 2" in CrowdProgress(outcomes=progress.outcomes).line(10, 20)


def test_the_command_plays_and_checks_the_pool_and_needs_the_token_where_asked(tmp_path, capsys):
    with running_server(
        tmp_path,
        max_players=4,
        bot_drivers="operator",
        env_config=EnvConfig(max_steps=SHORT_EPISODE_STEPS),
    ) as (base, _):
        argv = ["crowd", "--url", base, "--players", "2", "--mix", "expert=0.5,reckless=0.5"]
        assert main([*argv, "--bot-token", "test-operator-token"]) == 0
        out = capsys.readouterr().out
        assert "| expert | 1 | 1 |" in out and "| reckless | 1 | 1 |" in out
        assert "(equal)" in out
        assert main(argv) == 1  # refused: a bot without the operator token
        assert "bot_driver" in capsys.readouterr().out
