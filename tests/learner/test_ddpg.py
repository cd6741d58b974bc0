"""The update: targets (terminated vs truncated), priorities term by term, soft updates."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from app.game.layout import GOAL_HEADING, PREV_V, PREV_W
from app.learner.config import LearnerConfig, LearnerConfigError
from app.learner.ddpg import DDPGAgent
from app.learner.networks import Actor, Critic, ObservationInput
from app.learner.replay import Batch, ReplayBuffer
from app.learner.updates import priorities, soft_update, td_target

TINY = LearnerConfig(hidden=32, batch_size=16, learning_starts=16)


def random_batch(n: int = 16, seed: int = 0, demo_every: int = 3, n_step: int = 1) -> Batch:
    """Rows of horizons 1 to ``n_step`` in turn (n-step rows, ``app.learner.replay``)."""
    g = torch.Generator().manual_seed(seed)
    return Batch(
        obs=torch.rand(n, 28, generator=g),
        actions=torch.rand(n, 2, generator=g) * 2 - 1,
        rewards=torch.randn(n, generator=g),
        next_obs=torch.rand(n, 28, generator=g),
        terminated=(torch.arange(n) % 4 == 0).float(),
        horizon=1.0 + torch.arange(n) % n_step,
        weights=torch.rand(n, generator=g) * 0.5 + 0.5,
        is_demo=torch.arange(n) % demo_every == 0,
        indices=np.arange(n),
    )


def test_actor_outputs_match_the_action_range():
    actor = Actor(32)
    a = actor(torch.randn(500, 28) * 10)
    assert a.shape == (500, 2)
    assert torch.all((a[:, 0] >= 0) & (a[:, 0] <= 1))
    assert torch.all((a[:, 1] >= -1) & (a[:, 1] <= 1))
    assert actor.action_low.tolist() == [0.0, -1.0] and "action_high" in actor.state_dict()
    assert Critic(32)(torch.rand(5, 28), torch.rand(5, 2)).shape == (5,)


def test_the_sincos_heading_input_is_continuous_behind_the_robot_and_the_angle_is_untouched():
    obs = torch.rand(2, 28)
    obs[:, GOAL_HEADING] = torch.tensor([0.999, -0.999])  # the goal just left and right of behind
    assert torch.equal(ObservationInput("angle")(obs), obs)
    x = ObservationInput("sincos")(obs)
    assert x.shape == (2, 29)
    sin, cos = x[:, GOAL_HEADING], x[:, GOAL_HEADING + 1]
    assert cos.tolist() == pytest.approx([-1.0, -1.0], abs=1e-4)  # both behind: nearly one input
    assert sin[0] > 0 > sin[1]  # and still which side
    assert torch.equal(x[:, :GOAL_HEADING], obs[:, :GOAL_HEADING])
    assert torch.equal(x[:, GOAL_HEADING + 2 :], obs[:, GOAL_HEADING + 1 :])
    assert Actor(16, heading_input="sincos").body[0].in_features == 29
    assert Critic(16, heading_input="sincos")(obs, torch.rand(2, 2)).shape == (2,)
    agent = DDPGAgent(LearnerConfig(hidden=16, heading_input="sincos"), seed=0)
    assert agent.actor.input.heading == agent.critics[0].input.heading == "sincos"
    with pytest.raises(ValueError, match="heading input must be one of"):
        ObservationInput("polar")


def test_an_actor_blind_to_the_previous_action_ignores_it_and_the_critic_still_sees_it():
    """``actor_previous_action=False``: changing prev_v and prev_w moves the critic's Q but
    not the actor's action, and the saved weights keep the stored layout's shape."""
    agent = DDPGAgent(LearnerConfig(hidden=16, actor_previous_action=False), seed=0)
    obs = torch.rand(4, 28)
    other = obs.clone()
    other[:, PREV_V : PREV_W + 1] = torch.rand(4, 2)
    assert torch.equal(agent.actor(obs), agent.actor(other))
    action = torch.rand(4, 2)
    assert not torch.equal(agent.critic(obs, action), agent.critic(other, action))
    assert agent.actor.body[0].in_features == 28
    assert "input.keep" not in agent.actor.state_dict()  # derived, so older files still load
    seeing = DDPGAgent(LearnerConfig(hidden=16), seed=0)
    assert not torch.equal(seeing.actor(obs), seeing.actor(other))


def test_target_stops_at_terminated_and_bootstraps_through_truncated():
    """A time-limit transition (truncated, not terminated) must bootstrap; a real end not."""
    buf = ReplayBuffer(4, alpha=0.0)
    obs = np.zeros((2, 28), np.float32)
    # the pool gives terminated and truncated apart; only terminated reaches the buffer
    terminated = np.array([True, False])
    truncated = np.array([False, True])
    assert truncated[1] and not terminated[1]
    buf.add(
        obs,
        np.zeros((2, 2), np.float32),
        np.array([1.0, 1.0], np.float32),
        obs,
        terminated,
        np.zeros(2, bool),
    )
    stored = buf.column("terminated")[:2, 0]
    np.testing.assert_array_equal(stored, [1.0, 0.0])
    y = td_target(
        torch.tensor([1.0, 1.0]),
        torch.tensor([10.0, 10.0]),
        torch.from_numpy(stored.copy()),
        torch.ones(2),
        gamma=0.9,
    )
    np.testing.assert_allclose(y.numpy(), [1.0, 1.0 + 0.9 * 10.0])


def test_a_collision_bootstraps_the_crash_value_and_nothing_else_changes():
    """Rows: a collision, an arrival, a step on the way (the config's reasons: -100 a step for
    good at gamma 0.9 is -1,000, so the collision's target is -200 + 0.9 x -1,000)."""
    cfg = LearnerConfig(crash_bootstrap_penalty=-100.0, gamma=0.9)
    assert cfg.crash_value == pytest.approx(-1000.0)
    assert LearnerConfig().crash_value == 0.0
    rewards = torch.tensor([-200.0, 100.0, 5.0])
    terminated = torch.tensor([1.0, 1.0, 0.0])
    next_q = torch.tensor([50.0, 50.0, 50.0])
    y = td_target(rewards, next_q, terminated, torch.ones(3), cfg.gamma, cfg.crash_value)
    np.testing.assert_allclose(y.numpy(), [-1100.0, 100.0, 5.0 + 0.9 * 50.0], rtol=1e-6)
    scaled = cfg.replace(reward_scale=0.1)
    assert scaled.crash_value == pytest.approx(-100.0)  # in the scaled units of the target


@pytest.mark.parametrize(
    ("fields", "message"),
    [({"crash_bootstrap_penalty": 5.0}, "must be <= 0"),
     ({"crash_bootstrap_penalty": -1.0, "gamma": 1.0}, "needs gamma < 1")],
)  # fmt: skip
def test_a_crash_bootstrap_that_is_no_penalty_or_has_no_horizon_is_refused(fields, message):
    with pytest.raises(LearnerConfigError, match=message):
        LearnerConfig(**fields)


def test_update_uses_the_targets_and_weights():
    agent = DDPGAgent(TINY, seed=0)
    batch = random_batch(n_step=3)
    with torch.no_grad():
        next_q = agent.critic_target(batch.next_obs, agent.actor_target(batch.next_obs))
        y = batch.rewards + 0.9**batch.horizon * (1 - batch.terminated) * next_q
        q = agent.critic(batch.obs, batch.actions)
    stats = agent.update(batch)
    expected = (batch.weights * (y - q) ** 2).mean()
    assert stats.metrics["critic_loss"].item() == pytest.approx(expected.item(), rel=1e-5)
    assert stats.metrics["q_mean"].item() == pytest.approx(q.mean().item(), rel=1e-5)
    assert stats.metrics["demo_fraction"].item() == pytest.approx(
        batch.is_demo.float().mean().item()
    )


def test_reward_scale_multiplies_the_rewards_in_the_target():
    cfg = TINY.replace(gamma=0.0, reward_scale=2.5)
    agent = DDPGAgent(cfg, seed=0)
    batch = random_batch()
    with torch.no_grad():
        q = agent.critic(batch.obs, batch.actions)
    stats = agent.update(batch)
    expected = (batch.weights * (2.5 * batch.rewards - q) ** 2).mean()
    assert stats.metrics["critic_loss"].item() == pytest.approx(expected.item(), rel=1e-5)


def test_priority_terms_and_grad_a_from_the_shared_backward_pass():
    cfg = LearnerConfig(hidden=32, per_lambda=0.2, per_eps=0.2, per_eps_demo=0.4)
    agent = DDPGAgent(cfg, seed=1)
    batch = random_batch(seed=2)
    # reference, computed the plain way before the update changes the critic
    with torch.no_grad():
        next_q = agent.critic_target(batch.next_obs, agent.actor_target(batch.next_obs))
        y = td_target(batch.rewards, next_q, batch.terminated, batch.horizon, cfg.gamma)
    a = batch.actions.clone().requires_grad_(True)
    q = agent.critic(batch.obs, a)
    (grad_a,) = torch.autograd.grad(q.sum(), a)
    delta = (y - q).detach()
    expected = (
        (delta**2 + 0.2 * (grad_a**2).sum(-1) + 0.2 + 0.4 * batch.is_demo.float()).double().numpy()
    )
    stats = agent.update(batch)
    np.testing.assert_allclose(stats.priorities, expected, rtol=1e-4)
    # eps_D lands on demonstrations only
    same = priorities(delta, grad_a, torch.zeros(16, dtype=torch.bool), cfg)
    diff = stats.priorities - same
    np.testing.assert_allclose(diff[batch.is_demo.numpy()], 0.4, rtol=1e-3)
    np.testing.assert_allclose(diff[~batch.is_demo.numpy()], 0.0, atol=1e-4)


def test_grad_a_survives_a_zero_td_error():
    """A sample whose TD error is exactly 0 still gets its |grad_a Q|^2 term."""
    cfg = LearnerConfig(hidden=16, per_lambda=1.0, per_eps=1e-6, per_eps_demo=0.0, gamma=0.0)
    agent = DDPGAgent(cfg, seed=3)
    batch = random_batch(n=4, seed=4)
    with torch.no_grad():
        q = agent.critic(batch.obs, batch.actions)
    batch = batch._replace(rewards=q.clone())  # gamma 0: target == Q, delta == 0
    a = batch.actions.clone().requires_grad_(True)
    (grad_a,) = torch.autograd.grad(agent.critic(batch.obs, a).sum(), a)
    stats = agent.update(batch)
    np.testing.assert_allclose(stats.priorities, (grad_a**2).sum(-1).numpy() + 1e-6, rtol=1e-3)


def test_soft_update():
    target = [torch.zeros(3), torch.ones(2)]
    source = [torch.ones(3), torch.zeros(2)]
    soft_update(target, source, 0.01)
    np.testing.assert_allclose(target[0].numpy(), 0.01)
    np.testing.assert_allclose(target[1].numpy(), 0.99)


def test_update_moves_targets_by_tau_and_learns_a_fixed_batch():
    agent = DDPGAgent(TINY.replace(tau=0.5, critic_lr=1e-3), seed=0)
    before = [p.clone() for p in agent.critic_target.parameters()]
    batch = random_batch()
    first = agent.update(batch).metrics["critic_loss"].item()
    for b, p, t in zip(
        before, agent.critic.parameters(), agent.critic_target.parameters(), strict=True
    ):
        np.testing.assert_allclose(
            t.detach().numpy(), (0.5 * b + 0.5 * p).detach().numpy(), rtol=1e-5, atol=1e-6
        )
    for _ in range(150):
        last = agent.update(batch).metrics["critic_loss"].item()
    assert last < first
    assert not any(p.requires_grad for p in agent.critic_target.parameters())
    assert all(p.requires_grad for p in agent.critic.parameters())


def test_state_dict_round_trip():
    a = DDPGAgent(TINY, seed=0)
    a.update(random_batch())
    b = DDPGAgent(TINY, seed=5)
    b.load_state_dict(a.state_dict())
    obs = np.random.default_rng(0).random(28, dtype=np.float32)
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    assert b.updates == 1


@pytest.mark.parametrize("fast_path", [True, False])
def test_the_averaged_actor_is_the_mean_of_the_actor_steps_then_a_running_average(fast_path):
    """``actor_average_tau``: the k-th actor step moves the average by max(tau, 1/k), so with
    a rate below 1/3 three steps leave the plain mean, and a fourth step at 1/4 < tau = 0.3
    moves it by 0.3. Critic-only steps (policy delay 2) leave it alone."""
    config = TINY.replace(actor_average_tau=0.3, policy_delay=2, fast_path=fast_path)
    agent = DDPGAgent(config, seed=0)
    snapshots = []
    for i in range(8):
        agent.update(random_batch(seed=i))
        if i % 2 == 0:  # an actor step
            snapshots.append([p.detach().clone() for p in agent.actor.parameters()])
    want = [sum(ps) / 3 for ps in zip(*snapshots[:3], strict=True)]
    want = [w + 0.3 * (p - w) for w, p in zip(want, snapshots[3], strict=True)]
    for w, got in zip(want, agent.actor_average.parameters(), strict=True):
        np.testing.assert_allclose(got.numpy(), w.numpy(), rtol=1e-5, atol=1e-6)
    obs = np.random.default_rng(0).random(28, dtype=np.float32)
    assert not np.allclose(agent.act_served(obs), agent.act(obs))
    assert agent.served_actor is agent.actor_average


def test_without_averaging_the_served_actor_is_the_actor_and_the_state_has_no_average():
    agent = DDPGAgent(TINY, seed=0)
    agent.update(random_batch())
    assert agent.served_actor is agent.actor and agent.actor_average is None
    assert "actor_average" not in agent.state_dict()


def test_the_average_survives_a_state_round_trip_and_an_older_state_starts_it_at_the_actor():
    config = TINY.replace(actor_average_tau=0.01)
    a = DDPGAgent(config, seed=0)
    for i in range(3):
        a.update(random_batch(seed=i))
    b = DDPGAgent(config, seed=5)
    b.load_state_dict(a.state_dict())
    obs = np.random.default_rng(0).random(28, dtype=np.float32)
    np.testing.assert_array_equal(a.act_served(obs), b.act_served(obs))
    assert b.updates == 3  # the average's rate follows the actor steps the state counts
    older = DDPGAgent(TINY, seed=0).state_dict()  # saved by a run without averaging
    b.load_state_dict(older)
    np.testing.assert_array_equal(b.act_served(obs), b.act(obs))


def test_split_second_layer_equals_one_dense_layer_on_the_concatenation():
    critic = Critic(24)
    obs, a = torch.rand(9, 28), torch.rand(9, 2)
    merge = torch.nn.Linear(26, 24)
    with torch.no_grad():
        merge.weight.copy_(torch.cat([critic.merge_state.weight, critic.merge_action.weight], 1))
        merge.bias.copy_(critic.merge_state.bias)
    h = torch.relu(critic.state_in(obs))
    h = torch.relu(merge(torch.cat([h, a], dim=-1)))
    expected = critic.q_out(torch.relu(critic.third(h))).squeeze(-1)
    np.testing.assert_allclose(
        critic(obs, a).detach().numpy(), expected.detach().numpy(), rtol=1e-5, atol=1e-6
    )


def agent_and_reference(cfg: LearnerConfig) -> tuple[DDPGAgent, DDPGAgent]:
    agent = DDPGAgent(cfg, seed=0)
    reference = DDPGAgent(cfg, seed=0)
    reference.load_state_dict(agent.state_dict())
    return agent, reference


def assert_one_adam_step_of(loss, reference, opt_state: dict, lr: float, stepped) -> None:
    """One autograd Adam step of ``loss`` on ``reference`` gives ``stepped``'s weights."""
    opt = torch.optim.Adam(reference.parameters(), lr=lr)
    opt.load_state_dict(opt_state)
    opt.zero_grad()
    loss.backward()
    opt.step()
    for p, r in zip(stepped.parameters(), reference.parameters(), strict=True):
        np.testing.assert_allclose(p.detach().numpy(), r.detach().numpy(), rtol=1e-4, atol=1e-6)


def test_critic_step_equals_the_autograd_critic_loss_step():
    cfg = TINY.replace(critic_lr=1e-2)
    agent, reference = agent_and_reference(cfg)
    batch = random_batch()
    agent.update(batch)
    with torch.no_grad():
        next_q = reference.critic_target(batch.next_obs, reference.actor_target(batch.next_obs))
        y = td_target(batch.rewards, next_q, batch.terminated, batch.horizon, cfg.gamma)
    critic = reference.critic
    loss = (batch.weights * (y - critic(batch.obs, batch.actions)).square()).mean()
    assert_one_adam_step_of(loss, critic, reference.critic_opt.state_dict(), 1e-2, agent.critic)


def test_actor_step_equals_the_autograd_actor_loss_step():
    cfg = TINY.replace(actor_lr=1e-2)
    agent, reference = agent_and_reference(cfg)
    batch = random_batch()
    agent.update(batch)
    # the reference: the textbook actor loss through autograd, on the critic of before the step
    actor = reference.actor
    loss = -reference.critic(batch.obs, actor(batch.obs)).mean()
    assert_one_adam_step_of(loss, actor, reference.actor_opt.state_dict(), 1e-2, agent.actor)


@pytest.mark.parametrize(
    ("q_filter", "decay", "updates", "weight"),
    [(True, 0, 0, 0.4), (False, 0, 0, 0.4), (False, 4, 1, 0.3), (False, 4, 4, 0.0)],
    ids=["q_filter", "unfiltered", "decaying", "decayed"],
)
def test_behaviour_cloning_step_equals_the_autograd_loss_step(q_filter, decay, updates, weight):
    """The term written out at the weight its schedule gives on step ``updates``
    (``bc_decay_updates``: 0.4 falling linearly to 0 at step 4, then 0)."""
    cfg = TINY.replace(actor_lr=1e-2, bc_weight=0.4, bc_q_filter=q_filter, bc_decay_updates=decay)
    agent, reference = agent_and_reference(cfg)
    agent.updates = reference.updates = updates
    batch = random_batch()
    critic, actor = reference.critic, reference.actor
    with torch.no_grad():
        q = critic(batch.obs, batch.actions)
        q_pi = critic(batch.obs, actor(batch.obs))
    keep = batch.is_demo & (q > q_pi) if q_filter else batch.is_demo
    assert 0 < int(keep.sum()) < int(batch.is_demo.sum()) or not q_filter  # the filter bites
    agent.update(batch)
    pi = actor(batch.obs)
    bc = ((pi - batch.actions).square().sum(-1) * keep).sum() / keep.sum()
    loss = -critic(batch.obs, pi).mean() + weight * q.abs().mean() * bc
    assert_one_adam_step_of(loss, actor, reference.actor_opt.state_dict(), 1e-2, agent.actor)


@pytest.mark.parametrize("turn_only", [False, True], ids=["both", "turn_only"])
def test_action_rate_step_equals_the_autograd_loss_step(turn_only):
    """The action-rate term written out: the actor's action against the previous action that
    each observation carries, over both components or (``actor_rate_turn_only``) the turn
    alone, the speed left to the critic."""
    cfg = TINY.replace(actor_lr=1e-2, actor_rate_weight=0.5, actor_rate_turn_only=turn_only)
    agent, reference = agent_and_reference(cfg)
    batch = random_batch()
    critic, actor = reference.critic, reference.actor
    with torch.no_grad():
        q = critic(batch.obs, batch.actions)
    agent.update(batch)
    pi = actor(batch.obs)
    covered = [PREV_W] if turn_only else [PREV_V, PREV_W]
    change = (pi[:, [c - PREV_V for c in covered]] - batch.obs[:, covered]).square().sum(-1).mean()
    loss = -critic(batch.obs, pi).mean() + 0.5 * q.abs().mean() * change
    assert_one_adam_step_of(loss, actor, reference.actor_opt.state_dict(), 1e-2, agent.actor)


CLONE = dict(demo_pretrain_updates=2, demo_pretrain_mode="clone")


def test_clone_anchor_step_equals_the_autograd_loss_step():
    """The anchor written out: the actor's action against the frozen clone's on every row,
    demonstrations or not; it starts when the clone is taken, and later actor steps leave it."""
    cfg = TINY.replace(actor_lr=1e-2, clone_anchor_weight=0.5, **CLONE)
    agent, reference = agent_and_reference(cfg)
    assert agent.actor_anchor is None  # no clone yet: the term is off
    for a in (agent, reference):
        a.clone(random_batch(seed=5))
        a.start_targets_at_actor()
    clone = copy.deepcopy(reference.actor)
    reference.update(random_batch(seed=6))  # the actors move away from the clone
    agent.update(random_batch(seed=6))
    batch = random_batch(seed=7)
    critic, actor = reference.critic, reference.actor
    with torch.no_grad():
        q = critic(batch.obs, batch.actions)
        anchor = clone(batch.obs)
    assert not torch.allclose(actor(batch.obs), anchor)
    agent.update(batch)
    pi = actor(batch.obs)
    loss = (
        -critic(batch.obs, pi).mean() + 0.5 * q.abs().mean() * (pi - anchor).square().sum(-1).mean()
    )
    assert_one_adam_step_of(loss, actor, reference.actor_opt.state_dict(), 1e-2, agent.actor)
    for p, c in zip(agent.actor_anchor.parameters(), clone.parameters(), strict=True):
        assert torch.equal(p, c)


def test_clone_anchor_survives_a_checkpoint_and_needs_a_clone():
    cfg = TINY.replace(clone_anchor_weight=0.5, **CLONE)
    agent = DDPGAgent(cfg, seed=0)
    agent.clone(random_batch())
    agent.start_targets_at_actor()
    agent.update(random_batch(seed=1))
    resumed = DDPGAgent(cfg, seed=1)
    resumed.load_state_dict(agent.state_dict())
    for p, c in zip(
        resumed.actor_anchor.parameters(), agent.actor_anchor.parameters(), strict=True
    ):
        assert torch.equal(p, c)
    assert "actor_anchor" not in DDPGAgent(cfg, seed=0).state_dict()  # no clone, no anchor
    for bad in ({}, {"demo_pretrain_mode": "clone"}, {"demo_pretrain_updates": 2}):
        with pytest.raises(LearnerConfigError, match="clone_anchor_weight"):
            LearnerConfig(clone_anchor_weight=0.5, **bad)
    with pytest.raises(LearnerConfigError, match="clone_anchor_weight"):
        LearnerConfig(clone_anchor_weight=-0.5, **CLONE)


def test_behaviour_cloning_without_kept_rows_adds_nothing():
    from app.learner.updates import bc_gradient

    batch = random_batch()._replace(is_demo=torch.zeros(16, dtype=torch.bool))
    pi = torch.rand(16, 2)
    grad = bc_gradient(pi, batch, torch.ones(16), torch.zeros(16), TINY.replace(bc_weight=1.0), 1.0)
    assert torch.equal(grad, torch.zeros_like(pi))


def test_bfloat16_update_follows_the_float32_one():
    """Wide enough (300) for the large products to take bfloat16: one update's gradients point
    where float32's do (the weights after Adam's first step are not compared: it moves each
    weight by about lr whatever its gradient's size, so a tiny gradient's flipped sign shows
    at full size), and repeated updates fit the batch."""
    config = TINY.replace(hidden=300, batch_size=64, critic_lr=1e-3)
    fp32 = DDPGAgent(config, seed=0)
    bf16 = DDPGAgent(config.replace(update_precision="bfloat16"), seed=0)
    batch = random_batch(64)
    s32, s16 = fp32.update(batch), bf16.update(batch)
    for net32, net16 in ((fp32.critic, bf16.critic), (fp32.actor, bf16.actor)):
        for a, b in zip(net32.parameters(), net16.parameters(), strict=True):
            assert b.grad.dtype == torch.float32
            assert (
                torch.nn.functional.cosine_similarity(a.grad.flatten(), b.grad.flatten(), 0) > 0.99
            )
    assert not torch.equal(fp32.critic.third.weight.grad, bf16.critic.third.weight.grad)
    np.testing.assert_allclose(s16.priorities, s32.priorities, rtol=1e-2)
    first = s16.metrics["critic_loss"].item()
    for _ in range(100):
        last = bf16.update(batch).metrics["critic_loss"].item()
    assert last < 0.5 * first


def test_bfloat16_warns_where_the_cpu_only_emulates_it(monkeypatch, recwarn):
    from app.learner import backprop

    monkeypatch.setattr(backprop, "native_bfloat16", lambda: True)
    DDPGAgent(TINY.replace(update_precision="bfloat16"))
    assert not recwarn.list
    monkeypatch.setattr(backprop, "native_bfloat16", lambda: False)
    with pytest.warns(UserWarning, match="emulated"):
        DDPGAgent(TINY.replace(update_precision="bfloat16"))
    DDPGAgent(TINY)  # float32 never warns
    assert len(recwarn.list) == 0
