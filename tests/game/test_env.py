"""Episodes end-to-end in the simulator: outcomes, replays, actions, scene data, gymnasium."""

import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import app.game
from app.game import layout
from app.game.config import ConfigError, EnvConfig, RobotConfig
from app.game.env import ActionError, NavEnv
from app.game.worlds import parse_world
from tests.game.conftest import quiet_config, wall_world, world_data

FORWARD = np.array([1.0, 0.0], dtype=np.float32)
STOP = np.array([0.0, 0.0], dtype=np.float32)


def run(env, action, limit=1000):
    for _ in range(limit):
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return obs, reward, terminated, truncated, info
    raise AssertionError("episode did not end")


def test_arrival_terminates(make_env):
    env = make_env(parse_world(world_data()))
    env.reset(seed=0, options={"goal": [1.5, 0.0]})
    _, reward, terminated, truncated, info = run(env, FORWARD)
    assert (terminated, truncated, info["outcome"]) == (True, False, "arrived")
    assert info["goal_distance"] < 0.5
    assert info["reward_components"]["arrival"] == 100.0 and reward == pytest.approx(100.0)
    with pytest.raises(ResetNeeded):
        env.step(FORWARD)


def test_driving_into_a_wall_collides_by_laser(make_env):
    env = make_env(wall_world())
    env.reset(seed=0)
    _, reward, terminated, truncated, info = run(env, FORWARD)
    assert (terminated, truncated, info["outcome"]) == (True, False, "collided")
    assert info["min_range"] < 0.25
    assert info["reward_components"]["collision"] == -200.0
    assert info["pose"][0] == pytest.approx(0.75, abs=0.03)


def test_body_contact_collides_below_the_laser(make_env):
    """A kerb lower than the laser plane is invisible to it, yet touching it is a collision."""
    kerb = {"shape": "box", "size": [0.2, 4.0, 0.1], "position": [0.6, 0.0]}
    env = make_env(parse_world(world_data(obstacles=[kerb])))
    env.reset(seed=0)
    _, _, terminated, _, info = run(env, FORWARD)
    assert terminated and info["outcome"] == "collided"
    assert info["min_range"] == env.config.laser.range_max
    assert info["reward_components"]["collision"] == -200.0


def test_obstacles_are_static(make_env):
    """Pushing into an obstacle never moves it (the released code let robots shove them)."""
    kerb = {"shape": "box", "size": [0.2, 4.0, 0.1], "position": [0.6, 0.0]}
    env = make_env(parse_world(world_data(obstacles=[kerb])))
    env.reset(seed=0)
    client = env._sim.client
    (solid,) = env._sim.solid_ids
    before = client.getBasePositionAndOrientation(solid)
    run(env, FORWARD)
    assert client.getBasePositionAndOrientation(solid) == before
    assert client.getDynamicsInfo(solid, -1)[0] == 0.0  # mass 0: fixed


def test_time_limit_truncates_not_terminates(make_env):
    env = make_env(parse_world(world_data()), quiet_config(max_steps=7))
    env.reset(seed=0)
    for step in range(1, 7):
        _, _, terminated, truncated, info = env.step(STOP)
        assert not terminated and not truncated and info["outcome"] is None
        assert info["step"] == step
    _, reward, terminated, truncated, info = env.step(STOP)
    assert (terminated, truncated, info["outcome"]) == (False, True, "timeout")
    parts = info["reward_components"]
    assert parts["linear"] == -2.0 and parts["angular"] == 0.0  # standing still
    assert abs(parts["progress"]) < 0.05  # solver creep while still is below 1 mm/s


def test_info_and_observation_contract(make_env):
    env = make_env("corridor")
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (layout.OBS_DIM,)
    assert set(info) >= {"pose", "goal", "seed", "world"} and info["world"] == "corridor"
    obs, reward, _, _, info = env.step([0.5, -0.5])
    assert set(info) >= {
        "reward_components",
        "outcome",
        "goal_distance",
        "min_range",
        "pose",
        "step",
        "executed",
    }
    assert reward == pytest.approx(sum(info["reward_components"].values()))
    assert info["executed"] == pytest.approx((0.13, -0.5))
    assert obs[layout.PREV_V] == pytest.approx(0.5) and obs[layout.PREV_W] == pytest.approx(-0.5)
    x, y, yaw = info["pose"]
    gx, gy = env.scene_state()["goal"]
    assert obs[layout.GOAL_DISTANCE] * layout.GOAL_DISTANCE_SCALE == pytest.approx(
        math.hypot(gx - x, gy - y), abs=1e-5
    )
    heading = math.remainder(math.atan2(gy - y, gx - x) - yaw, 2 * math.pi)
    assert obs[layout.GOAL_HEADING] * math.pi == pytest.approx(heading, abs=1e-5)
    assert obs in env.observation_space


def test_robot_drives_at_the_commanded_speed(make_env):
    """After a short torque-limited ramp the wheels hold the commanded v and w."""
    far = {"regions": [{"x": [-9, -9], "y": [0, 0]}], "clearance": 0.5}
    env = make_env(parse_world(world_data(goal=far)))
    ramp, measured = 10, 20
    for action, index, rate in ((FORWARD, 0, 0.26), ([0.0, 1.0], 2, 1.0)):
        env.reset(seed=0)
        poses = [env.step(action)[4]["pose"] for _ in range(ramp + measured)]
        moved = poses[-1][index] - poses[ramp - 1][index]
        assert moved == pytest.approx(measured * 0.1 * rate, rel=0.01)


