"""Played steps outlive a database that does not take writes: SQLite's write lock held by
another process for 20 s (five times the server's busy timeout, shortened from the default
60 s so that the test does not take minutes), the PostgreSQL connection cut for 15 s (three
times the connect timeout; a TCP proxy of the test's own, the machine's server is never
stopped), and a server killed with -9 while its steps are queued. Afterwards every step
played is stored, in order, with no gap."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import urllib.request

import numpy as np
import pytest
from sqlalchemy.engine import make_url

from app.client.game_client import GameClient, create_player
from app.game.config import EnvConfig
from app.play.config import PlayConfig
from app.play.step_journal import (
    AppendSteps,
    EndEpisode,
    StartEpisode,
    encode,
    spill_dir,
)
from app.play.step_writer import replay_spills
from app.storage.pool import Pool
from tests.server.driving import assert_stored_in_order, drive
from tests.server.game_server import free_port, running_server, server_process, wait_for
from tests.server.tcp_proxy import TcpProxy
from tests.storage.helpers import make_steps, sqlite_write_lock

PLAYERS = 5
EPISODE_STEPS = 40
SHORT = EnvConfig(max_steps=EPISODE_STEPS)


def _health(base: str) -> dict:
    with urllib.request.urlopen(base + "/api/health", timeout=10) as response:
        return json.loads(response.read())


async def _play_through_outage(base, app, tokens, outage) -> tuple[int, list[str], dict]:
    """Drive every player from 2 s before ``outage`` (an async context manager) until 10 s
    after it; returns the steps the players saw, the notices and a health answer from
    the middle of the outage."""
    clients = [GameClient(base, token) for token in tokens]
    for client in clients:
        await client.connect()
    notices: list[str] = []
    seen: dict = {}

    async def break_it() -> None:
        await asyncio.sleep(2)
        async with outage() as seconds:
            await asyncio.sleep(min(10, seconds / 2))
            seen.update(await asyncio.to_thread(_health, base))
            await asyncio.sleep(seconds - min(10, seconds / 2))

    # the queue is stored, and the HUD says so, after it: the players drive on until they are
    # told (a busy 2-core machine took more than 10 s after a 15 s PostgreSQL cut, session 29)
    duration = outage.seconds + 12
    await asyncio.gather(
        break_it(),
        *(drive(c, duration, notices, "storage_ok", duration + 30) for c in clients),
    )
    writer = app.state.sessions.writer
    wait_for(lambda: writer.backlog().queued_steps == 0, timeout=60)
    return sum(c.states for c in clients), notices, seen


def _check(pool, played: int, notices: list[str], health: dict) -> None:
    wait_for(lambda: not [e for e in pool.recent_episodes(500) if e["outcome"] is None], 30)
    assert assert_stored_in_order(pool) == played
    assert health["status"] == "degraded" and health["reason"], health
    assert "storage_delayed" in notices and "storage_ok" in notices


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_sqlite_write_lock_held_past_the_busy_timeout_loses_no_step(tmp_path):
    db = tmp_path / "navcoach.db"

    class Locked:
        seconds = 20

        def __init__(self):
            self._lock = sqlite_write_lock(db)

        async def __aenter__(self):
            self._lock.__enter__()
            return self.seconds

        async def __aexit__(self, *exc):
            self._lock.__exit__(None, None, None)

    busy_ms = 4_000  # writes fail and queue 4 s into the lock, as they would after 60 s
    with running_server(
        tmp_path, max_players=8, env_config=SHORT, sqlite_busy_timeout_ms=busy_ms
    ) as (base, app):
        tokens = [create_player(base, f"p{i}")["token"] for i in range(PLAYERS)]
        played, notices, health = asyncio.run(_play_through_outage(base, app, tokens, Locked))
        assert played > PLAYERS * 10 * (Locked.seconds - 5)  # about 10 steps a second each
        _check(app.state.pool, played, notices, health)


@pytest.mark.slow
@pytest.mark.postgres
@pytest.mark.timeout(300)
def test_postgres_connection_cut_15_s_loses_no_step(tmp_path, pg_url):
    url = make_url(pg_url)
    proxy = TcpProxy((url.host, url.port or 5432))
    proxied = url.set(host="127.0.0.1", port=proxy.port).render_as_string(hide_password=False)

    class Cut:
        seconds = 15

        async def __aenter__(self):
            proxy.cut()
            return self.seconds

        async def __aexit__(self, *exc):
            proxy.restore()

    try:
        with running_server(tmp_path, max_players=8, database_url=proxied, env_config=SHORT) as (
            base,
            app,
        ):
            tokens = [create_player(base, f"p{i}")["token"] for i in range(PLAYERS)]
            played, notices, health = asyncio.run(_play_through_outage(base, app, tokens, Cut))
            assert played > PLAYERS * 10 * (Cut.seconds - 5)
            assert "cannot write" in health["reason"]
            direct = Pool.from_url(pg_url)
            try:
                _check(direct, played, notices, health)
            finally:
                direct.close()
    finally:
        proxy.cut()


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_kill_9_with_steps_queued_then_restart_stores_them(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    db = data / "navcoach.db"
    port = free_port()

    async def play(base: str, token: str) -> None:
        client = GameClient(base, token)
        await client.connect()
        await drive(client, 12, [])

    with server_process(data, port) as (base, process):
        tokens = [create_player(base, f"k{i}")["token"] for i in range(2)]
        with sqlite_write_lock(db):

            async def both() -> None:
                await asyncio.gather(*(play(base, t) for t in tokens), return_exceptions=True)

            async def kill_when_queued() -> dict:
                await asyncio.sleep(11)  # more than one 50-step batch per player is queued
                with urllib.request.urlopen(base + "/api/game/capacity", timeout=10) as r:
                    writer = json.loads(r.read())["writer"]
                os.kill(process.pid, signal.SIGKILL)
                return writer

            async def run() -> dict:
                results = await asyncio.gather(both(), kill_when_queued())
                return results[1]

            writer = asyncio.run(run())
            process.wait(timeout=30)
        assert writer["queued_steps"] >= 100 and writer["stored"] == 0, writer
    leftovers = list(spill_dir(data).glob("*.jsonl"))
    assert leftovers, "the killed server left its spill file"

    with server_process(data, free_port()):
        pool = Pool.from_url(f"sqlite:///{db}")
        try:
            stored = assert_stored_in_order(pool)
            assert stored >= writer["submitted"]
            # every episode is closed: the replay ended the unfinished ones as aborted (one a
            # player had ended before the kill, e.g. by a collision, keeps its outcome)
            outcomes = [e["outcome"] for e in pool.recent_episodes(100)]
            assert "aborted" in outcomes and None not in outcomes, outcomes
        finally:
            pool.close()
        assert not [p for p in leftovers if p.exists()]


def _orphan(spill, writes) -> None:
    spill.mkdir(parents=True, exist_ok=True)
    (spill / "gone-1-abc.jsonl").write_bytes(b"".join(encode(w) for w in writes))


def _batch(key: str, first: int, n: int) -> AppendSteps:
    steps = make_steps(n, seed=first)
    return AppendSteps(key, first, **steps)


def test_a_spill_with_a_lost_batch_ends_its_episode_truncated(tmp_path, sqlite_url):
    pool = Pool.from_url(sqlite_url)
    pool.upgrade()
    player = pool.create_player("gap")
    start = StartEpisode("k" * 32, "human", "cluttered", 1, player.id, "s", "l", None)
    whole = StartEpisode("w" * 32, "human", "cluttered", 2, player.id, "s", "l", None)
    spill = spill_dir(tmp_path)
    _orphan(
        spill,
        [
            start,
            _batch(start.key, 0, 5),
            _batch(start.key, 10, 5),  # steps 5..9 never reached the file
            EndEpisode(start.key, "timeout"),
            whole,
            _batch(whole.key, 0, 3),
            _batch(whole.key, 0, 3),  # replayed twice: stored once
        ],
    )
    replay_spills(pool, spill, PlayConfig())
    cut, complete = (pool.get_episode(pool.episode_by_key(k)) for k in (start.key, whole.key))
    assert (cut["outcome"], cut["steps"]) == ("truncated", 5)
    assert (complete["outcome"], complete["steps"]) == ("aborted", 3)
    flags = np.concatenate([b.truncated for b in pool.read_transitions()])
    assert flags.tolist() == [False] * 4 + [True] + [False] * 3
    assert not list(spill.glob("*.jsonl"))
    pool.close()
