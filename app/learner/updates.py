"""One gradient step of DDPG / DDPGfD / TD3 on a sampled batch, two ways that compute the same.

The step (REFERENCE.md sections 1 and 5):
- TD target ``y = r * reward_scale + gamma^h * (1 - terminated) * min_k Q'_k(s', a')`` (a
  collision plus ``gamma * crash_bootstrap_penalty / (1 - gamma)`` when that is set) with
  ``a' = clip(pi'(s') + clip(N(0, target_noise), +-target_noise_clip) * half_range)``; the min
  runs over one critic (DDPG) or two (``twin_critics``, clipped double-Q). Bootstrapping stops
  at ``terminated`` and goes on through ``truncated`` (a time limit is not a terminal state).
  ``h`` is the row's horizon: 1, or with ``n_step`` the rewards the replay buffer summed into
  ``r`` (``app.learner.replay``), ``s'`` then being the state after the last of them.
- Each critic ``k`` descends ``mean_i w_i (y_i - Q_k(s_i, a_i))^2`` (PER importance weights);
  with ``critic_huber_delta`` the square is twice the Huber loss (:func:`critic_row_loss`).
- Every ``policy_delay``-th step (from step ``actor_warmup_updates`` on; the targets still move
  on that schedule before it) the actor descends ``-mean Q_1(s, pi(s))`` (plus, with
  ``bc_weight`` > 0, ``w * mean|Q_1(s, a)| * mean over kept demonstration rows of
  |pi(s) - a|^2``, ``w`` the weight of :func:`bc_weight_now`; a row is kept when it is a
  demonstration and, with ``bc_q_filter``, when ``Q_1(s, a) > Q_1(s, pi(s))``; plus, with
  ``actor_preact_weight`` > 0, ``actor_preact_weight * mean|Q_1(s, a)| * mean |z|^2`` on the
  actor's pre-activation ``z``;
  plus, with ``actor_rate_weight`` > 0, ``actor_rate_weight * mean|Q_1(s, a)| * mean
  |pi(s) - a_prev(s)|^2``, ``a_prev`` the previous step's executed action that the
  observation carries, over the turn alone with ``actor_rate_turn_only``; plus, once a clone
  exists, ``clone_anchor_weight * mean|Q_1(s, a)| * mean |pi(s) - pi_clone(s)|^2``,
  ``pi_clone`` the actor as cloned, frozen), and the target networks move by ``tau``. Both
  the critic's and the actor's gradient are taken on the critic as it was before this step.
- A pre-training step with ``demo_pretrain_mode='clone'`` is none of this: the actor alone
  descends :func:`clone_loss` (:meth:`app.learner.ddpg.DDPGAgent.clone`).
- Priority ``p_i = delta_i^2 + lambda |grad_a Q_1(s_i, a_i)|^2 + eps`` plus ``eps_D`` for
  demonstrations, with ``delta`` the first critic's TD error.

:func:`autograd_update` is the reference, on any device. :func:`handwritten_update` runs the
passes of :mod:`app.learner.backprop` on the CPU, faster (``navcoach bench learner``), and is
tested equal to it for every preset (``tests/learner/test_update_paths.py``). The metrics of
each step (:func:`step_metrics`) include what tells an early collapse apart: the critic's loss
and Q on demonstrations against the agent's own rows, Q of the actor's action on the
demonstrated states, how saturated the actor's outputs are, and how far the actor's actions
are from the demonstrated ones on those states (``actor_demo_gap``, mean ``|pi(s) - a|^2``:
whether a cloned actor drifts from the players, and when).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from app.game.layout import ACTION_HIGH, ACTION_LOW, PREV_V, PREV_W
from app.learner import backprop
from app.learner.config import LearnerConfig
from app.learner.networks import Actor
from app.learner.replay import Batch

if TYPE_CHECKING:
    from app.learner.ddpg import DDPGAgent

SATURATED = 0.01
"""An action component within this of its bound counts as saturated (sigmoid/tanh flat)."""


class UpdateStats(NamedTuple):
    priorities: np.ndarray
    metrics: dict[str, torch.Tensor]
    """0-d tensors, NaN where a step has no value (no demonstration in the batch, no actor
    step): reading them costs nothing until metrics are written."""
    td_error: torch.Tensor
    """The first critic's TD error of each row, [B]: what the learner writes back about the
    demonstrations it sampled (``app.learner.demonstrations``)."""


def td_target(
    rewards: torch.Tensor,
    next_q: torch.Tensor,
    terminated: torch.Tensor,
    horizon: torch.Tensor,
    gamma: float,
    crash_value: float = 0.0,
) -> torch.Tensor:
    """``r + gamma^h * (1 - terminated) * Q'(s', pi'(s'))``; truncation still bootstraps; a
    collision (terminated with a negative reward; an arrival's is positive; one-step rows
    only, ``LearnerConfig`` refuses it with ``n_step``) bootstraps ``crash_value`` instead of
    nothing (``LearnerConfig.crash_value``)."""
    discount = torch.pow(gamma, horizon)
    target = rewards + discount * (1.0 - terminated) * next_q
    if crash_value:
        target = target + discount * crash_value * terminated * (rewards < 0)
    return target


def batch_target(batch: Batch, next_q: torch.Tensor, config: LearnerConfig) -> torch.Tensor:
    """The TD target of a sampled batch (rewards scaled, each row's horizon, the crash value)."""
    return td_target(
        batch.rewards * config.reward_scale,
        next_q,
        batch.terminated,
        batch.horizon,
        config.gamma,
        config.crash_value,
    )


def critic_row_loss(target: torch.Tensor, q: torch.Tensor, config: LearnerConfig):
    """Each row's critic loss: the squared TD error, or with ``critic_huber_delta`` twice
    the Huber loss (the same gradient below delta, at most ``2 delta`` in size above)."""
    if config.critic_huber_delta > 0:
        return 2.0 * F.huber_loss(q, target, reduction="none", delta=config.critic_huber_delta)
    return (target - q).square()


def critic_row_error(td_error: torch.Tensor, config: LearnerConfig) -> torch.Tensor:
    """The TD error as :func:`critic_row_loss` weighs it (its gradient over 2): clipped to
    ``critic_huber_delta`` where that is set (the fast path's form of it)."""
    delta = config.critic_huber_delta
    return td_error.clamp(-delta, delta) if delta > 0 else td_error


def soft_update(target: list[torch.Tensor], source: list[torch.Tensor], tau: float) -> None:
    """``target <- (1 - tau) * target + tau * source``, one fused call per network."""
    with torch.no_grad():
        torch._foreach_lerp_(target, source, tau)


def target_action(next_pi: torch.Tensor, config: LearnerConfig) -> torch.Tensor:
    """TD3's target policy smoothing (a no-op at ``target_noise`` 0): clipped Gaussian noise in
    units of half each action's range, the result clipped to the action box."""
    if config.target_noise == 0:
        return next_pi
    low = torch.tensor(ACTION_LOW, dtype=next_pi.dtype, device=next_pi.device)
    high = torch.tensor(ACTION_HIGH, dtype=next_pi.dtype, device=next_pi.device)
    clip = config.target_noise_clip
    noise = (torch.randn_like(next_pi) * config.target_noise).clamp_(-clip, clip)
    return torch.maximum(torch.minimum(next_pi + noise * (high - low) / 2, high), low)


def priorities(
    td_error: torch.Tensor, grad_a: torch.Tensor, is_demo: torch.Tensor, config: LearnerConfig
) -> np.ndarray:
    """``delta^2 + lambda |grad_a Q|^2 + eps (+ eps_D for demonstrations)``."""
    p = (
        td_error.square()
        + config.per_lambda * grad_a.square().sum(dim=-1)
        + config.per_eps
        + config.per_eps_demo * is_demo.to(td_error.dtype)
    )
    return p.detach().double().cpu().numpy()


def bc_keep(batch: Batch, q: torch.Tensor, q_pi: torch.Tensor, config: LearnerConfig):
    """The demonstration rows behaviour cloning imitates (the Q-filter, when on)."""
    return batch.is_demo & (q > q_pi) if config.bc_q_filter else batch.is_demo


def bc_weight_now(config: LearnerConfig, updates: int) -> float:
    """The cloning term's weight at gradient step ``updates``: ``bc_weight``, or with
    ``bc_decay_updates`` its linear fall to 0 at that step."""
    if not config.bc_decay_updates:
        return config.bc_weight
    return config.bc_weight * max(0.0, 1.0 - updates / config.bc_decay_updates)


def bc_gradient(
    pi: torch.Tensor,
    batch: Batch,
    q: torch.Tensor,
    q_pi: torch.Tensor,
    config: LearnerConfig,
    weight: float,
) -> torch.Tensor:
    """d/dpi of the behaviour-cloning term at ``weight`` (see the module docstring); zero rows
    elsewhere."""
    keep = bc_keep(batch, q, q_pi, config)
    scale = weight * q.abs().mean() * 2.0 / keep.sum().clamp(min=1)
    return (pi - batch.actions) * (keep.unsqueeze(-1) * scale)


def preact_gradient(z: torch.Tensor, q: torch.Tensor, config: LearnerConfig) -> torch.Tensor:
    """d/dz of the pre-activation term (see the module docstring)."""
    return z * (config.actor_preact_weight * q.abs().mean() * 2.0 / z.shape[0])


def previous_action(obs: torch.Tensor) -> torch.Tensor:
    """The action executed on the step before each observation, which it carries (``[v, w]``
    as fractions of v_max and w_max, the action's own units: ``app.game.layout``)."""
    return obs[:, PREV_V : PREV_W + 1]


def action_change(pi: torch.Tensor, obs: torch.Tensor, config: LearnerConfig) -> torch.Tensor:
    """``pi(s) - a_prev(s)`` in the components the action-rate term covers (the turn alone
    with ``actor_rate_turn_only``; the others are 0)."""
    change = pi - previous_action(obs)
    if config.actor_rate_turn_only:
        change[:, 0] = 0.0  # the speed (component 0) is left to the critic
    return change


def pull_loss(change: torch.Tensor, weight: float, q: torch.Tensor) -> torch.Tensor:
    """``weight * mean|Q(s, a)| * mean over rows of |change|^2``: the action-rate term and the
    clone anchor, each pulling the actor's action towards another one on every row."""
    return weight * q.abs().mean() * change.square().sum(-1).mean()


def pull_gradient(change: torch.Tensor, weight: float, q: torch.Tensor) -> torch.Tensor:
    """d/dpi of :func:`pull_loss` (``change`` is ``pi`` minus a constant)."""
    return change * (weight * q.abs().mean() * 2.0 / change.shape[0])


def clone_loss(actor: Actor, batch: Batch) -> torch.Tensor:
    """Mean ``|pi(s) - a|^2`` over the batch's demonstration rows: the actor's loss in a
    pre-training step with ``demo_pretrain_mode='clone'`` (no critic involved)."""
    demo = batch.is_demo.to(batch.actions.dtype)
    cloned = (actor(batch.obs) - batch.actions).square().sum(-1)
    return (cloned * demo).sum() / demo.sum().clamp(min=1)


def _mean_where(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` over ``mask`` (NaN when the mask is empty), without a sync."""
    return (values * mask).sum() / mask.sum()


def step_metrics(
    batch: Batch,
    td_error: torch.Tensor,
    q: torch.Tensor,
    q_pi: torch.Tensor | None,
    pi: torch.Tensor | None,
) -> dict[str, torch.Tensor]:
    """The step's figures (first critic); ``q_pi``/``pi`` are None on a step without the actor."""
    demo = batch.is_demo.to(q.dtype)
    loss = batch.weights * td_error.square()
    nan = torch.full((), float("nan"), device=q.device)
    metrics = {
        "critic_loss": loss.mean(),
        "critic_loss_demo": _mean_where(loss, demo),
        "critic_loss_agent": _mean_where(loss, 1 - demo),
        "q_mean": q.mean(),
        "q_demo": _mean_where(q, demo),
        "demo_fraction": demo.mean(),
        "actor_loss": nan,
        "q_pi_demo": nan,
        "actor_saturation": nan,
        "actor_demo_gap": nan,
    }
    if q_pi is not None:
        low = torch.tensor(ACTION_LOW, dtype=pi.dtype, device=pi.device)
        high = torch.tensor(ACTION_HIGH, dtype=pi.dtype, device=pi.device)
        saturated = (pi - low < SATURATED) | (high - pi < SATURATED)
        metrics.update(
            actor_loss=-q_pi.mean(),
            q_pi_demo=_mean_where(q_pi, demo),
            actor_saturation=saturated.to(q.dtype).mean(),
            actor_demo_gap=_mean_where((pi - batch.actions).square().sum(-1), demo),
        )
    return {k: v.detach() for k, v in metrics.items()}


def _targets_due(agent: DDPGAgent) -> bool:
    """The targets move every ``policy_delay``-th step, with the actor's step when it has one."""
    return agent.updates % agent.config.policy_delay == 0


def _actor_step_due(agent: DDPGAgent) -> bool:
    """An actor step: on the targets' schedule, once the critic's warm-up is over."""
    return _targets_due(agent) and agent.updates >= agent.config.actor_warmup_updates


def _finish_step(agent: DDPGAgent, actor_step: bool) -> None:
    """The actor's step (its gradients already set), then the targets on their schedule,
    which runs on through the critics' warm-up, then the averaged actor."""
    if actor_step:
        agent.actor_opt.step()
    if _targets_due(agent):
        for target_params, params in agent.target_pairs:
            soft_update(target_params, params, agent.config.tau)
    if actor_step:
        agent.average_actor()


def autograd_update(agent: DDPGAgent, batch: Batch) -> UpdateStats:
    """The step through autograd, on the agent's device (the reference for the fast path)."""
    cfg = agent.config
    actor_step = _actor_step_due(agent)
    with torch.autocast(
        agent.device.type, dtype=torch.bfloat16, enabled=cfg.update_precision == "bfloat16"
    ):
        with torch.no_grad():
            next_pi = target_action(agent.actor_target(batch.next_obs).float(), cfg)
            next_q = torch.stack(
                [t(batch.next_obs, next_pi).float() for t in agent.critic_targets]
            ).amin(0)
            target = batch_target(batch, next_q, cfg)
        actions = batch.actions.clone().requires_grad_(True)
        qs = [critic(batch.obs, actions).float() for critic in agent.critics]
        (grad_a,) = torch.autograd.grad(qs[0].sum(), actions, retain_graph=True)
        pi = q_pi = None
        if actor_step:  # on the critic before its step
            z = agent.actor.preact(batch.obs).float()
            pi = Actor.squash(z)
            q_pi = agent.critic(batch.obs, pi).float()
            actor_loss = -q_pi.mean()
            if cfg.actor_preact_weight > 0:
                scale = cfg.actor_preact_weight * qs[0].detach().abs().mean()
                actor_loss = actor_loss + scale * z.square().sum(-1).mean()
            if cfg.actor_rate_weight > 0:
                change = action_change(pi, batch.obs, cfg)
                actor_loss = actor_loss + pull_loss(change, cfg.actor_rate_weight, qs[0].detach())
            if agent.actor_anchor is not None:
                with torch.no_grad():
                    anchor = agent.actor_anchor(batch.obs).float()
                pull = pull_loss(pi - anchor, cfg.clone_anchor_weight, qs[0].detach())
                actor_loss = actor_loss + pull
            bc_weight = bc_weight_now(cfg, agent.updates)
            if bc_weight > 0:
                q, keep = qs[0].detach(), bc_keep(batch, qs[0].detach(), q_pi.detach(), cfg)
                cloned = ((pi - batch.actions).square().sum(-1) * keep).sum() / keep.sum().clamp(
                    min=1
                )
                actor_loss = actor_loss + bc_weight * q.abs().mean() * cloned
            actor_grads = torch.autograd.grad(actor_loss, list(agent.actor.parameters()))
        critic_loss = sum((batch.weights * critic_row_loss(target, q, cfg)).mean() for q in qs)
    agent.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    agent.critic_opt.step()
    if actor_step:
        for param, grad in zip(agent.actor.parameters(), actor_grads, strict=True):
            param.grad = grad
    _finish_step(agent, actor_step)
    agent.updates += 1
    td_error = (target - qs[0]).detach()
    q_pi = None if q_pi is None else q_pi.detach()
    return UpdateStats(
        priorities=priorities(td_error, grad_a, batch.is_demo, cfg),
        metrics=step_metrics(batch, td_error, qs[0].detach(), q_pi, pi),
        td_error=td_error,
    )


@torch.no_grad()
def handwritten_update(agent: DDPGAgent, batch: Batch) -> UpdateStats:
    """The same step through :mod:`app.learner.backprop` (CPU): only the gradients the step
    uses are multiplied out, ``grad_a Q`` comes from the critic's own backward pass, and the
    state's share of the first critic's second layer is computed once for the stored and the
    actor's actions. Twin critics run the same passes once per critic."""
    cfg = agent.config
    actor_step = _actor_step_due(agent)
    with backprop.precision(cfg.update_precision):
        next_pi = target_action(
            backprop.actor_forward(agent.actor_target, batch.next_obs).action, cfg
        )
        next_q = torch.stack(
            [backprop.critic_forward(t, batch.next_obs, next_pi).q for t in agent.critic_targets]
        ).amin(0)
        target = batch_target(batch, next_q, cfg)

        passes = [backprop.critic_forward(c, batch.obs, batch.actions) for c in agent.critics]
        units = [
            backprop.critic_unit_backward(c, p) for c, p in zip(agent.critics, passes, strict=True)
        ]
        first = passes[0]  # unit[0].action: grad_a Q_1(s, a)
        a = c_pi = None
        if actor_step:
            a = backprop.actor_forward(agent.actor, batch.obs)
            c_pi = backprop.critic_head(agent.critic, first.obs, first.h1, first.trunk, a.action)
            dq_dpi = backprop.critic_unit_backward(agent.critic, c_pi).action

        n = target.shape[0]
        for critic, p, unit in zip(agent.critics, passes, units, strict=True):
            error = critic_row_error(target - p.q, cfg)
            backprop.critic_backward(critic, p, unit, (-2.0 / n) * batch.weights * error)
        agent.critic_opt.step()

        if actor_step:
            grad_pi = dq_dpi * (-1.0 / n)  # d/dpi of -mean Q(s, pi(s))
            bc_weight = bc_weight_now(cfg, agent.updates)
            if bc_weight > 0:
                grad_pi += bc_gradient(a.action, batch, first.q, c_pi.q, cfg, bc_weight)
            if cfg.actor_rate_weight > 0:
                change = action_change(a.action, batch.obs, cfg)
                grad_pi += pull_gradient(change, cfg.actor_rate_weight, first.q)
            if agent.actor_anchor is not None:
                change = a.action - agent.actor_anchor(batch.obs)
                grad_pi += pull_gradient(change, cfg.clone_anchor_weight, first.q)
            grad_z = None
            if cfg.actor_preact_weight > 0:
                grad_z = preact_gradient(a.z, first.q, cfg)
            backprop.actor_backward(agent.actor, a, grad_pi, grad_z)
        _finish_step(agent, actor_step)
    agent.updates += 1
    td_error = target - first.q
    return UpdateStats(
        priorities=priorities(td_error, units[0].action, batch.is_demo, cfg),
        metrics=step_metrics(
            batch,
            td_error,
            first.q,
            None if c_pi is None else c_pi.q,
            None if a is None else a.action,
        ),
        td_error=td_error,
    )
