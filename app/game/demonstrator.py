"""A scripted demonstrator: a hand-written gap-following controller that plays like a player.

It sees only the observation (the 28 numbers a player's screen and the learner get), never
the simulator, and it learns nothing. Tests and benchmarks use it in place of human players;
its episodes are always labelled ``scripted``, never ``human``.

How it drives: every beam endpoint is an obstacle point in the robot frame. For each of a
fan of candidate headings it measures how far a lane as wide as the robot plus a margin is
free. It steers toward the free heading closest to the goal (with a little preference for
the heading it chose last, so it does not dither between two gaps), slows down when the lane
ahead is short, and turns on the spot when the goal is behind it or nothing ahead is free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.game import layout
from app.game.config import LaserConfig, RobotConfig


@dataclass(frozen=True)
class DemonstratorConfig:
    """Tuning of the controller; defaults match the default robot and laser."""

    range_max: float = LaserConfig().range_max
    fov_deg: tuple[float, float] = (LaserConfig().fov_min_deg, LaserConfig().fov_max_deg)
    w_max: float = RobotConfig().w_max
    control_dt: float = 0.1
    lane_half_width: float = 0.55
    """Half width (m) of the lane that must be free. Above the reward's 0.5 m near-obstacle
    zone (-80 a step), as a player who knows the score keeps: at 0.42 m (robot half width
    plus a margin) it spent 9% of its corridor steps in that zone and scored -0.2 a step; at
    0.55 m none, +8.7 a step, with the same 19 of 20 arrivals (seeds 1000-1019;
    ``scripts/demonstrator-quality corridor 0.42 0.55``)."""
    lookahead: float = 1.6
    """A heading counts as open when its lane is free this far (or up to the goal)."""
    min_open: float = 0.55
    """Below this free length straight ahead the robot stops and turns on the spot."""
    n_candidates: int = 61
    """Headings tried, evenly over the laser's field of view."""
    stickiness: float = 0.35
    """Weight of staying near the previously chosen heading (anti-dither)."""
    turn_gain: float = 2.0
    """Angular command (fraction of w_max) per radian of heading error."""
    slow_angle: float = math.pi / 3
    """Heading error at which forward speed has fallen to zero."""
    brake_distance: float = 1.0
    """Free length ahead (m) over which speed ramps from zero to full."""


class ScriptedDemonstrator:
    """Non-learned reactive controller: ``act(obs) -> [v_fraction, w_fraction]``."""

    def __init__(self, config: DemonstratorConfig | None = None) -> None:
        self.config = config or DemonstratorConfig()
        c = self.config
        lo, hi = np.deg2rad(c.fov_deg)
        self._beam_angles = np.linspace(lo, hi, layout.N_BEAMS)
        self._beam_dirs = np.stack([np.cos(self._beam_angles), np.sin(self._beam_angles)], 1)
        self._candidates = np.linspace(lo, hi, c.n_candidates)
        self._cand_dirs = np.stack([np.cos(self._candidates), np.sin(self._candidates)], 1)
        self._fov = (lo, hi)
        self.reset()

    def reset(self) -> None:
        """Forget the previous heading and turn direction (call at each episode start)."""
        self._previous: float | None = None
        self._turn_sign = 1.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        c = self.config
        obs = np.asarray(obs, dtype=np.float64)
        ranges = obs[layout.LASER] * c.range_max
        goal_distance = obs[layout.GOAL_DISTANCE] * layout.GOAL_DISTANCE_SCALE
        goal_heading = obs[layout.GOAL_HEADING] * math.pi

        free = self._free_lengths(ranges)
        need = min(c.lookahead, goal_distance)
        open_ = free >= need
        lo, hi = self._fov
        if not lo <= goal_heading <= hi:  # goal behind: turn toward it on the spot
            self._previous = None
            self._turn_sign = math.copysign(1.0, goal_heading)
            return np.array([0.0, self._turn_sign], dtype=np.float32)
        cost = np.abs(self._candidates - goal_heading)
        if self._previous is not None:
            cost = cost + c.stickiness * np.abs(self._candidates - self._previous)
        ahead = free[c.n_candidates // 2]
        if not open_.any() or ahead < c.min_open and not open_[c.n_candidates // 2]:
            return self._spin(ranges, open_, cost)

        best = int(np.argmin(np.where(open_, cost, np.inf)))
        heading = float(self._candidates[best])
        self._previous = heading
        self._turn_sign = math.copysign(1.0, heading) if heading else self._turn_sign
        w = float(np.clip(c.turn_gain * heading, -1.0, 1.0))
        self._previous -= w * c.w_max * c.control_dt
        speed = max(0.0, 1.0 - abs(heading) / c.slow_angle)
        speed *= min(1.0, max(0.0, (ahead - c.min_open) / c.brake_distance))
        return np.array([speed, w], dtype=np.float32)

    def _spin(self, ranges: np.ndarray, open_: np.ndarray, cost: np.ndarray) -> np.ndarray:
        """Turn on the spot toward the best open heading, else the roomier side."""
        if open_.any():
            side = math.copysign(
                1.0, self._candidates[int(np.argmin(np.where(open_, cost, np.inf)))]
            )
        else:
            half = len(ranges) // 2
            left, right = ranges[half:].mean(), ranges[:half].mean()
            side = self._turn_sign if abs(left - right) < 0.1 else (1.0 if left > right else -1.0)
        self._turn_sign = side
        self._previous = None
        return np.array([0.0, side], dtype=np.float32)

    def _free_lengths(self, ranges: np.ndarray) -> np.ndarray:
        """Free length (m) of a lane along each candidate heading, from the beam endpoints."""
        c = self.config
        hits = ranges < c.range_max * 0.999
        points = self._beam_dirs[hits] * ranges[hits, None]
        if len(points) == 0:
            return np.full(c.n_candidates, c.range_max)
        along = self._cand_dirs @ points.T
        lateral = np.abs(
            self._cand_dirs[:, :1] * points[:, 1] - self._cand_dirs[:, 1:] * points[:, 0]
        )
        blocked = (lateral < c.lane_half_width) & (along > 0)
        return np.where(blocked, along, c.range_max).min(axis=1)
