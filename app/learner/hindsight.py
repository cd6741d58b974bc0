"""Hindsight goals for self-play episodes, and with ``hindsight_demos`` for demonstrations
(Andrychowicz et al. 2017, HER; its "future" goals).

A self-play episode that never reached its goal still shows how to reach every place the
robot passed. Each relabelled copy moves the goal to where the robot was after a random step
``j`` of the episode and rewrites the copy's goal inputs and goal terms from the stored poses:

  d_i  = |p_i - g|, p_i the position before step i, g = p_{j+1}
  obs  entries 24-25 (distance and heading, ``layout``) from p_i, yaw_i and g, as ``NavEnv``
  r_i  = r_i^env - progress_i - arrival_i + (arrival if step i arrives, else gain (d_i - d_{i+1}))

Step i arrives where d_{i+1} < goal_radius for the first time and it did not collide (a
collision outranks arrival, as in ``compute_reward``); the copy ends there, terminated. The
laser, the previous action and the other reward terms do not depend on the goal, so the copy
is a real transition of the same world with another mission. A copy starts at the first step
at least ``min_distance`` from its goal (the world's shortest mission), so that copies look
like the world's missions; without that, a robot circling on the spot would make copies that
"arrive" by circling, and reward it (session 19, corridor: an actor that circled in 5 of 6
missions).

Why: the corridor's served actors steer by the walls more than by the goal (docs/results,
session 18: goals passed at 0.7-1.4 m, starts facing away driving up the dead-end branch);
copies give the critic goals in every direction from states the robot really visited.

A demonstration is relabelled from what the pool stored (:func:`relabel_trace`): the pose
after each step and the reward terms. The pose before its first step was not stored, so its
copies leave that step out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.game import layout
from app.game.config import RewardConfig
from app.game.reward import COMPONENTS
from app.storage.records import EpisodeTrace

_TERM = {name: i for i, name in enumerate(COMPONENTS)}


@dataclass(frozen=True)
class Relabelled:
    """One copy of an episode with another goal, rows in time order."""

    obs: np.ndarray  # float32 [n, 28]
    actions: np.ndarray  # float32 [n, 2]
    rewards: np.ndarray  # float32 [n]
    next_obs: np.ndarray  # float32 [n, 28]
    terminated: np.ndarray  # bool [n]
    goal: tuple[float, float]


def goal_features(poses: np.ndarray, goal: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Distance (metres) and the observation's goal entries [n, 2] of each (x, y, yaw)
    pose for ``goal``, computed as ``NavEnv._observation`` does."""
    dx, dy = goal[0] - poses[:, 0], goal[1] - poses[:, 1]
    distance = np.hypot(dx, dy)
    heading = np.arctan2(dy, dx) - poses[:, 2]
    heading = (heading + math.pi) % (2 * math.pi) - math.pi
    entries = np.stack(
        [np.minimum(distance / layout.GOAL_DISTANCE_SCALE, 1.0), heading / math.pi], axis=1
    )
    return distance, entries.astype(np.float32)


def relabel(
    poses: np.ndarray,
    obs: np.ndarray,
    actions: np.ndarray,
    next_obs: np.ndarray,
    goal_free_rewards: np.ndarray,
    collided: np.ndarray,
    reward: RewardConfig,
    goal_steps: np.ndarray,
    min_distance: float,
) -> list[Relabelled]:
    """One relabelled copy of an episode of n steps per entry j of ``goal_steps`` (each in
    [0, n)): its goal is the position after step j. It starts at the first step at least
    ``min_distance`` (and the goal radius) from the goal; a copy with no such step before
    step j is left out.

    :param poses: [n + 1, 3] (x, y, yaw) before each step and after the last.
    :param goal_free_rewards: [n] each step's reward less its progress and arrival terms.
    :param collided: [n] the step collided (only an episode's last step can).
    """
    out: list[Relabelled] = []
    for j in np.asarray(goal_steps, dtype=np.int64).tolist():
        goal = (float(poses[j + 1, 0]), float(poses[j + 1, 1]))
        distance, entries = goal_features(poses, goal)
        outside = np.flatnonzero(distance[: j + 1] >= max(min_distance, reward.goal_radius))
        if not outside.size:
            continue
        start = int(outside[0])
        reached = np.flatnonzero(distance[start + 1 : j + 2] < reward.goal_radius)
        end = start + int(reached[0])  # the arriving step; exists since distance[j + 1] = 0
        rows = slice(start, end + 1)
        arrived = np.zeros(end + 1 - start, dtype=bool)
        arrived[-1] = not collided[end]
        progress = reward.progress_gain * (distance[rows] - distance[start + 1 : end + 2])
        rewards = goal_free_rewards[rows] + np.where(arrived, reward.arrival_reward, progress)
        o, o2 = obs[rows].copy(), next_obs[rows].copy()
        goal_cols = [layout.GOAL_DISTANCE, layout.GOAL_HEADING]
        o[:, goal_cols] = entries[rows]
        o2[:, goal_cols] = entries[start + 1 : end + 2]
        out.append(
            Relabelled(
                obs=o,
                actions=actions[rows].astype(np.float32),
                rewards=rewards.astype(np.float32),
                next_obs=o2,
                terminated=arrived | collided[rows],
                goal=goal,
            )
        )
    return out


def trace_steps(trace: EpisodeTrace) -> int:
    """Steps of a stored episode that its copies can hold: all but the first; 0 when the
    game stored it without poses or reward terms (before those were recorded)."""
    n = len(trace.steps)
    if n < 2 or np.isnan(trace.poses).any() or np.isnan(trace.reward_terms).any():
        return 0
    return n - 1


def relabel_trace(
    trace: EpisodeTrace, reward: RewardConfig, goal_steps: np.ndarray, min_distance: float
) -> list[Relabelled]:
    """:func:`relabel` on a stored episode's steps 1 to n - 1 (see :func:`trace_steps`):
    step i's observation is step i - 1's next one and its starting pose step i - 1's pose;
    each entry of ``goal_steps`` is in [0, ``trace_steps(trace)``)."""
    if not trace_steps(trace):
        return []
    terms = trace.reward_terms.astype(np.float64)
    goal_free = trace.rewards - terms[:, _TERM["progress"]] - terms[:, _TERM["arrival"]]
    return relabel(
        trace.poses,
        trace.next_obs[:-1],
        trace.actions[1:],
        trace.next_obs[1:],
        goal_free[1:],
        terms[1:, _TERM["collision"]] != 0,
        reward,
        goal_steps,
        min_distance,
    )
