"""No one hogs the server: one token gets at most its share of games, joins and new players
per address are rate-limited (429 with Retry-After), and a steady sender above the message
rate keeps getting states at the server's 10 Hz."""

from __future__ import annotations

import asyncio
import socket
import time
import urllib.error

import pytest
import websockets

from app.client.game_client import GameClient, GameRefused, create_player

ATTEMPTS = 41


@pytest.fixture
def episode_steps() -> int:
    return 300  # no episode ends inside these tests


async def _attempt(base: str, token: str):
    """One join: the client when granted, else the refusal ('too_many_games', '429')."""
    client = GameClient(base, token)
    try:
        await client.connect()
    except GameRefused as exc:
        return exc.code
    except websockets.exceptions.InvalidStatus as exc:
        assert int(exc.response.headers["Retry-After"]) >= 1
        return str(exc.response.status_code)
    return client


def test_one_token_gets_its_share_and_another_player_still_gets_a_seat(live):
    base, app = live
    token = create_player(base, "hog")["token"]
    port = int(base.rsplit(":", 1)[1])

    async def go():
        results = await asyncio.gather(*(_attempt(base, token) for _ in range(ATTEMPTS)))
        granted = [r for r in results if isinstance(r, GameClient)]
        refusals = {r for r in results if not isinstance(r, GameClient)}
        # Another address (all of 127/8 is loopback): its own join allowance.
        other = GameClient(base, create_player(base, "next")["token"])
        sock = socket.create_connection(("127.0.0.1", port), source_address=("127.0.0.2", 0))
        welcome = await other.connect(sock=sock)
        for client in [*granted, other]:
            await client.close()
        return granted, refusals, welcome

    granted, refusals, welcome = asyncio.run(go())
    assert len(granted) == app.state.settings.max_sessions_per_player == 2
    assert refusals == {"too_many_games", "429"}  # past 30 joins a minute: rate-limited
    assert welcome["type"] == "welcome"


def test_creating_players_is_rate_limited_per_address(live):
    base, app = live
    allowed = app.state.settings.players_per_minute
    for i in range(allowed):
        create_player(base, f"p{i}")
    with pytest.raises(urllib.error.HTTPError) as refused:
        create_player(base, "one too many")
    assert refused.value.code == 429
    assert 1 <= int(refused.value.headers["Retry-After"]) <= 60 / allowed + 1


def test_a_steady_25_per_second_sender_keeps_getting_states(live, player):
    """Up to two 6-second windows, each on a fresh connection: a gate that starves a steady
    sender (a one-second window's gap after each burst halts the robot) fails every window,
    where one stall of this 2-core machine's CPU in one window does not fail the test (in
    session 23 a loaded CI run once got 39 states in 6.1 s, and the file then passed 3 of 3
    alone)."""
    base, _ = live

    async def window() -> tuple[int, float]:
        client = GameClient(base, player["token"])
        await client.connect()
        states = 0

        async def listen():
            nonlocal states
            while True:
                if (await client.recv())["type"] == "state":
                    states += 1

        listener = asyncio.create_task(listen())
        await asyncio.sleep(0)
        started = time.monotonic()
        for _ in range(25 * 6):  # 6 s at 25 messages a second
            await client.send_input(0.5, 0.2)
            await asyncio.sleep(0.04)
        elapsed = time.monotonic() - started
        assert not listener.done(), listener.exception()
        listener.cancel()
        await client.close()
        return states, elapsed

    seen = []
    for _ in range(2):
        states, elapsed = asyncio.run(window())
        seen.append(f"{states} states in {elapsed:.1f} s")
        if states >= 0.9 * 10 * elapsed:
            break
    else:
        pytest.fail("a steady sender got too few states: " + "; ".join(seen))
