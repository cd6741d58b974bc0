"""The CPU fast path (hand-written passes) against the autograd update, preset by preset, and
TD3's three switches one by one; the device setting's refusals."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from app.learner import updates
from app.learner.config import PRESETS, LearnerConfig, LearnerConfigError, preset_config
from app.learner.ddpg import DDPGAgent
from app.learner.updates import target_action, td_target
from tests.learner.test_ddpg import random_batch

SMALL = dict(hidden=32, batch_size=16, learning_starts=16, actor_lr=1e-2, critic_lr=1e-2)


def twins(config) -> tuple[DDPGAgent, DDPGAgent]:
    fast = DDPGAgent(config, seed=0)
    slow = DDPGAgent(config.replace(fast_path=False), seed=0)
    slow.load_state_dict(fast.state_dict())
    assert fast.fast_path and not slow.fast_path
    return fast, slow


def assert_same_networks(a: DDPGAgent, b: DDPGAgent) -> None:
    nets_a = [a.actor, a.actor_target, *a.critics, *a.critic_targets]
    nets_b = [b.actor, b.actor_target, *b.critics, *b.critic_targets]
    for net_a, net_b in zip(nets_a, nets_b, strict=True):
        for p, q in zip(net_a.parameters(), net_b.parameters(), strict=True):
            np.testing.assert_allclose(p.detach().numpy(), q.detach().numpy(), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize(
    "terms",
    [{}, {"bc_weight": 0.4}, {"actor_preact_weight": 0.01}, {"crash_bootstrap_penalty": -1.0, "n_step": 1},
     {"n_step": 3}, {"critic_huber_delta": 0.5}, {"heading_input": "sincos"},
     {"actor_rate_weight": 0.05, "actor_preact_weight": 0.01, "bc_weight": 0.4},
     {"actor_rate_weight": 0.05, "actor_rate_turn_only": True},
     {"actor_rate_weight": 0.05, "actor_rate_turn_only": True, "actor_previous_action": False},
     {"actor_warmup_updates": 2}, {"bc_weight": 0.4, "bc_decay_updates": 2, "bc_q_filter": False},
     {"clone_anchor_weight": 0.3, "demo_pretrain_updates": 2, "demo_pretrain_mode": "clone",
      "actor_rate_weight": 0.05}],
    ids=["", "bc", "preact", "crash", "n_step", "huber", "sincos", "rate", "rate_turn",
         "blind_rate_turn", "actor_warmup", "bc_decay", "clone_anchor"],
)  # fmt: skip
def test_fast_path_equals_autograd_for_every_preset(preset, terms):
    """Three steps (an actor step, a critic-only step under policy_delay 2, an actor step):
    same weights, priorities and metrics by both paths, with the same smoothing noise. (The
    crash case sets one-step rows: the config refuses it with n-step, as td3fd-crowd has.)"""
    config = preset_config(preset, **SMALL, **terms)
    fast, slow = twins(config)
    if config.clone_anchor_weight:  # an anchor away from the actor, so that it pulls at once
        for agent in (fast, slow):
            agent.actor_anchor = DDPGAgent(config, seed=1).actor.requires_grad_(False)
    # seeds 10-12 with n-step rows give a td3 critic weight a gradient of 1e-10, where Adam's
    # step (g / (|g| + 1e-8)) turns the two paths' rounding into a 0.05 lr difference
    base = 20 if config.n_step > 1 else 10
    for i in range(3):
        batch = random_batch(seed=base + i, n_step=config.n_step)
        torch.manual_seed(100 + i)
        got = fast.update(batch)
        torch.manual_seed(100 + i)
        want = slow.update(batch)
        np.testing.assert_allclose(got.priorities, want.priorities, rtol=1e-4, atol=1e-6)
        assert got.metrics.keys() == want.metrics.keys()
        for name in got.metrics:
            np.testing.assert_allclose(
                got.metrics[name].item(), want.metrics[name].item(), rtol=1e-4, atol=1e-6,
                err_msg=name,
            )  # fmt: skip
        assert_same_networks(fast, slow)
    assert fast.updates == slow.updates == 3


def test_clipped_double_q_takes_the_smaller_target():
    cfg = preset_config("td3", **SMALL, target_noise=0.0, gamma=0.9)
    agent = DDPGAgent(cfg, seed=0)
    assert len(agent.critics) == 2
    assert not torch.equal(agent.critics[0].q_out.weight, agent.critics[1].q_out.weight)
    batch = random_batch()
    with torch.no_grad():
        a2 = agent.actor_target(batch.next_obs)
        q1, q2 = (t(batch.next_obs, a2) for t in agent.critic_targets)
        y = td_target(batch.rewards, torch.minimum(q1, q2), batch.terminated, batch.horizon, 0.9)
        q = agent.critic(batch.obs, batch.actions)
    stats = agent.update(batch)
    expected = (batch.weights * (y - q) ** 2).mean()
    assert stats.metrics["critic_loss"].item() == pytest.approx(expected.item(), rel=1e-5)


def test_target_smoothing_stays_in_the_box_and_within_the_clip():
    cfg = preset_config("td3", target_noise=5.0, target_noise_clip=0.5)
    pi = torch.tensor([[0.5, 0.0]]).repeat(2000, 1)
    smoothed = target_action(pi, cfg)
    moved = smoothed - pi
    assert moved.abs().max(0).values.tolist() == pytest.approx([0.25, 0.5])  # clip * half range
    assert torch.all((smoothed[:, 0] >= 0) & (smoothed[:, 0] <= 1))
    edge = target_action(torch.tensor([[1.0, -1.0]]).repeat(500, 1), cfg)
    assert torch.all(edge[:, 0] <= 1) and torch.all(edge[:, 1] >= -1)
    assert torch.equal(target_action(pi, cfg.replace(target_noise=0.0)), pi)


def test_delayed_actor_moves_only_every_second_step_with_the_targets():
    agent = DDPGAgent(preset_config("td3fd", **SMALL), seed=0)

    def snapshot(net):
        return [p.detach().clone() for p in net.parameters()]

    first = agent.update(random_batch(seed=1))
    assert np.isfinite(first.metrics["actor_loss"].item())
    actor, actor_t, critic_t = (
        snapshot(agent.actor),
        snapshot(agent.actor_target),
        snapshot(agent.critic_target),
    )
    critic = snapshot(agent.critic)
    second = agent.update(random_batch(seed=2))
    assert np.isnan(second.metrics["actor_loss"].item())  # no actor step, so no actor loss
    for before, net in ((actor, agent.actor), (actor_t, agent.actor_target)):
        assert all(torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True))
    assert all(
        torch.equal(a, b) for a, b in zip(critic_t, agent.critic_target.parameters(), strict=False)
    )
    assert not all(
        torch.equal(a, b) for a, b in zip(critic, agent.critic.parameters(), strict=False)
    )
    agent.update(random_batch(seed=3))
    assert not all(torch.equal(a, b) for a, b in zip(actor, agent.actor.parameters(), strict=False))


def test_collapse_metrics_split_demonstrations_from_agent_rows():
    agent = DDPGAgent(preset_config("ddpgfd", **SMALL), seed=0)
    batch = random_batch(demo_every=2)
    with torch.no_grad():
        q = agent.critic(batch.obs, batch.actions)
        pi = agent.actor(batch.obs)
        q_pi = agent.critic(batch.obs, pi)
    m = agent.update(batch).metrics
    demo = batch.is_demo
    assert m["q_demo"].item() == pytest.approx(q[demo].mean().item(), rel=1e-5)
    assert m["q_pi_demo"].item() == pytest.approx(q_pi[demo].mean().item(), rel=1e-5)
    gap = (pi - batch.actions).square().sum(-1)
    assert m["actor_demo_gap"].item() == pytest.approx(gap[demo].mean().item(), rel=1e-5)
    assert m["actor_demo_gap"].item() != pytest.approx(gap.mean().item(), rel=1e-3)
    loss = m["critic_loss"].item()
    halves = (m["critic_loss_demo"].item() + m["critic_loss_agent"].item()) / 2
    assert loss == pytest.approx(halves, rel=1e-5)  # half the rows are demonstrations
    assert 0.0 <= m["actor_saturation"].item() <= 1.0
    no_demo = agent.update(batch._replace(is_demo=torch.zeros(16, dtype=torch.bool))).metrics
    assert np.isnan(no_demo["q_demo"].item()) and np.isnan(no_demo["critic_loss_demo"].item())
    assert np.isnan(no_demo["actor_demo_gap"].item())


def test_old_single_critic_state_loads_and_twin_mismatch_is_refused():
    agent = DDPGAgent(preset_config("ddpgfd", **SMALL), seed=0)
    state = agent.state_dict()
    old = {k: v for k, v in state.items() if k not in ("critics", "critic_targets")}
    old["critic"], old["critic_target"] = state["critics"][0], state["critic_targets"][0]
    again = DDPGAgent(preset_config("ddpgfd", **SMALL), seed=1)
    again.load_state_dict(old)
    assert torch.equal(again.critic.q_out.weight, agent.critic.q_out.weight)
    with pytest.raises(ValueError, match="1 critic"):
        DDPGAgent(preset_config("td3fd", **SMALL), seed=0).load_state_dict(state)


def test_cuda_without_cuda_is_refused_at_start():
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA; the refusal is for machines without it")
    with pytest.raises(LearnerConfigError, match="no CUDA device"):
        DDPGAgent(preset_config("td3fd", **SMALL, device="cuda"))
    assert DDPGAgent(preset_config("td3fd", **SMALL, device="auto")).device.type == "cpu"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (none here)")
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_cuda_update_follows_the_cpu_one(preset):
    cpu = DDPGAgent(preset_config(preset, **SMALL, device="cpu", fast_path=False), seed=0)
    gpu = DDPGAgent(preset_config(preset, **SMALL, device="cuda"), seed=0)
    gpu.load_state_dict(cpu.state_dict())
    batch = random_batch()
    got, want = gpu.update(batch), cpu.update(batch)
    np.testing.assert_allclose(got.priorities, want.priorities, rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize("fast_path", [True, False], ids=["fast", "autograd"])
def test_the_preactivation_term_pulls_a_saturated_actor_off_its_bounds(fast_path):
    """An actor whose speed head starts deep in the sigmoid's flat tail (z = 8) is pulled back
    towards where the head has a slope by the term, and stays there without it."""

    def speed_preactivation(weight: float) -> float:
        small = {**SMALL, "actor_lr": 1e-3}
        cfg = preset_config("ddpg", **small, fast_path=fast_path, actor_preact_weight=weight)
        agent = DDPGAgent(cfg, seed=0)
        with torch.no_grad():
            agent.actor.body[-1].bias[0] = 8.0
        for i in range(60):
            agent.update(random_batch(seed=i))
        return agent.actor.preact(random_batch(seed=99).obs)[:, 0].mean().item()

    assert speed_preactivation(0.0) > 7.5
    assert speed_preactivation(1.0) < 4.0


def test_a_normalised_critic_takes_the_autograd_path_and_learns():
    """``critic_layer_norm``: the fast path does not cover it, so the agent updates through
    autograd on every preset; repeated steps on one batch fit its targets."""
    config = preset_config("td3fd", **SMALL, critic_layer_norm=True)
    agent = DDPGAgent(config, seed=0)
    assert not agent.fast_path
    assert all(isinstance(n, torch.nn.LayerNorm) for c in agent.critics for n in c.norms)
    plain = DDPGAgent(config.replace(critic_layer_norm=False), seed=0)
    assert plain.fast_path and not list(plain.critic.norms.parameters())
    batch = random_batch(seed=3)
    first = agent.update(batch).metrics["critic_loss"].item()
    for _ in range(30):
        last = agent.update(batch).metrics["critic_loss"].item()
    assert last < 0.5 * first
    copy = DDPGAgent(config, seed=1)
    copy.load_state_dict(agent.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(
            copy.critic(batch.obs, batch.actions), agent.critic(batch.obs, batch.actions)
        )


def test_the_huber_critic_loss_caps_each_rows_error_and_keeps_the_square_below_it():
    """Its gradient is the squared error's below delta and ``2 delta`` in size above, which is
    what the fast path's clipped error computes; 0 keeps the squared error."""
    target = torch.tensor([-300.0, -0.5, 0.0, 0.2, 40.0])
    q = torch.zeros(5, requires_grad=True)
    huber = LearnerConfig(critic_huber_delta=1.0)
    (grad,) = torch.autograd.grad(updates.critic_row_loss(target, q, huber).sum(), q)
    assert grad.tolist() == pytest.approx([2.0, 1.0, 0.0, -0.4, -2.0])
    assert (-2.0 * updates.critic_row_error(target - q.detach(), huber)).tolist() == (
        pytest.approx(grad.tolist())
    )
    plain = LearnerConfig()
    assert updates.critic_row_loss(target, q, plain).tolist() == pytest.approx(
        target.square().tolist()
    )
    with pytest.raises(LearnerConfigError, match="critic_huber_delta"):
        LearnerConfig(critic_huber_delta=-1.0)


@pytest.mark.parametrize("fast_path", [True, False], ids=["fast", "autograd"])
def test_the_critics_warm_up_holds_the_actor_and_moves_the_targets(fast_path):
    agent = DDPGAgent(preset_config("td3fd", **SMALL, actor_warmup_updates=3, fast_path=fast_path))

    def snapshot(net):
        return [p.detach().clone() for p in net.parameters()]

    def same(before, net):
        return all(torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True))

    actor, actor_t, critic_t = map(snapshot, (agent.actor, agent.actor_target, agent.critic_target))
    for seed in range(3):  # updates 0-2: warm-up; 0 and 2 are on the targets' schedule
        stats = agent.update(random_batch(seed=seed))
        assert np.isnan(stats.metrics["actor_loss"].item())
    assert same(actor, agent.actor) and same(actor_t, agent.actor_target)
    assert not same(critic_t, agent.critic_target)  # the targets moved towards the critic
    agent.update(random_batch(seed=3))  # update 3: off the schedule under policy_delay 2
    assert same(actor, agent.actor)
    stats = agent.update(random_batch(seed=4))  # update 4: the first actor step
    assert np.isfinite(stats.metrics["actor_loss"].item()) and not same(actor, agent.actor)
