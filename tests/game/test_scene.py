"""The drawing data of a moment: each laser beam's band follows its range and the reward's
distances, so the fan's colours say what the reward will charge."""

from __future__ import annotations

import numpy as np

from app.game.config import EnvConfig
from app.game.scene import scene_state


def test_beam_bands_follow_the_reward_distances():
    config = EnvConfig()
    reward, reach = config.reward, config.laser.range_max
    ranges = np.array([0.1, reward.collision_distance, 0.4, reward.proximity_distance, 1.0, 3.0])
    ranges = np.resize(ranges, config.laser.n_beams)
    state = scene_state(
        config, pose=(0.0, 0.0, 0.0), goal=(1.0, 1.0), step=0, ranges=ranges, hit=ranges < reach
    )
    assert state["rays"]["band"][:6] == [0, 1, 1, 2, 2, 3]
    ends = np.array(state["rays"]["end"])[:, :2]
    assert np.allclose(np.linalg.norm(ends, axis=1), ranges)
