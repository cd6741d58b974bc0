"""The planar laser: one ``rayTestBatch`` per control step, ray geometry precomputed."""

from __future__ import annotations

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
        self._from = np.empty((config.n_beams, 3))
        self._from[:, 2] = config.sensor_height
        self._to = np.empty((config.n_beams, 3))
        self._to[:, 2] = config.sensor_height

    def rays(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Ray start and end points (n, 3) for the robot at (x, y, yaw)."""
        world = self.angles + yaw
        self._from[:, 0] = x
        self._from[:, 1] = y
        self._to[:, 0] = x + self.config.range_max * np.cos(world)
        self._to[:, 1] = y + self.config.range_max * np.sin(world)
        return self._from, self._to

    def cast(self, client, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """True ranges (m, clipped to [range_min, range_max]) and a hit mask, noise-free."""
        ray_from, ray_to = self.rays(x, y, yaw)
        results = client.rayTestBatch(ray_from.tolist(), ray_to.tolist(), numThreads=1)
        fraction = np.fromiter((r[2] for r in results), dtype=float, count=len(results))
        hit = np.fromiter((r[0] >= 0 for r in results), dtype=bool, count=len(results))
        ranges = np.where(hit, fraction * self.config.range_max, self.config.range_max)
        return np.clip(ranges, self.config.range_min, self.config.range_max), hit

    def add_noise(self, ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Gaussian range noise (training only), clipped back to the sensor's range."""
        if not self.config.noise or self.config.noise_sigma == 0:
            return ranges
        noisy = ranges + rng.normal(0.0, self.config.noise_sigma, size=ranges.shape)
        return np.clip(noisy, self.config.range_min, self.config.range_max)
