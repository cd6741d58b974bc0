"""The observation and action layout: defined here once, written into every saved model.

Observation (28 float32):
  [0:24]  laser ranges / range_max, beam 0 at -90 deg (right) to beam 23 at +90 deg (left)
  [24]    goal distance / GOAL_DISTANCE_SCALE, clipped to [0, 1]
  [25]    heading error to the goal / pi, in [-1, 1] (positive: goal is to the left)
  [26]    previous executed linear velocity / v_max, in [0, 1]
  [27]    previous executed angular velocity / w_max, in [-1, 1]
Action (2 float32): [v_fraction in 0..1, w_fraction in -1..1]; scaled by v_max and w_max.
"""

from __future__ import annotations

N_BEAMS = 24
OBS_DIM = N_BEAMS + 4
ACT_DIM = 2
LAYOUT_VERSION = "navcoach-obs-v1"
GOAL_DISTANCE_SCALE = 20.0
"""Metres that map to 1.0 in the goal-distance entry (the worlds are about 25 m across)."""

LASER = slice(0, N_BEAMS)
GOAL_DISTANCE = N_BEAMS
GOAL_HEADING = N_BEAMS + 1
PREV_V = N_BEAMS + 2
PREV_W = N_BEAMS + 3

ACTION_LOW = (0.0, -1.0)
ACTION_HIGH = (1.0, 1.0)


def describe() -> dict:
    """The layout as plain data, for model cards and episode records."""
    return {
        "version": LAYOUT_VERSION,
        "obs_dim": OBS_DIM,
        "act_dim": ACT_DIM,
        "observation": [
            {
                "index": f"0:{N_BEAMS}",
                "name": "laser",
                "scale": "range / range_max",
                "order": "-90 deg (right) .. +90 deg (left)",
            },
            {
                "index": GOAL_DISTANCE,
                "name": "goal_distance",
                "scale": f"metres / {GOAL_DISTANCE_SCALE}, clipped to [0, 1]",
            },
            {"index": GOAL_HEADING, "name": "goal_heading", "scale": "radians / pi, [-1, 1]"},
            {"index": PREV_V, "name": "prev_v", "scale": "m/s / v_max, [0, 1]"},
            {"index": PREV_W, "name": "prev_w", "scale": "rad/s / w_max, [-1, 1]"},
        ],
        "action": [
            {
                "index": 0,
                "name": "v_fraction",
                "range": [ACTION_LOW[0], ACTION_HIGH[0]],
                "scale": "times v_max (m/s)",
            },
            {
                "index": 1,
                "name": "w_fraction",
                "range": [ACTION_LOW[1], ACTION_HIGH[1]],
                "scale": "times w_max (rad/s)",
            },
        ],
    }
