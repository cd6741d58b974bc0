"""Players that drive through the real websocket for a while, and the check that every step
they played is in the pool, in order, with no gap."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from app.client.game_client import GameClient

DRAIN_S = 1.0
"""After the last input: long enough for the server's last states to arrive."""


async def drive(
    client: GameClient,
    seconds: float,
    notices: list[str],
    until_notice: str | None = None,
    longest_s: float = 0.0,
) -> None:
    """Hold keys for ``seconds`` (new missions as episodes end), and on until this client has
    been sent ``until_notice`` (at most ``longest_s`` in all), then keep listening until the
    robot has stopped, so ``client.states`` counts every step the server took."""
    over = asyncio.Event()
    mine: list[str] = []

    async def listen() -> None:
        while True:
            message = await client.recv(timeout=120)
            if message["type"] == "state" and message["outcome"] is not None:
                over.set()
            elif message["type"] == "notice" and "code" in message:
                notices.append(message["code"])
                mine.append(message["code"])

    def driving() -> bool:
        now = time.monotonic()
        waiting = until_notice is not None and until_notice not in mine
        return now < stop or (waiting and now < start + longest_s)

    listener = asyncio.create_task(listen())
    start = time.monotonic()
    stop = start + seconds
    try:
        while driving():
            if over.is_set():
                over.clear()
                await client.send({"type": "new_mission"})
            else:
                await client.send_input(0.7, 0.4)
            await asyncio.sleep(0.1)
        await asyncio.sleep(DRAIN_S)
    finally:
        listener.cancel()
        await asyncio.gather(listener, return_exceptions=True)
        await client.close()


def assert_stored_in_order(pool) -> int:
    """Every episode's stored steps are contiguous (``next_obs[i] == obs[i+1]``), their
    number is the episode's count, and no episode is left open; returns all steps."""
    batches = list(pool.read_transitions())
    episode_ids = np.concatenate([b.episode_ids for b in batches]) if batches else []
    obs = np.concatenate([b.obs for b in batches]) if batches else []
    next_obs = np.concatenate([b.next_obs for b in batches]) if batches else []
    for episode in {int(e) for e in episode_ids}:
        mine = np.flatnonzero(episode_ids == episode)
        np.testing.assert_array_equal(next_obs[mine[:-1]], obs[mine[1:]])
        record = pool.get_episode(episode)
        assert record["steps"] == len(mine) and record["outcome"] is not None, record
    return len(episode_ids)
