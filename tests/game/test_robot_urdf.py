"""The drawn robot comes from robot.urdf: its wheels where the simulator's wheel joints are,
with RobotConfig's radius, and a laser puck around the laser's height."""

from __future__ import annotations

import pytest

from app.game.config import EnvConfig
from app.game.robot_urdf import visual_parts


def test_visuals_are_the_urdfs_with_the_configured_geometry():
    config = EnvConfig()
    parts = visual_parts()
    wheels = [p for p in parts if p.link.startswith("wheel_")]
    assert len(wheels) == 2 and all(p.shape == "cylinder" for p in wheels)
    assert sorted(p.xyz[1] for p in wheels) == pytest.approx(
        [-config.robot.wheel_separation / 2, config.robot.wheel_separation / 2]
    )
    assert all(p.size[0] == pytest.approx(config.robot.wheel_radius) for p in wheels)
    base = [p for p in parts if p.link == "base_link" and p.shape == "cylinder"]
    # the base frame sits on the wheel axle: heights above the ground add the wheel radius
    tops = [p.xyz[2] + p.size[1] / 2 + config.robot.wheel_radius for p in base]
    puck = max(tops)
    assert puck - 0.02 <= config.laser.sensor_height <= puck
    assert max(p.size[0] for p in base) * 2 <= config.robot.footprint_length + 1e-9
