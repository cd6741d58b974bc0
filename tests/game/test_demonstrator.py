"""The scripted demonstrator reaches the goal in at least 80% of 20 seeded missions."""

import inspect

import numpy as np
import pytest

import app.game.demonstrator as demonstrator_module
from app.game.demonstrator import ScriptedDemonstrator
from tests.game.conftest import quiet_config

SEEDS = range(1000, 1020)
"""A fixed set of 20 missions per world."""
REQUIRED_SUCCESS = 0.8


def test_acts_on_observations_only():
    source = inspect.getsource(demonstrator_module)
    assert "pybullet" not in source and "torch" not in source and "NavEnv" not in source
    action = ScriptedDemonstrator().act(np.ones(28, dtype=np.float32))
    assert action.shape == (2,) and 0.0 <= action[0] <= 1.0 and -1.0 <= action[1] <= 1.0


def test_turns_toward_a_goal_behind_it():
    obs = np.ones(28, dtype=np.float32)
    obs[24], obs[25] = 0.25, -0.9  # 5 m away, nearly behind on the right
    v, w = ScriptedDemonstrator().act(obs)
    assert v == 0.0 and w < 0


@pytest.mark.slow
@pytest.mark.parametrize("world", ["cluttered", "corridor"])
def test_success_rate_on_fixed_seeds(make_env, world):
    env = make_env(world, quiet_config())
    demo = ScriptedDemonstrator()
    outcomes, near = [], []
    for seed in SEEDS:
        obs, _ = env.reset(seed=seed)
        demo.reset()
        while True:
            obs, _, terminated, truncated, info = env.step(demo.act(obs))
            near.append(info["reward_components"]["proximity"] < 0)
            if terminated or truncated:
                break
        outcomes.append(info["outcome"])
    rate = outcomes.count("arrived") / len(outcomes)
    assert rate >= REQUIRED_SUCCESS, f"{world}: {outcomes}"
    # demonstrations are worth learning from only if they keep out of the penalised zone
    assert np.mean(near) < 0.01, f"{world}: {np.mean(near):.1%} of steps near an obstacle"
