"""The agent of every preset: actor, one or two critics, their targets and optimisers, on one
torch device; :meth:`DDPGAgent.update` is one gradient step (:mod:`app.learner.updates`).

With ``twin_critics`` there are two critics and one Adam over both (as TD3's authors do); the
first one is ``agent.critic``, which the actor and the priorities follow. On the CPU the step
runs through the hand-written passes unless ``fast_path`` is off; elsewhere through autograd.
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import torch

from app.learner import backprop
from app.learner.config import LearnerConfig
from app.learner.device import resolve_device
from app.learner.networks import Actor, Critic
from app.learner.replay import Batch
from app.learner.updates import UpdateStats, autograd_update, clone_loss, handwritten_update


def _adam(params: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # a build without the fused kernel for this device
        return torch.optim.Adam(params, lr=lr, foreach=True)


class DDPGAgent:
    """:param config: the learner configuration (its TD3 switches decide the critics).
    :param seed: seed of the networks' initial weights."""

    def __init__(self, config: LearnerConfig, seed: int = 0):
        self.config = config
        self.device = resolve_device(config.device)
        # the hand-written passes cover the paper's critic, not a normalised one
        self.fast_path = (
            config.fast_path and self.device.type == "cpu" and not config.critic_layer_norm
        )
        if (
            config.update_precision == "bfloat16"
            and self.device.type == "cpu"
            and not backprop.native_bfloat16()
        ):
            warnings.warn(
                "update_precision='bfloat16' on a CPU without AMX or AVX512-BF16: the products "
                "are emulated and the update is slower than in float32",
                stacklevel=2,
            )
        torch.manual_seed(seed)
        self.actor = Actor(
            config.hidden,
            heading_input=config.heading_input,
            previous_action=config.actor_previous_action,
        ).to(self.device)
        self.critics = [
            Critic(
                config.hidden,
                layer_norm=config.critic_layer_norm,
                heading_input=config.heading_input,
            ).to(self.device)
            for _ in range(2 if config.twin_critics else 1)
        ]
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        # what checkpoints hold and evaluations drive (``actor_average_tau``; the actor if 0)
        self.actor_average = (
            copy.deepcopy(self.actor).requires_grad_(False) if config.actor_average_tau else None
        )
        self.critic_targets = [copy.deepcopy(c).requires_grad_(False) for c in self.critics]
        # the cloned actor, frozen (``clone_anchor_weight``): set by start_targets_at_actor
        self.actor_anchor: Actor | None = None
        self.actor_opt = _adam(list(self.actor.parameters()), config.actor_lr)
        self.critic_opt = _adam([p for c in self.critics for p in c.parameters()], config.critic_lr)
        self.target_pairs = [
            (list(target.parameters()), list(net.parameters()))
            for target, net in zip(
                [self.actor_target, *self.critic_targets], [self.actor, *self.critics], strict=True
            )
        ]
        self.updates = 0
        # ``demo_pretrain_mode='guide'``: a blind actor of its own, cloned, then frozen; made
        # last so that the networks above start as the preset's do
        self.guide: Actor | None = None
        self.guide_opt: torch.optim.Adam | None = None
        if config.demo_pretrain_mode == "guide":
            self.guide = Actor(
                config.hidden, heading_input=config.heading_input, previous_action=False
            ).to(self.device)
            self.guide_opt = _adam(list(self.guide.parameters()), config.actor_lr)

    @property
    def critic(self) -> Critic:
        """The first critic: the one the actor climbs and the priorities read."""
        return self.critics[0]

    @property
    def critic_target(self) -> Critic:
        return self.critic_targets[0]

    @property
    def served_actor(self) -> Actor:
        """The actor a checkpoint holds: the running average with ``actor_average_tau``."""
        return self.actor if self.actor_average is None else self.actor_average

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action for one observation (the actor that explores)."""
        return self._act(self.actor, obs)

    @torch.no_grad()
    def act_served(self, obs: np.ndarray) -> np.ndarray:
        """The same from :attr:`served_actor` (what evaluations drive)."""
        return self._act(self.served_actor, obs)

    @torch.no_grad()
    def act_guide(self, obs: np.ndarray) -> np.ndarray:
        """The same from the guide (``demo_pretrain_mode='guide'``)."""
        return self._act(self.guide, obs)

    def _act(self, actor: Actor, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        return actor(x)[0].cpu().numpy()

    @torch.no_grad()
    def average_actor(self) -> None:
        """Move the running average towards the actor after an actor step (no-op when off);
        called before ``updates`` counts the step, so this is actor step k below."""
        if self.actor_average is None:
            return
        k = self.updates // self.config.policy_delay + 1
        rate = max(self.config.actor_average_tau, 1.0 / k)
        torch._foreach_lerp_(
            list(self.actor_average.parameters()), list(self.actor.parameters()), rate
        )

    def _on_device(self, batch: Batch) -> Batch:
        if self.device.type == "cpu":
            return batch
        return Batch(*(t.to(self.device, non_blocking=True) for t in batch[:-1]), batch.indices)

    def update(self, batch: Batch) -> UpdateStats:
        """One gradient step on ``batch`` (CPU tensors from the replay buffer)."""
        step = handwritten_update if self.fast_path else autograd_update
        return step(self, self._on_device(batch))

    def clone(self, batch: Batch) -> torch.Tensor:
        """One behaviour-cloning step of the actor alone (``demo_pretrain_mode='clone'``), or
        of the guide (``'guide'``); returns its loss. Not counted in ``updates``, which pace
        the actor's delayed steps."""
        net, opt = (
            (self.actor, self.actor_opt) if self.guide is None else (self.guide, self.guide_opt)
        )
        loss = clone_loss(net, self._on_device(batch))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss.detach()

    def freeze_guide(self) -> None:
        """The cloned guide drives from now on and never learns again."""
        self.guide.requires_grad_(False)
        self.guide_opt = None

    @torch.no_grad()
    def start_targets_at_actor(self) -> None:
        """The target actor (and the averaged one) become copies of the actor, as at
        construction: after cloning, the critic's targets follow the cloned actor. With
        ``clone_anchor_weight`` the anchor becomes a frozen copy of it too."""
        for copy_ in (self.actor_target, self.actor_average):
            if copy_ is not None:
                copy_.load_state_dict(self.actor.state_dict())
        if self.config.clone_anchor_weight:
            self.actor_anchor = copy.deepcopy(self.actor).requires_grad_(False)

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critics": [c.state_dict() for c in self.critics],
            "actor_target": self.actor_target.state_dict(),
            "critic_targets": [c.state_dict() for c in self.critic_targets],
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "updates": self.updates,
            **(
                {}
                if self.actor_average is None
                else {"actor_average": self.actor_average.state_dict()}
            ),
            **(
                {}
                if self.actor_anchor is None
                else {"actor_anchor": self.actor_anchor.state_dict()}
            ),
            **({} if self.guide is None else {"guide": self.guide.state_dict()}),
        }

    def load_state_dict(self, state: dict) -> None:
        """Also reads checkpoints from before twin critics (``critic`` / ``critic_target``)."""
        critics = state.get("critics", [state.get("critic")])
        targets = state.get("critic_targets", [state.get("critic_target")])
        if len(critics) != len(self.critics):
            raise ValueError(
                f"the state has {len(critics)} critic(s), this agent {len(self.critics)} "
                f"(twin_critics={self.config.twin_critics})"
            )
        self.actor.load_state_dict(state["actor"])
        self.actor_target.load_state_dict(state["actor_target"])
        for net, sd in zip(
            [*self.critics, *self.critic_targets], [*critics, *targets], strict=True
        ):
            net.load_state_dict(sd)
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.updates = int(state["updates"])
        if self.actor_average is not None:  # a state saved without it starts it at the actor
            self.actor_average.load_state_dict(state.get("actor_average", state["actor"]))
        if self.config.clone_anchor_weight and "actor_anchor" in state:
            self.actor_anchor = copy.deepcopy(self.actor).requires_grad_(False)
            self.actor_anchor.load_state_dict(state["actor_anchor"])
        if self.guide is not None and "guide" in state:
            self.guide.load_state_dict(state["guide"])
            self.freeze_guide()
