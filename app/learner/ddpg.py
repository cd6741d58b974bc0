"""DDPG / DDPGfD: one gradient step on a sampled batch, and the new priorities it implies.

Priority (REFERENCE.md section 1): ``p_i = delta_i^2 + lambda |grad_a Q(s_i, a_i)|^2 + eps``
plus ``eps_D`` for demonstrations only. Bootstrapping stops at ``terminated`` and goes on
through ``truncated`` (a time limit is not a terminal state).

The gradients come from the hand-written passes in :mod:`app.learner.backprop` (why: there),
not from autograd:
- ``grad_a Q`` at the stored actions comes out of the critic's backward pass for the critic's
  own step (a unit gradient at Q first, the loss's per-sample scale after).
- The actor's step needs only dQ/da at a = pi(s). Both steps use the critic as it was before
  this update (as the gradients of one update are commonly taken), so the state's share of
  the critic's second layer, one of its two large matrix products, is computed once for the
  stored and the actor's actions. The reported actor loss is -mean Q(s, pi(s)) from that pass.
- Fused Adam, and one ``_foreach_lerp_`` per network for the soft update.
- ``update_precision='bfloat16'`` runs the large products of those passes in bfloat16
  (:func:`app.learner.backprop.precision`); the default is float32.

Optional behaviour cloning (``bc_weight`` > 0, not in the paper): the actor's loss gains
``bc_weight * mean|Q(s, a)| * mean over kept demonstration rows of |pi(s) - a|^2``; a row is
kept when it is a demonstration and, with ``bc_q_filter``, when ``Q(s, a) > Q(s, pi(s))``. Both
Q values are already computed above, so the term costs no matrix product.
"""

from __future__ import annotations

import copy
import warnings
from typing import NamedTuple

import numpy as np
import torch

from app.learner import backprop
from app.learner.config import LearnerConfig
from app.learner.networks import Actor, Critic
from app.learner.replay import Batch


class UpdateStats(NamedTuple):
    """Tensors, not floats: reading them costs nothing until metrics are written."""

    critic_loss: torch.Tensor
    actor_loss: torch.Tensor
    q_mean: torch.Tensor
    demo_fraction: torch.Tensor
    priorities: np.ndarray


def td_target(
    rewards: torch.Tensor, next_q: torch.Tensor, terminated: torch.Tensor, gamma: float
) -> torch.Tensor:
    """``r + gamma * (1 - terminated) * Q'(s', pi'(s'))``; truncation still bootstraps."""
    return rewards + gamma * (1.0 - terminated) * next_q


def soft_update(target: list[torch.Tensor], source: list[torch.Tensor], tau: float) -> None:
    """``target <- (1 - tau) * target + tau * source``, one fused call per network."""
    with torch.no_grad():
        torch._foreach_lerp_(target, source, tau)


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
    return p.detach().double().numpy()


def bc_gradient(
    pi: torch.Tensor, batch: Batch, q: torch.Tensor, q_pi: torch.Tensor, config: LearnerConfig
) -> torch.Tensor:
    """d/dpi of the behaviour-cloning term (see the module docstring); zero rows elsewhere."""
    keep = batch.is_demo & (q > q_pi) if config.bc_q_filter else batch.is_demo
    kept = int(keep.sum())
    if kept == 0:
        return torch.zeros_like(pi)
    scale = config.bc_weight * q.abs().mean() * (2.0 / kept)
    return (pi - batch.actions) * (keep.unsqueeze(-1) * scale)


def _adam(params: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # a build without the fused CPU kernel
        return torch.optim.Adam(params, lr=lr, foreach=True)


class DDPGAgent:
    """Actor, critic, their targets and optimisers; :meth:`update` is one gradient step."""

    def __init__(self, config: LearnerConfig, seed: int = 0):
        self.config = config
        if config.update_precision == "bfloat16" and not backprop.native_bfloat16():
            warnings.warn(
                "update_precision='bfloat16' on a CPU without AMX or AVX512-BF16: the products "
                "are emulated and the update is slower than in float32",
                stacklevel=2,
            )
        torch.manual_seed(seed)
        self.actor = Actor(config.hidden)
        self.critic = Critic(config.hidden)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = _adam(list(self.actor.parameters()), config.actor_lr)
        self.critic_opt = _adam(list(self.critic.parameters()), config.critic_lr)
        self._pairs = [
            (list(self.actor_target.parameters()), list(self.actor.parameters())),
            (list(self.critic_target.parameters()), list(self.critic.parameters())),
        ]
        self.updates = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action for one observation."""
        x = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
        return self.actor(x)[0].numpy()

    @torch.no_grad()
    def update(self, batch: Batch) -> UpdateStats:
        """One gradient step of critic and actor, the soft target update, the new priorities."""
        with backprop.precision(self.config.update_precision):
            return self._update(batch)

    def _update(self, batch: Batch) -> UpdateStats:
        cfg = self.config
        next_pi = backprop.actor_forward(self.actor_target, batch.next_obs).action
        next_q = backprop.critic_forward(self.critic_target, batch.next_obs, next_pi).q
        target = td_target(batch.rewards * cfg.reward_scale, next_q, batch.terminated, cfg.gamma)

        # both gradients from the critic before its step, which changes its weights in place
        c = backprop.critic_forward(self.critic, batch.obs, batch.actions)
        unit = backprop.critic_unit_backward(self.critic, c)  # unit.action: grad_a Q(s, a)
        a = backprop.actor_forward(self.actor, batch.obs)
        c_pi = backprop.critic_head(self.critic, c.obs, c.h1, c.trunk, a.action)
        dq_dpi = backprop.critic_unit_backward(self.critic, c_pi).action

        td_error = target - c.q
        n = td_error.shape[0]
        backprop.critic_backward(self.critic, c, unit, (-2.0 / n) * batch.weights * td_error)
        self.critic_opt.step()

        grad_pi = dq_dpi * (-1.0 / n)  # d/dpi of -mean Q(s, pi(s))
        if cfg.bc_weight > 0:
            grad_pi += bc_gradient(a.action, batch, c.q, c_pi.q, cfg)
        backprop.actor_backward(self.actor, a, grad_pi)
        self.actor_opt.step()

        for target_params, params in self._pairs:
            soft_update(target_params, params, cfg.tau)
        self.updates += 1
        return UpdateStats(
            critic_loss=(batch.weights * td_error.square()).mean(),
            actor_loss=-c_pi.q.mean(),
            q_mean=c.q.mean(),
            demo_fraction=batch.is_demo.float().mean(),
            priorities=priorities(td_error, unit.action, batch.is_demo, cfg),
        )

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.updates = int(state["updates"])
