"""Each branch of the paper's reward, on constructed inputs."""

import pytest

from app.game.config import RewardConfig, RobotConfig
from app.game.reward import COMPONENTS, compute_reward

REWARD, ROBOT = RewardConfig(), RobotConfig()
CRUISE = {"v": 0.26, "w": 0.0}
"""Full speed straight ahead: neither the angular nor the linear penalty applies."""


def score(**kw):
    args = {"previous_distance": 5.0, "distance": 4.99, "min_range": 3.5, "touching": False}
    args.update(CRUISE)
    args.update(kw)
    return compute_reward(REWARD, ROBOT, **args)


def test_progress_is_420_per_metre_toward_the_goal():
    s = score(previous_distance=5.0, distance=4.974)
    assert s.components["progress"] == pytest.approx(420 * 0.026)
    assert s.total == pytest.approx(420 * 0.026)
    assert s.outcome is None
    assert set(s.components) == set(COMPONENTS)


def test_moving_away_costs_progress():
    assert score(previous_distance=5.0, distance=5.01).components["progress"] == pytest.approx(-4.2)


def test_arrival_replaces_progress_and_ends():
    s = score(previous_distance=0.52, distance=0.49)
    assert s.components["arrival"] == 100.0
    assert s.components["progress"] == 0.0
    assert s.outcome == "arrived"
    assert score(distance=0.5).outcome is None  # strictly closer than d_gmin


def test_laser_collision_below_d_romin():
    s = score(min_range=0.24)
    assert s.components["collision"] == -200.0
    assert s.components["proximity"] == 0.0
    assert s.outcome == "collided"


def test_body_contact_is_a_collision_even_with_clear_laser():
    s = score(min_range=3.5, touching=True)
    assert s.components["collision"] == -200.0 and s.outcome == "collided"


def test_collision_outranks_arrival():
    s = score(distance=0.3, min_range=0.2)
    assert s.outcome == "collided" and s.components["arrival"] == 0.0


@pytest.mark.parametrize(("min_range", "penalty"), [(0.25, -100.0), (0.49, -100.0), (0.5, 0.0)])
def test_proximity_band(min_range, penalty):
    s = score(min_range=min_range)
    assert s.components["proximity"] == penalty
    assert s.outcome is None


@pytest.mark.parametrize(("w", "penalty"), [(0.8, 0.0), (0.81, -1.0), (-0.81, -1.0), (-1.0, -1.0)])
def test_angular_penalty_above_80_percent_of_w_max(w, penalty):
    assert score(w=w).components["angular"] == penalty


@pytest.mark.parametrize(("v", "penalty"), [(0.0521, 0.0), (0.0519, -2.0), (0.0, -2.0)])
def test_linear_penalty_below_20_percent_of_v_max(v, penalty):
    assert score(v=v).components["linear"] == penalty


def test_total_is_the_sum_of_components():
    s = score(min_range=0.3, v=0.0, w=1.0, previous_distance=5.0, distance=5.0)
    assert s.components == {
        "progress": 0.0,
        "arrival": 0.0,
        "collision": 0.0,
        "proximity": -100.0,
        "angular": -1.0,
        "linear": -2.0,
    }
    assert s.total == -103.0


def test_constants_come_from_the_config():
    custom = RewardConfig(progress_gain=10.0, collision_penalty=-5.0)
    s = compute_reward(
        custom,
        ROBOT,
        previous_distance=2.0,
        distance=1.0,
        min_range=0.1,
        touching=False,
        v=0.26,
        w=0.0,
    )
    assert s.components["progress"] == 10.0 and s.components["collision"] == -5.0