def _replay(env, seed, actions):
    obs, info = env.reset(seed=seed)
    frames, rewards = [obs], []
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        frames.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return info, np.array(frames), np.array(rewards)


def test_same_seed_and_actions_replay_bit_for_bit(make_env):
    actions = np.random.default_rng(11).uniform([0, -1], [1, 1], size=(150, 2))
    noisy = EnvConfig()  # laser noise on: it must replay too
    first = make_env("cluttered", noisy)
    a = _replay(first, 42, actions)
    first.reset(seed=5)  # a different history in between must not matter
    for action in actions[:40]:
        first.step(action)
    b = _replay(first, 42, actions)
    c = _replay(make_env("cluttered", noisy), 42, actions)
    for other in (b, c):
        assert other[0] == a[0]
        assert a[1].tobytes() == other[1].tobytes()
        assert a[2].tobytes() == other[2].tobytes()


def test_replay_is_unaffected_by_an_earlier_crash(make_env):
    """A previous episode that ended in body contact leaves no trace (restored snapshot)."""
    kerb = {"shape": "box", "size": [0.2, 4.0, 0.1], "position": [0.6, 0.0]}
    world = parse_world(world_data(obstacles=[kerb]))
    actions = [[0.3, -0.6]] * 30 + [[1.0, 0.2]] * 30
    fresh = _replay(make_env(world), 9, actions)
    env = make_env(world)
    env.reset(seed=1)
    assert run(env, FORWARD)[4]["outcome"] == "collided"
    again = _replay(env, 9, actions)
    assert fresh[1].tobytes() == again[1].tobytes()


def test_unseeded_reset_reports_a_seed_that_replays(make_env):
    env = make_env("corridor")
    obs, info = env.reset()
    again, info2 = env.reset(seed=info["seed"])
    assert obs.tobytes() == again.tobytes() and info2["goal"] == info["goal"]


@pytest.mark.parametrize("env_id", sorted(app.game.ENV_IDS.values()))
def test_gymnasium_make_and_env_checker(env_id):
    env = gym.make(env_id)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (layout.OBS_DIM,)
    finally:
        env.close()


@pytest.mark.parametrize(
    ("action", "message"),
    [
        ([float("nan"), 0.0], "finite"),
        ([0.5, float("inf")], "finite"),
        ([0.5], r"shape \(2,\)"),
        ([[0.5, 0.1]], r"shape \(2,\)"),
        ([0.1, 0.2, 0.3], r"shape \(2,\)"),
        (["fast", "left"], "2 numbers"),
        (None, r"shape \(2,\)"),
    ],
)
def test_bad_actions_are_refused(make_env, action, message):
    env = make_env(parse_world(world_data()))
    env.reset(seed=0)
    with pytest.raises(ActionError, match=message):
        env.step(action)
    assert isinstance(ActionError("x"), ValueError)


def test_out_of_range_actions_are_clipped(make_env):
    env = make_env(parse_world(world_data()))
    env.reset(seed=0)
    _, _, _, _, info = env.step([3.0, -7.0])
    assert info["executed"] == (0.26, -1.0)
    _, _, _, _, info = env.step([-1.0, 2.0])
    assert info["executed"] == (0.0, 1.0)


def test_scene_data_is_plain_json(make_env):
    env = make_env("cluttered")
    env.reset(seed=1)
    env.step(FORWARD)
    static, state = env.scene_static(), env.scene_state()
    json.dumps(static)
    json.dumps(state)
    shapes = [o["shape"] for o in static["obstacles"]]
    assert (shapes.count("box"), shapes.count("cylinder"), shapes.count("sphere")) == (13, 8, 1)
    assert static["world"] == "cluttered" and static["walls"] == []
    assert static["robot"]["footprint"] == [0.281, 0.306]
    assert (
        len(state["rays"]["origin"]) == len(state["rays"]["end"]) == len(state["rays"]["hit"]) == 24
    )
    assert state["goal_radius"] == 0.5 and len(state["pose"]) == 3
    corridor = make_env("corridor").scene_static()
    assert len(corridor["walls"]) > 0 and all(w["shape"] == "box" for w in corridor["walls"])


def test_urdf_and_config_must_agree():
    env = NavEnv("cluttered", EnvConfig(robot=RobotConfig(wheel_radius=0.04)))
    try:
        with pytest.raises(ConfigError, match="robot.wheel_radius"):
            env.reset(seed=0)
    finally:
        env.close()


def test_beam_count_must_match_layout():
    from app.game.config import LaserConfig

    with pytest.raises(ConfigError, match="laser.n_beams"):
        NavEnv("cluttered", EnvConfig(laser=LaserConfig(n_beams=360)))


def test_make_passes_a_config():
    env = gym.make("navcoach/Corridor-v0", config=quiet_config(max_steps=3))
    try:
        assert env.unwrapped.world_name == "corridor"
        assert env.unwrapped.config.max_steps == 3 and env.unwrapped.config.laser.noise is False
    finally:
        env.close()
