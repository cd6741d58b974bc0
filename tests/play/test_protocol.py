"""The game over a real socket: a whole episode is stored with the right source and outcome,
a closed tab leaves an aborted episode with its steps, the AI drives and hands over."""

from __future__ import annotations

import asyncio
import contextlib
import re
import time
import urllib.request

import numpy as np
import pytest

from app.client.game_client import GameClient, GameRefused, create_player
from app.game.demonstrator import ScriptedDemonstrator
from app.play import protocol
from app.server.pages import WEB_DIR
from tests.server.conftest import SHORT_EPISODE_STEPS
from tests.server.game_server import ended_episodes, running_server, stored_transitions, wait_for


def test_whole_episode_is_stored_with_source_outcome_and_leaderboard(live, player):
    base, app = live

    async def play():
        client = GameClient(base, player["token"])
        welcome = await client.connect()
        end = await client.play_episode(ScriptedDemonstrator())
        await client.close()
        return welcome, end, client

    welcome, end, client = asyncio.run(play())
    assert welcome["player"]["name"] == "tester" and welcome["world"] == "cluttered"
    assert end["outcome"] in ("arrived", "collided", "timeout")
    assert end["source"] == "human"
    assert len(client.records) == end["steps"] <= SHORT_EPISODE_STEPS
    pool = app.state.pool
    episode = pool.recent_episodes(5)[0]
    assert episode["id"] == end["episode_id"]
    assert episode["source"] == "human" and episode["player_id"] == player["id"]
    assert episode["outcome"] == end["outcome"]
    assert episode["steps"] == end["steps"] == stored_transitions(pool, ["human"])
    assert episode["return"] == pytest.approx(end["return"], abs=1e-3)
    assert episode["sim_version"].startswith("pybullet-")
    board = pool.leaderboard("cluttered")
    assert [(r.player_id, r.episodes) for r in board] == [(player["id"], 1)]
    assert end["rank"] == 1 and end["best"] == pytest.approx(end["return"], abs=1e-3)


def test_steps_are_paced_at_the_control_step(live, player):
    base, _ = live

    async def drive():
        client = GameClient(base, player["token"])
        await client.connect()
        started = time.monotonic()
        for _ in range(10):
            await client.step(1.0, 0.0)
        elapsed = time.monotonic() - started
        await client.close()
        return elapsed

    # 10 steps of 0.1 s: the first is immediate, the other nine wait for their slot (the
    # tick loop keeps absolute slots, so one late tick is followed by a quick one). The
    # lower bound is the check (free-running would take ~10 ms); the upper one only says it
    # did not stall.
    assert 0.7 <= asyncio.run(drive()) < 3.0


def test_a_key_pressed_again_after_a_short_release_is_not_caught_up_in_a_burst(live, player):
    """A player tapping keys (release, press again within 0.2 s) found the server taking the
    slots nobody held a key for at once: two steps a few ms apart, 17 steps/s for a tapper."""
    base, _ = live

    async def tap_twice():
        client = GameClient(base, player["token"])
        await client.connect()
        await client.step(1.0, 0.0)
        await client.send({"type": "stop"})
        await asyncio.sleep(0.22)  # a slot passes with no key held, inside max_lag_steps
        first = await client.step(1.0, 0.0)  # skips what arrived before the stop
        first_at = time.monotonic()
        await client.expect("state", timeout=0.5)  # the same input is fresh for 0.3 s
        gap = time.monotonic() - first_at
        await client.close()
        return first, gap

    first, gap = asyncio.run(tap_twice())
    assert first["outcome"] is None and gap >= 0.07


def test_closing_the_tab_mid_episode_leaves_an_aborted_episode_with_its_steps(live, player):
    base, app = live

    async def drive_then_leave():
        client = GameClient(base, player["token"])
        await client.connect()
        for _ in range(5):
            await client.step(0.5, 0.2)
        await client.close()

    asyncio.run(drive_then_leave())
    pool = app.state.pool
    episode = ended_episodes(pool, 1)[0]
    # The last input stays fresh for input_timeout_s (300 ms, three 100 ms ticks): ticks that
    # run before the close is read (a loaded machine; 7 steps were seen in session 29's CI)
    # take up to three more steps, as a held key would.
    assert episode["outcome"] == "aborted" and 5 <= episode["steps"] <= 8
    assert stored_transitions(pool) == episode["steps"]
    assert pool.leaderboard("cluttered") == []


def test_robot_stops_without_fresh_input(live, player):
    base, _ = live

    async def go():
        client = GameClient(base, player["token"])
        await client.connect()
        await client.send_input(1.0, 0.0)  # one input, then silence (a lost connection)
        states = []
        with pytest.raises(TimeoutError):
            while True:
                states.append(await client.expect("state", timeout=0.8))
        await client.close()
        return states

    states = asyncio.run(go())
    # input_timeout_s = 0.3 at 0.1 s per step: the first step plus at most three more.
    assert 1 <= len(states) <= 4


def test_stop_halts_at_once(live, player):
    base, _ = live

    async def go():
        client = GameClient(base, player["token"])
        await client.connect()
        await client.step(1.0, 0.0)
        await client.send({"type": "stop"})
        # The input is still fresh, so a tick that ran before the stop was read may still
        # answer (on a loaded machine the stop can take longer than one 0.1 s tick to be
        # read); after that the world must be silent.
        with contextlib.suppress(TimeoutError):
            await client.expect("state", timeout=0.15)
        with pytest.raises(TimeoutError):
            await client.expect("state", timeout=0.5)
        await client.close()

    asyncio.run(go())


