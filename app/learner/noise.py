"""Exploration noise with a linear decay of its scale, clipped to the action range.

The released code added uniform noise without clipping, so its commands left the robot's limits
(REFERENCE.md section 2); here the noisy action is always clipped to the actor's bounds.
"""

from __future__ import annotations

import numpy as np

from app.game.layout import ACT_DIM, ACTION_HIGH, ACTION_LOW
from app.learner.config import LearnerConfig


class ExplorationNoise:
    """Gaussian or Ornstein-Uhlenbeck noise; ``state_dict`` restores it exactly on resume."""

    def __init__(self, config: LearnerConfig, seed: int):
        self.kind = config.noise
        self.sigma0 = config.noise_sigma
        self.sigma1 = config.noise_sigma_final
        self.decay_steps = config.noise_decay_steps
        self.theta = config.ou_theta
        self.rng = np.random.default_rng(seed)
        self.ou_state = np.zeros(ACT_DIM)
        self.low = np.asarray(ACTION_LOW, dtype=np.float32)
        self.high = np.asarray(ACTION_HIGH, dtype=np.float32)

    def sigma(self, step: int) -> float:
        frac = min(1.0, step / self.decay_steps)
        return self.sigma0 + (self.sigma1 - self.sigma0) * frac

    def reset(self) -> None:
        """Start of an episode: the OU process returns to zero."""
        self.ou_state[:] = 0.0

    def sample(self, step: int) -> np.ndarray:
        sigma = self.sigma(step)
        if self.kind == "ou":
            self.ou_state += -self.theta * self.ou_state + sigma * self.rng.standard_normal(ACT_DIM)
            return self.ou_state.copy()
        return sigma * self.rng.standard_normal(ACT_DIM)

    def perturb(self, action: np.ndarray, step: int) -> np.ndarray:
        noisy = np.asarray(action, dtype=np.float64) + self.sample(step)
        return np.clip(noisy, self.low, self.high).astype(np.float32)

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "ou_state": self.ou_state.tolist()}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.ou_state = np.asarray(state["ou_state"], dtype=np.float64)
