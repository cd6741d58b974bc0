"""The laser against known geometry."""

import math

import numpy as np

from app.game import layout
from app.game.worlds import parse_world
from tests.game.conftest import WALL_AHEAD, quiet_config, wall_world, world_data

TOLERANCE = 0.01
"""The issue's bound: a wall 1.0 m ahead reads 1.0 m within 1 cm."""


def test_wall_one_metre_ahead(make_env):
    env = make_env(wall_world())
    obs, info = env.reset(seed=0)
    assert info["pose"][:2] == (0.0, 0.0)
    ranges = obs[layout.LASER] * env.config.laser.range_max
    angles = np.deg2rad(np.linspace(-90, 90, 24))
    # the two beams nearest straight ahead (+-3.9 deg) read the wall at 1.0 m
    middle = ranges[11:13]
    assert np.all(np.abs(middle * np.cos(angles[11:13]) - WALL_AHEAD) < TOLERANCE)
    assert np.all(np.abs(middle - WALL_AHEAD) < TOLERANCE)
    # every beam that can reach the flat wall reads 1.0 / cos(angle)
    reach = np.abs(angles) < math.acos(WALL_AHEAD / env.config.laser.range_max) - 0.05
    expected = WALL_AHEAD / np.cos(angles[reach])
    assert np.all(np.abs(ranges[reach] - expected) < TOLERANCE)
    # beams pointing sideways miss the wall and read the maximum
    assert np.all(obs[layout.LASER][np.abs(angles) > math.radians(80)] == 1.0)
    assert env.scene_state()["rays"]["hit"][11] is True


def test_nothing_in_range_reads_maximum(make_env):
    env = make_env(parse_world(world_data()))
    obs, info = env.reset(seed=0)
    assert np.all(obs[layout.LASER] == 1.0)
    assert info["min_range"] == env.config.laser.range_max
    assert not any(env.scene_state()["rays"]["hit"])


def test_noise_is_gaussian_and_stays_in_range(make_env):
    config = quiet_config().with_noise(True)
    env = make_env(wall_world(), config)
    readings = np.array([env.reset(seed=s)[0][11] * 3.5 for s in range(200)])
    assert 0.005 < readings.std() < 0.015  # sigma 0.01
    assert abs(readings.mean() - WALL_AHEAD / math.cos(math.radians(90 / 23))) < 0.003
    empty = make_env(parse_world(world_data()), config)
    assert np.all(empty.reset(seed=1)[0][layout.LASER] <= 1.0)
