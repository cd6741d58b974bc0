"""Small hand-made worlds with known geometry for the game tests."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from app.game.config import EnvConfig
from app.game.env import NavEnv
from app.game.worlds import World, parse_world

WALL_AHEAD = 1.0
"""Distance (m) from the start pose to the face of the wall in the ``wall`` world."""
WALL_THICKNESS = 0.2


def world_data(**overrides: Any) -> dict[str, Any]:
    """An empty 20 m plane; start pinned at the origin facing +x, goal 5 m behind it."""
    data: dict[str, Any] = {
        "name": "test-plane",
        "bounds": {"x": [-10.0, 10.0], "y": [-10.0, 10.0]},
        "obstacles": [],
        "walls": [],
        "start": {
            "regions": [{"x": [0.0, 0.0], "y": [0.0, 0.0]}],
            "yaw": [0.0, 0.0],
            "clearance": 0.3,
        },
        "goal": {"regions": [{"x": [-5.0, -5.0], "y": [0.0, 0.0]}], "clearance": 0.5},
        "start_goal_distance": [1.0, 10.0],
    }
    data.update(copy.deepcopy(overrides))
    return data


def wall_world() -> World:
    """The plane with an 8 m wide wall whose face is WALL_AHEAD in front of the start."""
    wall = {"size": [WALL_THICKNESS, 8.0, 1.0], "position": [WALL_AHEAD + WALL_THICKNESS / 2, 0.0]}
    return parse_world(world_data(name="test-wall", walls=[wall]))


def quiet_config(**fields: Any) -> EnvConfig:
    """Default rules without laser noise, so geometry can be checked exactly."""
    return EnvConfig(**fields).with_noise(False)


@pytest.fixture
def make_env():
    envs: list[NavEnv] = []

    def make(world: World | str = "cluttered", config: EnvConfig | None = None) -> NavEnv:
        env = NavEnv(world, config or quiet_config())
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()
