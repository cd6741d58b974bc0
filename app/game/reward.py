"""The paper's reward (equations 2-6), shared by the game, the learner and the benchmarks.

r = r_g + r_c + r_av + r_lv with
  r_g  = arrival if d_g < d_gmin, else progress_gain x (metres gained toward the goal)
  r_c  = collision (twice the proximity penalty in the paper) if d_ro < d_romin or the body
         touches an obstacle; proximity if d_romin <= d_ro < 2 d_romin; else 0
  r_av = angular_penalty if |w| > angular_threshold x w_max
  r_lv = linear_penalty if v < linear_threshold x v_max
Each term is reported on its own so the game can show it to the player.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.game.config import RewardConfig, RobotConfig

COMPONENTS = ("progress", "arrival", "collision", "proximity", "angular", "linear")
ARRIVED = "arrived"
COLLIDED = "collided"
TIMEOUT = "timeout"


@dataclass(frozen=True)
class StepReward:
    total: float
    components: dict[str, float]
    outcome: str | None
    """``arrived`` or ``collided`` when the step ends the episode, else None."""


def compute_reward(
    reward: RewardConfig,
    robot: RobotConfig,
    *,
    previous_distance: float,
    distance: float,
    min_range: float,
    touching: bool,
    v: float,
    w: float,
) -> StepReward:
    """Score one step from the goal distances before and after it, the nearest laser range,
    body contact, and the executed command (v m/s, w rad/s). A collision outranks arrival."""
    collided = touching or min_range < reward.collision_distance
    arrived = not collided and distance < reward.goal_radius
    components = {
        "progress": 0.0 if arrived else reward.progress_gain * (previous_distance - distance),
        "arrival": reward.arrival_reward if arrived else 0.0,
        "collision": reward.collision_penalty if collided else 0.0,
        "proximity": (
            reward.proximity_penalty
            if not collided and min_range < reward.proximity_distance
            else 0.0
        ),
        "angular": reward.angular_penalty
        if abs(w) > reward.angular_threshold * robot.w_max
        else 0.0,
        "linear": reward.linear_penalty if v < reward.linear_threshold * robot.v_max else 0.0,
    }
    outcome = COLLIDED if collided else ARRIVED if arrived else None
    return StepReward(float(sum(components.values())), components, outcome)
