"""A real navcoach server (uvicorn in a thread, free loopback port) for the game tests."""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from pathlib import Path

import uvicorn

from app.game.config import EnvConfig
from app.launch import ServedChild, free_port
from app.play.config import PlayConfig
from app.server.main import create_app
from app.settings import Settings, env_name

START_TIMEOUT_S = 30.0


@contextmanager
def running_server(
    data_dir: Path,
    *,
    max_players: int = 8,
    database_url: str | None = None,
    world_processes: int = 0,
    operator_token: str = "test-operator-token",
    players_per_minute: int = 20,
    joins_per_minute: int = 30,
    env_config: EnvConfig | None = None,
    bot_drivers: str = "open",
    sqlite_busy_timeout_ms: int = 60_000,
    **game: object,
):
    """Yields (base_url, app) while the server runs; shuts it down (lifespan included).
    Worlds run inside the server process unless ``world_processes`` asks for workers;
    ``env_config`` sets the worlds' episode rules and ``game`` other ``PlayConfig`` fields."""
    settings = Settings(
        data_dir=data_dir,
        database_url=database_url or f"sqlite:///{data_dir / 'navcoach.db'}",
        operator_token=operator_token,
        max_players=max_players,
        players_per_minute=players_per_minute,
        joins_per_minute=joins_per_minute,
        bot_drivers=bot_drivers,
        sqlite_busy_timeout_ms=sqlite_busy_timeout_ms,
    )
    play = PlayConfig(env=env_config or EnvConfig(), world_processes=world_processes, **game)
    app = create_app(settings, play)
    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", ws_max_size=2**20)
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + START_TIMEOUT_S
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the test server did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}", app
    finally:
        server.should_exit = True
        thread.join(timeout=15)


def wait_for(predicate, timeout: float = 10.0):
    """Poll until ``predicate()`` is truthy (stored steps arrive from the writer thread)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError("condition not met in time")


def stored_transitions(pool, sources=None) -> int:
    return sum(len(batch.ids) for batch in pool.read_transitions(sources=sources))


def ended_episodes(pool, n: int) -> list[dict]:
    """Wait until ``n`` episodes are closed; returns them, newest first."""

    def ended() -> list[dict] | None:
        episodes = [e for e in pool.recent_episodes(50) if e["outcome"]]
        return episodes if len(episodes) >= n else None

    return wait_for(ended)


ROOT = Path(__file__).resolve().parents[2]


@contextmanager
def server_process(data_dir: Path, port: int):
    """``navcoach serve`` as its own OS process (to kill it, or to measure its memory);
    yields (base_url, Popen). Its log goes to ``data_dir/../server-<port>.log``."""
    settings = Settings.from_env(
        {env_name("data_dir"): str(data_dir), env_name("operator_token"): "test-operator-token"}
    )
    log = data_dir.parent / f"server-{port}.log"
    with ServedChild(settings, log, port=port, cwd=ROOT) as child:
        yield child.url, child.proc
