"""The update's hand-written passes against autograd on the same modules, at the real width
(500, where the large products can take bfloat16) and at a small one; and in bfloat16, close
to autograd but not equal to it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from app.learner import backprop
from app.learner.networks import Actor, Critic


def close(got: torch.Tensor, expected: torch.Tensor) -> None:
    scale = float(expected.detach().abs().max()) or 1.0
    np.testing.assert_allclose(got.numpy(), expected.detach().numpy(), rtol=1e-4, atol=1e-5 * scale)


@pytest.fixture(params=[500, 24])
def hidden(request):
    return request.param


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


def relative_error(got: torch.Tensor, expected: torch.Tensor) -> float:
    return float((got - expected).norm() / expected.norm())


def test_bfloat16_products_stay_within_a_percent_of_float32():
    """bfloat16 rounds each factor to 8 bits of mantissa (relative 2^-9) and sums in float32:
    values move by about 0.3%. Gradients move more by the norm, up to about 7% here, because
    a unit whose ReLU input lies within rounding of 0 (about 0.1% of them) flips between
    passing its whole gradient and none; that turns a gradient by a few degrees at most. The
    lower bound fails if the products silently stay float32."""
    torch.manual_seed(0)
    critic, actor = Critic(500), Actor(500)
    obs, action = inputs(256, seed=4)
    g, grad_action = torch.randn(256), torch.randn(256, 2)
    a = action.clone().requires_grad_(True)
    q = critic(obs, a)
    (grad_a,) = torch.autograd.grad(q.sum(), a, retain_graph=True)
    expected = torch.autograd.grad((q * g).sum(), list(critic.parameters()))
    pi = actor(obs)
    expected_actor = torch.autograd.grad((pi * grad_action).sum(), list(actor.parameters()))
    with torch.no_grad(), backprop.precision("bfloat16"):
        p = backprop.critic_forward(critic, obs, action)
        unit = backprop.critic_unit_backward(critic, p)
        backprop.critic_backward(critic, p, unit, g)
        ap = backprop.actor_forward(actor, obs)
        backprop.actor_backward(actor, ap, grad_action)
    for got, want in [(p.q, q), (ap.action, pi)]:
        assert relative_error(got, want.detach()) < 1e-2
    grads = [(unit.action, grad_a)]
    grads += [(w.grad, want) for w, want in zip(critic.parameters(), expected, strict=True)]
    grads += [(w.grad, want) for w, want in zip(actor.parameters(), expected_actor, strict=True)]
    for got, want in grads:
        assert relative_error(got, want) < 0.15
        assert torch.nn.functional.cosine_similarity(got.flatten(), want.flatten(), 0) > 0.99
    assert relative_error(critic.third.weight.grad, expected[3]) > 1e-5
    assert all(w.grad.dtype == torch.float32 for w in critic.parameters())


def test_precision_is_scoped_and_checked():
    with backprop.precision("bfloat16"):
        with backprop.precision("float32"):
            assert not backprop._bfloat16
        assert backprop._bfloat16
    assert not backprop._bfloat16
    with pytest.raises(ValueError, match="precision must be one of"), backprop.precision("half"):
        pass
