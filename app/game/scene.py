"""The world and one moment of an episode as plain data for drawing (no pybullet): the game
draws the live env with it, a replay draws stored steps with the same functions."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from app.game import layout
from app.game.config import EnvConfig, LaserConfig
from app.game.laser import Laser
from app.game.worlds import World


@functools.cache
def beam_angles(laser: LaserConfig) -> np.ndarray:
    """The beams' angles in the robot frame (radians), as the simulated laser casts them."""
    angles = Laser(laser).angles
    angles.flags.writeable = False
    return angles


def scene_static(world: World, config: EnvConfig) -> dict[str, Any]:
    """The world, the robot's size, the laser's beam angles and the reward's distances."""
    robot, laser = config.robot, config.laser
    scene = world.to_dict()
    scene["world"] = scene.pop("name")
    scene["robot"] = {
        "footprint": [robot.footprint_length, robot.footprint_width],
        "wheel_radius": robot.wheel_radius,
        "wheel_separation": robot.wheel_separation,
        "sensor_height": laser.sensor_height,
    }
    scene["laser"] = {
        "n_beams": laser.n_beams,
        "angles": beam_angles(laser).tolist(),
        "range_min": laser.range_min,
        "range_max": laser.range_max,
    }
    scene["danger"] = {
        "collision_distance": config.reward.collision_distance,
        "proximity_distance": config.reward.proximity_distance,
        "goal_radius": config.reward.goal_radius,
    }
    return scene


def scene_state(
    config: EnvConfig,
    *,
    pose: tuple[float, float, float],
    goal: tuple[float, float] | None,
    step: int,
    ranges: np.ndarray,
    hit: np.ndarray,
) -> dict[str, Any]:
    """Robot pose, goal and a laser scan (``ranges`` in metres, beam order of ``Laser``).
    Each beam's ``band`` says how near its obstacle is: 0 inside the collision distance,
    1 inside the proximity distance, 2 within half the range, 3 farther (the view colours
    the fan by it; computed here, in the world's process, not in the server's)."""
    x, y, yaw = pose
    reward = config.reward
    edges = (reward.collision_distance, reward.proximity_distance, config.laser.range_max / 2)
    angles = beam_angles(config.laser) + yaw
    z = config.laser.sensor_height
    ends = np.stack([x + ranges * np.cos(angles), y + ranges * np.sin(angles)], axis=1)
    return {
        "pose": [x, y, yaw],
        "goal": list(goal) if goal else None,
        "goal_radius": config.reward.goal_radius,
        "step": step,
        "rays": {
            "origin": [[x, y, z]] * layout.N_BEAMS,
            "end": [[float(ex), float(ey), z] for ex, ey in ends],
            "hit": np.asarray(hit, bool).tolist(),
            "band": np.searchsorted(edges, ranges, side="right").tolist(),
        },
    }
