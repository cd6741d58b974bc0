"""Hand-written forward and backward passes of the actor and critic: the CPU fast path of the
update (:func:`app.learner.updates.handwritten_update`).

The modules in :mod:`app.learner.networks` hold the weights and serve inference, export and
the autograd update; these passes are faster on the CPU because (``navcoach bench learner``
measures the whole update against a plain autograd one):
- only the gradients the update uses are multiplied out: the actor's step needs dQ/da from
  the critic, not the critic's weight gradients, and the critic's own step needs no
  gradient for the observation;
- the critic's backward pass first runs with a unit gradient at Q, which gives dQ/da per
  sample (the priority's ``|grad_a Q|^2``) for free, and the loss's per-sample scale is applied
  afterwards;
- with ``precision("bfloat16")`` (``LearnerConfig.update_precision``) the large products
  round their factors to bfloat16 and return float32, several times faster on a CPU with
  AMX (``navcoach bench learner`` times the whole update so).

All products go to torch's default CPU kernels (MKL). An earlier version sent the large dense
layers to oneDNN with the bias and ReLU fused; docs/benchmarks.md measured that no faster
(47.1 against 48.1 updates/s at batch 256, 26.3 against 25.9 at 512), so it went.

Every pass equals autograd on the modules in float32, and stays within bfloat16's rounding of
it (``tests/learner/test_backprop.py``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import NamedTuple

import torch
from torch import nn

from app.learner.config import PRECISIONS
from app.learner.networks import Actor, Critic

LARGE = 256
"""A product is large (bfloat16 when asked) when its inner and output widths are at least
this; the narrow ones (the observation, the action, the outputs) stay float32."""

_bfloat16 = False


def native_bfloat16() -> bool:
    """Whether this CPU multiplies bfloat16 in hardware (AMX or AVX512-BF16); elsewhere
    oneDNN and MKL emulate it, slower than float32."""
    return any(
        getattr(torch.cpu, probe, lambda: False)()
        for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    )


@contextmanager
def precision(name: str) -> Iterator[None]:
    """Inside, the large products take ``name`` inputs: ``bfloat16`` rounds both factors to
    bfloat16 and returns the float32 of the result (CPUs with AMX or AVX512-BF16 run such a
    product several times faster than float32; others emulate it, slower). Everything
    else, the narrow products, Adam, the targets and the priorities, stays float32."""
    if name not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {name!r}")
    global _bfloat16
    previous, _bfloat16 = _bfloat16, name == "bfloat16"
    try:
        yield
    finally:
        _bfloat16 = previous


def _product(
    a: torch.Tensor, b: torch.Tensor, bias: torch.Tensor | None = None, relu: bool = False
) -> torch.Tensor:
    """``relu?(a @ b + bias)``, in the precision set for its size."""
    low = _bfloat16 and a.shape[1] >= LARGE and b.shape[1] >= LARGE
    if low:
        a, b = a.bfloat16(), b.bfloat16()
        bias = None if bias is None else bias.bfloat16()
    y = a @ b
    if bias is not None:  # after the product: addmm would first copy the bias into every row
        y += bias
    y = y.relu_() if relu else y
    return y.float() if low else y


def dense(x: torch.Tensor, layer: nn.Linear, relu: bool) -> torch.Tensor:
    """``relu?(x @ W^T + b)``."""
    return _product(x, layer.weight.t(), layer.bias, relu)


def matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` (a gradient flowing down through a layer of weight ``b``)."""
    return _product(a, b)


