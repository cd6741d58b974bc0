"""Builds the FastAPI application; nothing else happens here.

Each resource has its own router module under ``app/server/routes/``. A route module exposes
``router`` and may expose ``async def startup(app)`` / ``async def shutdown(app)`` for the
state it owns (the game sessions, the learner supervisor, ...); they run in list order on
start and in reverse order on stop. Routes reach that state only through ``deps.py``.
"""

from __future__ import annotations

import importlib
from contextlib import asynccontextmanager

from fastapi import FastAPI

from app import __version__
from app.play.config import PlayConfig
from app.server import errors, request_limits
from app.settings import Settings

ROUTE_MODULES = [
    "app.server.routes.health",
    "app.server.routes.players",
    "app.server.routes.game",
    "app.server.routes.replays",
    "app.server.routes.operator",
    "app.server.routes.runs",
    "app.server.routes.presets",
    "app.server.routes.models",
    "app.server.routes.leaderboard",
    "app.server.routes.pool_stats",
    "app.server.routes.quality",
    "app.server.routes.moderation",
    "app.server.routes.dashboard",
    "app.server.routes.api_docs",
]


STALE_EPISODE_S = 600.0
"""An open episode without a step for this long belongs to no live game."""


def create_app(settings: Settings | None = None, play: PlayConfig | None = None) -> FastAPI:
    """The application for ``settings`` (default: from the environment); ``play`` sets the
    game's pacing, limits and episode rules (default ``PlayConfig()``; tests shorten them)."""
    settings = settings or Settings.from_env()
    modules = [importlib.import_module(name) for name in ROUTE_MODULES]

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        from app.play.step_journal import spill_dir
        from app.play.step_writer import replay_spills
        from app.storage.base import PoolConfig
        from app.storage.engine import EngineConfig
        from app.storage.pool import Pool

        settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = EngineConfig(sqlite_busy_timeout_ms=settings.sqlite_busy_timeout_ms)
        app.state.pool = Pool(settings.database_url, config=PoolConfig(engine=engine))
        app.state.pool.upgrade()
        # Steps a killed server had queued are stored before its open episodes are closed.
        replay_spills(app.state.pool, spill_dir(settings.data_dir), app.state.play)
        # Alone on a SQLite file every open episode is a leftover of a dead process; on a
        # shared PostgreSQL pool another server may be mid-game, so only stale ones go.
        shared = not settings.database_url.startswith("sqlite")
        app.state.pool.abort_open_episodes(STALE_EPISODE_S if shared else None)
        started = []
        try:
            for module in modules:
                if hasattr(module, "startup"):
                    await module.startup(app)
                started.append(module)
            yield
        finally:
            for module in reversed(started):
                if hasattr(module, "shutdown"):
                    await module.shutdown(app)
            app.state.pool.close()

    # /docs comes from routes.api_docs: FastAPI's own page loads Swagger UI from a CDN.
    app = FastAPI(
        title="navcoach", version=__version__, lifespan=lifespan, docs_url=None, redoc_url=None
    )
    app.state.settings = settings
    app.state.play = play or PlayConfig()
    errors.install(app)
    request_limits.install(app, settings.max_body_bytes)
    for module in modules:
        app.include_router(module.router)
    return app
