"""The synthetic keyboard sends what web/game.js sends: its key table, and over a real socket
held keys drive at 10 steps/s through the 100 ms repeat, and a release stops the robot."""

from __future__ import annotations

import asyncio
import re
from pathlib import Path

import numpy as np
import pytest

from app.client.game_client import GameClient
from app.client.keyboard import CREEP, RESEND_S, Keyboard, key_action
from tests.server.game_server import ended_episodes

GAME_JS = Path(__file__).resolve().parents[2] / "web" / "game.js"


def test_the_constants_are_the_pages():
    page = GAME_JS.read_text()
    assert float(re.search(r"const CREEP = ([\d.]+);", page).group(1)) == CREEP
    assert int(re.search(r"const RESEND_MS = (\d+);", page).group(1)) / 1000 == RESEND_S


@pytest.mark.parametrize(
    "held, action",
    [
        ((), (0.0, 0.0)),
        (("up",), (1.0, 0.0)),
        (("down",), (CREEP, 0.0)),
        (("up", "down"), (1.0, 0.0)),  # up wins, as in action()
        (("left",), (0.0, 1.0)),
        (("right", "down"), (CREEP, -1.0)),
        (("left", "right", "up"), (1.0, 0.0)),  # both turns cancel
    ],
)
def test_key_action_is_the_pages_action(held, action):
    assert key_action(held) == action


def test_an_unknown_key_is_refused():
    with pytest.raises(ValueError, match="unknown key 'jump'"):
        asyncio.run(Keyboard(None).press("jump", True))


async def drain(client: GameClient) -> None:
    while True:
        await client.recv(timeout=5.0)


def test_held_keys_repeat_every_100_ms_and_a_release_stops_the_robot(live, player):
    base, app = live

    async def drive() -> tuple[int, int]:
        client = GameClient(base, player["token"])
        await client.connect()
        reader = asyncio.create_task(drain(client))  # counts the states as they come
        async with Keyboard(client) as keys:
            await keys.hold({"up", "left"})
            await asyncio.sleep(1.0)  # no key event: only the repeat keeps the input fresh
            await keys.release_all()
            held = client.states
            await asyncio.sleep(0.6)
        after = client.states
        reader.cancel()
        await client.close()
        return held, after

    held, after = asyncio.run(drive())
    # 1 s of held keys at one step per 0.1 s; without the repeat the server halts after 0.3 s
    assert 8 <= held <= 12
    assert after - held <= 1  # one step may already be on its way when the stop is sent
    episode = ended_episodes(app.state.pool, 1)[0]
    (steps,) = app.state.pool.read_transitions(sources=["human"])
    assert episode["steps"] == after == len(steps.ids)
    # two key events (left, then up: sorted), so the first step may have only the first;
    # the release is two events too (left, then up), so a step taken between them is (1, 0)
    np.testing.assert_allclose(steps.actions[1:-1], [[1.0, 1.0]] * (len(steps.ids) - 2))
    assert steps.actions[0].tolist() in ([0.0, 1.0], [1.0, 1.0])
    assert steps.actions[-1].tolist() in ([1.0, 1.0], [1.0, 0.0])