def weight_grad(d: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``d^T @ x``: a layer's weight gradient from its output gradient and its input."""
    return _product(d.t(), x)


def relu_backward(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """``grad`` where the ReLU's output is positive, else 0 (autograd's own kernel)."""
    return torch.ops.aten.threshold_backward(grad, out, 0.0)


def _set_grads(layer: nn.Linear, d: torch.Tensor, x: torch.Tensor) -> None:
    layer.weight.grad = weight_grad(d, x)
    if layer.bias is not None:
        layer.bias.grad = d.sum(0)


class CriticPass(NamedTuple):
    """What the critic's backward pass needs from its forward pass."""

    obs: torch.Tensor
    """The observation as the critic takes it (after ``critic.input``)."""
    action: torch.Tensor
    h1: torch.Tensor
    trunk: torch.Tensor
    """The state's share of the second layer (before its ReLU): the same for every action."""
    h2: torch.Tensor
    h3: torch.Tensor
    q: torch.Tensor


def critic_forward(critic: Critic, obs: torch.Tensor, action: torch.Tensor) -> CriticPass:
    obs = critic.input(obs)
    h1 = dense(obs, critic.state_in, relu=True)
    trunk = dense(h1, critic.merge_state, relu=False)
    return critic_head(critic, obs, h1, trunk, action)


def critic_head(
    critic: Critic, obs: torch.Tensor, h1: torch.Tensor, trunk: torch.Tensor, action: torch.Tensor
) -> CriticPass:
    """The layers from the action's join up, for a ``trunk`` computed once per batch (``obs``
    as the critic takes it, from a :class:`CriticPass`)."""
    h2 = (action @ critic.merge_action.weight.t()).add_(trunk).relu_()
    h3 = dense(h2, critic.third, relu=True)
    q = torch.addmv(critic.q_out.bias, h3, critic.q_out.weight[0])
    return CriticPass(obs, action, h1, trunk, h2, h3, q)


class UnitGradient(NamedTuple):
    """dQ_i with respect to the second and third layers' outputs (before their ReLU), and to
    the action, for a gradient of 1 at each Q_i."""

    d2: torch.Tensor
    d3: torch.Tensor
    action: torch.Tensor


def critic_unit_backward(critic: Critic, p: CriticPass) -> UnitGradient:
    d3 = relu_backward(critic.q_out.weight.expand_as(p.h3), p.h3)
    d2 = relu_backward(matmul(d3, critic.third.weight), p.h2)
    return UnitGradient(d2, d3, d2 @ critic.merge_action.weight)


def critic_backward(critic: Critic, p: CriticPass, unit: UnitGradient, g: torch.Tensor) -> None:
    """Set the critic's ``.grad`` for a loss whose gradient at ``Q_i`` is ``g_i``."""
    scale = g.unsqueeze(-1)
    d3, d2 = unit.d3 * scale, unit.d2 * scale
    critic.q_out.weight.grad = (g @ p.h3).unsqueeze(0)
    critic.q_out.bias.grad = g.sum().reshape(1)
    _set_grads(critic.third, d3, p.h2)
    _set_grads(critic.merge_state, d2, p.h1)
    critic.merge_action.weight.grad = weight_grad(d2, p.action)
    d1 = relu_backward(matmul(d2, critic.merge_state.weight), p.h1)
    _set_grads(critic.state_in, d1, p.obs)


def _linears(actor: Actor) -> list[nn.Linear]:
    return [m for m in actor.body if isinstance(m, nn.Linear)]


class ActorPass(NamedTuple):
    inputs: list[torch.Tensor]
    """Each dense layer's input: the observation (after ``actor.input``), then the hidden
    layers' ReLU outputs."""
    z: torch.Tensor
    """The output layer's result before the heads (the pre-activation)."""
    action: torch.Tensor


def actor_forward(actor: Actor, obs: torch.Tensor) -> ActorPass:
    *hidden, out = _linears(actor)
    inputs = [actor.input(obs)]
    for layer in hidden:
        inputs.append(dense(inputs[-1], layer, relu=True))
    z = dense(inputs[-1], out, relu=False)
    return ActorPass(inputs, z, Actor.squash(z))


def actor_backward(
    actor: Actor, p: ActorPass, grad_action: torch.Tensor, grad_z: torch.Tensor | None = None
) -> None:
    """Set the actor's ``.grad`` for a loss whose gradient at its action is ``grad_action``
    (plus ``grad_z`` at the pre-activation, for a term on it)."""
    v, w = p.action[:, :1], p.action[:, 1:]
    d = torch.cat([grad_action[:, :1] * v * (1 - v), grad_action[:, 1:] * (1 - w * w)], dim=-1)
    if grad_z is not None:
        d += grad_z
    layers = _linears(actor)
    for i in range(len(layers) - 1, -1, -1):
        _set_grads(layers[i], d, p.inputs[i])
        if i > 0:
            d = relu_backward(matmul(d, layers[i].weight), p.inputs[i])
