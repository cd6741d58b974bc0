from __future__ import annotations

import numpy as np
import pytest

from app.learner.config import LearnerConfig
from app.learner.noise import ExplorationNoise


@pytest.mark.parametrize("kind", ["gaussian", "ou"])
def test_noise_decays_is_clipped_and_resumes_exactly(kind):
    cfg = LearnerConfig(noise=kind, noise_sigma=2.0, noise_sigma_final=0.1, noise_decay_steps=100)
    noise = ExplorationNoise(cfg, seed=0)
    assert noise.sigma(0) == 2.0 and noise.sigma(50) == pytest.approx(1.05)
    assert noise.sigma(10_000) == pytest.approx(0.1)
    acts = np.array([noise.perturb(np.array([0.5, 0.0]), 0) for _ in range(200)])
    assert acts[:, 0].min() == 0.0 and acts[:, 0].max() == 1.0  # big noise, clipped
    assert acts[:, 1].min() == -1.0 and acts[:, 1].max() == 1.0
    state = noise.state_dict()
    a = [noise.sample(5) for _ in range(5)]
    other = ExplorationNoise(cfg, seed=99)
    other.load_state_dict(state)
    np.testing.assert_array_equal(a, [other.sample(5) for _ in range(5)])


def test_ou_noise_is_correlated_and_resets():
    cfg = LearnerConfig(noise="ou", noise_sigma=0.2, ou_theta=0.05)
    noise = ExplorationNoise(cfg, seed=1)
    x = np.array([noise.sample(0)[0] for _ in range(2000)])
    assert np.corrcoef(x[:-1], x[1:])[0, 1] > 0.8
    noise.reset()
    assert np.all(noise.ou_state == 0)
