"""The learner benchmark runs end to end at toy sizes and reports against its baselines."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import torch

from app.learner import bench


def test_per_bench_measures_both_variants():
    buf = bench._filled_buffer(20_000)
    r = bench.bench_per(20_000, 64, 0.2, 1, buf)
    assert r["navcoach"].cpu > 0 and r["released"].wall > 0


def test_plain_networks_compute_what_the_agent_networks_do():
    agent = bench.DDPGAgent(bench.LearnerConfig(hidden=16, batch_size=8), seed=0)
    batch = bench._random_batch(8, np.random.default_rng(0))
    plain_actor, plain_critic = bench.PlainActor(agent.actor), bench.PlainCritic(agent.critic)
    torch.testing.assert_close(plain_actor(batch.obs), agent.actor(batch.obs))
    torch.testing.assert_close(
        plain_critic(batch.obs, batch.actions), agent.critic(batch.obs, batch.actions)
    )


@pytest.mark.parametrize("preset", ["ddpgfd", "td3fd"])
def test_update_bench_and_baseline_agree_on_the_priorities(preset):
    agent = bench.DDPGAgent(bench.preset_config(preset, hidden=16, batch_size=8), seed=0)
    baseline = bench.Baseline(agent, with_priorities=True)
    batch = bench._random_batch(8, np.random.default_rng(0))
    torch.manual_seed(1)  # the same target smoothing noise in both
    want = baseline.update(batch)
    torch.manual_seed(1)
    np.testing.assert_allclose(want, agent.update(batch).priorities, rtol=1e-5)
    assert len(baseline.critics) == len(agent.critics)


def test_update_bench_times_every_variant():
    r = bench.bench_updates(16, 0.3, 1, hidden=16)
    assert set(r) == {
        "navcoach",
        "navcoach_bf16",
        "plain",
        "plain_prio",
        "plain_autocast",
        "td3fd",
        "td3fd_autograd",
        "td3fd_layer_norm",
        "td3fd_bf16",
        "plain_td3",
        "plain_td3_autocast",
    }
    assert all(rate.cpu > 0 for rate in r.values())


def test_the_fast_paths_multiply_less_than_the_plain_updates():
    """The hand-written passes skip the critic's weight gradients in the actor's step and
    reuse the state's share of the critic: fewer product operations, counted, not assumed."""
    f = bench.product_flops(8, hidden=16)
    assert 0 < f["navcoach"] < f["plain"]
    assert 0 < f["td3fd"] < f["plain_td3"]
    assert f["plain_td3"] > f["plain"]  # twin critics and two updates per cycle


def test_report_has_a_table_with_targets(monkeypatch):
    monkeypatch.setattr(bench, "QUICK_CAPACITY", 10_000)
    monkeypatch.setattr(
        bench,
        "product_flops",
        lambda bs: {"navcoach": 2e9, "plain": 3e9, "td3fd": 4e9, "plain_td3": 5e9},
    )
    monkeypatch.setattr(
        bench,
        "bench_updates",
        lambda bs, s, r: {
            **dict.fromkeys(("navcoach", "plain", "plain_prio"), bench.Rate(10, 9)),
            "navcoach_bf16": bench.Rate(30.0, 29.0),
            "plain_autocast": bench.Rate(20.0, 19.0),
            "td3fd": bench.Rate(13.0, 12.0),
            "td3fd_autograd": bench.Rate(9.0, 8.0),
            "td3fd_layer_norm": bench.Rate(7.0, 6.0),
            "plain_td3": bench.Rate(10.0, 9.0),
            "td3fd_bf16": bench.Rate(25.0, 24.0),
            "plain_td3_autocast": bench.Rate(16.0, 15.0),
        },
    )
    args = argparse.Namespace(
        learner_batches=[32], learner_seconds=0.4, learner_rounds=1, learner_threads=1, quick=True
    )
    text = bench.run_bench(args)
    assert "| 32 | 10.0 (9.0) | 10.0 (9.0) | 1.00x | NOT met |" in text
    assert "| DDPG | 32 | 30.0 (29.0) | 3.00x | 20.0 (19.0) | 2.00x | 1.50x |" in text
    assert "| TD3 (`td3fd`) | 32 | 25.0 (24.0) | 2.50x | 16.0 (15.0) | 1.60x | 1.56x |" in text
    assert (
        "| 32 | 13.0 (12.0) | 9.0 (8.0) | 10.0 (9.0) | 1.30x | met | 0.90x | 7.0 (6.0) | 0.70x |"
        in text
    )
    assert "| DDPG | 32 | 2.00 | 3.00 | 1.50x |" in text
    assert "| TD3 (`td3fd`) | 32 | 4.00 | 5.00 | 1.25x |" in text
    assert "released code" in text