def test_bot_stores_scripted_demonstrations_ranked_as_scripted(live):
    from app.client.bot import play

    base, app = live
    results = asyncio.run(play(base, 2, "cluttered", "bot"))
    assert len(results) == 2 and all(r["source"] == "scripted" for r in results)
    pool = app.state.pool
    wait_for(lambda: pool.episode_counts().get("scripted") == 2)
    assert stored_transitions(pool, ["scripted"]) == sum(r["steps"] for r in results)
    board = pool.leaderboard("cluttered")
    assert [(r.name, r.scripted) for r in board] == [("bot", True)]


class FixedActor:
    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.array([0.6, 0.1], dtype=np.float32)


def test_watch_the_ai_then_take_over(live, player):
    base, app = live
    app.state.actors.best = lambda world: (FixedActor(), "the AI is driving")

    async def go():
        client = GameClient(base, player["token"])
        await client.connect()
        await client.send({"type": "watch_ai"})
        agent_states = [await client.expect("state") for _ in range(4)]
        state = await client.step(0.2, -0.5)  # any input takes the wheel
        human_steps = [state] + [await client.step(0.2, -0.5) for _ in range(2)]
        await client.close()
        return agent_states, human_steps

    agent_states, human_steps = asyncio.run(go())
    assert {s["mode"] for s in agent_states} == {"agent"}
    assert {s["mode"] for s in human_steps} == {"human"}
    pool = app.state.pool
    ended_episodes(pool, 2)
    episodes = {e["source"]: e for e in pool.recent_episodes(5)}
    assert episodes["agent"]["steps"] >= 4 and episodes["human"]["steps"] == 3
    assert episodes["human"]["meta"]["takeover"] is True
    assert episodes["human"]["meta"]["mission"] == episodes["agent"]["meta"]["mission"]
    agent_actions = np.concatenate([b.actions for b in pool.read_transitions(sources=["agent"])])
    assert np.allclose(agent_actions, [0.6, 0.1])


def test_watch_the_ai_without_a_trained_actor_says_so(live, player):
    base, _ = live

    async def go():
        client = GameClient(base, player["token"])
        await client.connect()
        await client.send({"type": "watch_ai"})
        notice = await client.expect("notice")
        await client.close()
        return notice

    assert "no trained actor yet" in asyncio.run(go())["message"]


def test_unknown_token_is_refused(live):
    base, _ = live
    with pytest.raises(GameRefused) as refused:
        asyncio.run(GameClient(base, "not-a-token").connect())
    assert refused.value.code == "unknown_player"


def test_the_player_after_the_last_seat_is_refused_clearly(live):
    base, app = live
    seats = app.state.sessions.max_players
    tokens = [create_player(base, f"p{i}")["token"] for i in range(seats + 1)]

    async def crowd():
        clients = [GameClient(base, token) for token in tokens[:seats]]
        for client in clients:
            await client.connect()
        with pytest.raises(GameRefused) as refused:
            await GameClient(base, tokens[-1]).connect()
        for client in clients:
            await client.close()
        return refused.value

    refused = asyncio.run(crowd())
    assert refused.code == "full" and f"holds {seats} players" in str(refused)


@pytest.mark.slow
def test_watch_the_best_trained_actor(live, player, tmp_path):
    from app.learner.networks import Actor
    from app.learner.policy import model_card, save_actor

    base, app = live
    pool = app.state.pool
    run_id = pool.create_run("cluttered", "ddpgfd", {})
    path = tmp_path / "actor.pt"
    save_actor(
        path,
        Actor(32),
        model_card(hidden=32, world="cluttered", steps=10, run_id=run_id, preset="ddpgfd"),
    )
    good = {"missions": 20, "arrivals": 15, "collisions": 0, "mean_return": 1.0}
    pool.add_checkpoint(run_id, 10, str(path), good)
    worse = {**good, "collisions": 5}  # newer and worse: not the one the AI drives
    pool.add_checkpoint(run_id, 20, str(tmp_path / "missing.pt"), worse)

    async def go():
        client = GameClient(base, player["token"])
        await client.connect()
        await client.send({"type": "watch_ai"})
        notice = await client.expect("notice")
        states = [await client.expect("state") for _ in range(3)]
        await client.close()
        return notice, states

    notice, states = asyncio.run(go())
    assert f"run {run_id}, step 10)" in notice["message"] and notice["mode"] == "agent"
    assert [s["mode"] for s in states] == ["agent"] * 3
    ended_episodes(pool, 1)
    assert pool.episode_counts().get("agent") == 1


def test_an_idle_player_loses_the_seat(tmp_path):
    with running_server(tmp_path, max_players=1, idle_release_s=0.5) as (base, app):
        token = create_player(base, "sleepy")["token"]

        async def go():
            client = GameClient(base, token)
            await client.connect()
            await client.step(1.0, 0.0)
            with pytest.raises(GameRefused) as refused:
                await client.expect("nothing", timeout=5)
            newcomer = GameClient(base, create_player(base, "next")["token"])
            await newcomer.connect()  # the freed seat is available
            await newcomer.close()
            return refused.value

        refused = asyncio.run(go())
        assert refused.code == "idle" and "without input" in str(refused)
        assert ended_episodes(app.state.pool, 1)[0]["outcome"] == "aborted"


def test_the_game_page_takes_its_close_codes_from_the_protocol(live):
    base, _ = live
    with urllib.request.urlopen(base + "/game-assets/protocol.js") as response:
        script = response.read().decode()
    for code in protocol.Close:
        assert f"{code.name}: {code.value}" in script
    assert "/game-assets/protocol.js" in (WEB_DIR / "game.html").read_text()
    game_js = (WEB_DIR / "game.js").read_text()
    assert "CLOSE.UNKNOWN_PLAYER" in game_js
    assert not re.search(r"\b(1008|1013|44\d\d)\b", game_js), "a close code spelled in game.js"
