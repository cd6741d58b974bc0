"""The update's hand-written passes against autograd on the same modules, at the real width
(500, where the large products take the oneDNN path, and again with it switched off) and at a
small one (MKL only)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from app.learner import backprop
from app.learner.networks import Actor, Critic


def close(got: torch.Tensor, expected: torch.Tensor) -> None:
    scale = float(expected.detach().abs().max()) or 1.0
    np.testing.assert_allclose(got.numpy(), expected.detach().numpy(), rtol=1e-4, atol=1e-5 * scale)


@pytest.fixture(params=[(500, True), (500, False), (24, True)], ids=["500", "500-mkl", "24"])
def hidden(request):
    previous = backprop.use_onednn(request.param[1])
    yield request.param[0]
    backprop.use_onednn(previous)


def inputs(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 28, generator=g), torch.rand(n, 2, generator=g) * 2 - 1


def test_critic_passes_equal_autograd(hidden):
    torch.manual_seed(0)
    critic = Critic(hidden)
    obs, action = inputs(64, seed=1)
    g = torch.randn(64)
    a = action.clone().requires_grad_(True)
    q = critic(obs, a)
    (grad_a,) = torch.autograd.grad(q.sum(), a, retain_graph=True)
    expected = torch.autograd.grad((q * g).sum(), list(critic.parameters()))
    with torch.no_grad():
        p = backprop.critic_forward(critic, obs, action)
        unit = backprop.critic_unit_backward(critic, p)
        backprop.critic_backward(critic, p, unit, g)
    close(p.q, q)
    close(unit.action, grad_a)
    for param, want in zip(critic.parameters(), expected, strict=True):
        close(param.grad, want)


def test_critic_head_reuses_the_state_share_for_another_action():
    critic = Critic(24)
    obs, action = inputs(16, seed=2)
    other = torch.rand(16, 2)
    with torch.no_grad():
        p = backprop.critic_forward(critic, obs, action)
        head = backprop.critic_head(critic, p.obs, p.h1, p.trunk, other)
    close(head.q, critic(obs, other))


def test_actor_passes_equal_autograd(hidden):
    torch.manual_seed(0)
    actor = Actor(hidden)
    obs, _ = inputs(64, seed=3)
    grad_action = torch.randn(64, 2)
    pi = actor(obs)
    expected = torch.autograd.grad((pi * grad_action).sum(), list(actor.parameters()))
    with torch.no_grad():
        p = backprop.actor_forward(actor, obs)
        backprop.actor_backward(actor, p, grad_action)
    close(p.action, pi)
    for param, want in zip(actor.parameters(), expected, strict=True):
        close(param.grad, want)


def test_the_large_products_take_the_fused_path_where_this_build_has_it():
    """If this fails after a torch upgrade, the update silently lost its fastest kernel."""
    assert torch.backends.mkldnn.is_available()
    assert backprop._FUSED is not None and backprop._onednn
