import json

import pytest

from app.game.config import ConfigError, EnvConfig, LaserConfig, RobotConfig


def test_round_trip_through_json():
    config = EnvConfig(robot=RobotConfig(w_max=1.82), max_steps=300).with_noise(False)
    again = EnvConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config
    assert again.robot.w_max == 1.82 and again.laser.noise is False


def test_defaults_are_the_papers():
    config = EnvConfig()
    assert (config.robot.v_max, config.robot.w_max) == (0.26, 1.0)
    assert (config.laser.n_beams, config.laser.range_min, config.laser.range_max) == (24, 0.12, 3.5)
    assert config.laser.noise_sigma == 0.01 and config.laser.noise is True
    assert (config.control_dt, config.physics_hz, config.max_steps) == (0.1, 240, 500)
    assert config.substeps == 24


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"robot": {"v_maxx": 1.0}}, "robot.v_maxx is not a known field"),
        ({"laser": {"n_beams": 24.5}}, "laser.n_beams must be int"),
        ({"laser": {"noise": 1}}, "laser.noise must be bool"),
        ({"max_steps": "500"}, "env.max_steps must be int"),
        ({"reward": {"goal_radius": float("nan")}}, "reward.goal_radius must be float"),
        ({"robot": {"v_max": -0.1}}, "robot.v_max must be > 0"),
        ({"control_dt": 0.1, "physics_hz": 25}, "whole number of substeps"),
        ({"laser": []}, "laser must be a mapping"),
    ],
)
def test_bad_config_names_the_field(data, message):
    with pytest.raises(ConfigError, match=message):
        EnvConfig.from_dict(data)


def test_laser_range_limits_checked():
    with pytest.raises(ConfigError, match="laser.range_min"):
        LaserConfig(range_min=4.0)
