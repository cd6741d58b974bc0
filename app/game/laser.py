"""The planar laser: one ``rayTestBatch`` per control step, ray geometry precomputed."""

from __future__ import annotations

import math

import numpy as np

from app.game.config import LaserConfig


class Laser:
    """Casts ``n_beams`` rays evenly over the field of view from the sensor height.

    Beam 0 points to the robot's right (fov_min), the last beam to its left (fov_max), the
    order the observation layout uses.
    """

    def __init__(self, config: LaserConfig) -> None:
        self.config = config
        self.angles = np.deg2rad(
            np.linspace(config.fov_min_deg, config.fov_max_deg, config.n_beams)
        )
        # Plain-Python beam directions: for 24 rays, list arithmetic beats numpy's per-call cost.
        self._beams = [(float(np.cos(a)), float(np.sin(a))) for a in self.angles]

    def rays(self, x: float, y: float, yaw: float) -> tuple[list, list]:
        """Ray start and end points (n lists of x, y, z) for the robot at (x, y, yaw)."""
        z, reach = self.config.sensor_height, self.config.range_max
        cy, sy = reach * math.cos(yaw), reach * math.sin(yaw)
        ends = [[x + ca * cy - sa * sy, y + sa * cy + ca * sy, z] for ca, sa in self._beams]
        return [[x, y, z]] * len(ends), ends

    def cast(self, client, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """True ranges (m, clipped to [range_min, range_max]) and a hit mask, noise-free."""
        ray_from, ray_to = self.rays(x, y, yaw)
        results = client.rayTestBatch(ray_from, ray_to, numThreads=1)
        # pybullet reports hitFraction 1.0 for a ray that hits nothing: that reads range_max.
        ranges = np.array([r[2] for r in results]) * self.config.range_max
        hit = np.array([r[0] >= 0 for r in results])
        return np.maximum(ranges, self.config.range_min), hit

    def add_noise(self, ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Gaussian range noise (training only), clipped back to the sensor's range."""
        if not self.config.noise or self.config.noise_sigma == 0:
            return ranges
        noisy = ranges + rng.normal(0.0, self.config.noise_sigma, size=ranges.shape)
        # minimum/maximum rather than np.clip: several times cheaper on 24 values
        return np.minimum(np.maximum(noisy, self.config.range_min), self.config.range_max)
