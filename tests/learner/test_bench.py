"""The learner benchmark runs end to end at toy sizes and reports against its baselines."""

from __future__ import annotations

import argparse

import numpy as np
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


def test_update_bench_and_baseline_agree_on_the_priorities():
    agent = bench.DDPGAgent(bench.LearnerConfig(hidden=16, batch_size=8), seed=0)
    baseline = bench.BaselineDDPG(agent, with_priorities=True)
    batch = bench._random_batch(8, np.random.default_rng(0))
    np.testing.assert_allclose(baseline.update(batch), agent.update(batch).priorities, rtol=1e-5)
    r = bench.bench_updates(16, 0.3, 1, hidden=16)
    assert set(r) == {
        "navcoach",
        "navcoach_mkl",
        "navcoach_bf16",
        "plain",
        "plain_prio",
        "plain_autocast",
    }


def test_the_mkl_only_variant_restores_the_fused_path():
    before = bench.backprop.use_onednn(True)
    try:
        bench.bench_updates(8, 0.2, 1, hidden=300)  # wide enough for the large-product path
        assert bench.backprop._onednn
    finally:
        bench.backprop.use_onednn(before)


def test_report_has_a_table_with_targets(monkeypatch):
    monkeypatch.setattr(bench, "QUICK_CAPACITY", 10_000)
    monkeypatch.setattr(
        bench,
        "bench_updates",
        lambda bs, s, r: {
            **dict.fromkeys(("navcoach", "navcoach_mkl", "plain", "plain_prio"), bench.Rate(10, 9)),
            "navcoach_bf16": bench.Rate(30.0, 29.0),
            "plain_autocast": bench.Rate(20.0, 19.0),
        },
    )
    args = argparse.Namespace(
        learner_batches=[32], learner_seconds=0.4, learner_rounds=1, learner_threads=1, quick=True
    )
    text = bench.run_bench(args)
    assert "| 32 | 10.0 (9.0) | 10.0 (9.0) | 1.00x | NOT met |" in text
    assert "| 32 | 30.0 (29.0) | 3.00x | 20.0 (19.0) | 2.00x | 1.50x |" in text
    assert "released code" in text
