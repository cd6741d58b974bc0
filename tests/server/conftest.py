"""Fixtures for the game-server tests: a live server with short episodes, and players."""

from __future__ import annotations

import pytest

from app.game.config import EnvConfig
from app.server.game_client import create_player
from tests.server.game_server import running_server

SHORT_EPISODE_STEPS = 25
"""Episodes in these tests time out after 2.5 s of play, so a whole one fits in a test."""


def short_env(world: str):
    from app.game.env import NavEnv

    return NavEnv(world, EnvConfig(max_steps=SHORT_EPISODE_STEPS))


@pytest.fixture
def live(tmp_path, monkeypatch):
    """(base_url, app) of a running server whose worlds end after SHORT_EPISODE_STEPS."""
    monkeypatch.setattr("app.server.routes.game._make_env", short_env)
    with running_server(tmp_path, max_players=3) as running:
        yield running


@pytest.fixture
def player(live):
    base, _ = live
    return create_player(base, "tester")
