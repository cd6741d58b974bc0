"""The paper's actor and critic (REFERENCE.md section 1).

The actor ends in a sigmoid for the linear-velocity fraction and a tanh for the angular one,
which is exactly the environment's action ([0, 1] x [-1, 1]); the bounds are registered
buffers so that they travel with the weights into checkpoints and exports.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from app.game.layout import ACT_DIM, ACTION_HIGH, ACTION_LOW, GOAL_HEADING, OBS_DIM, PREV_V, PREV_W
from app.learner.config import HEADING_INPUTS


class ObservationInput(nn.Module):
    """The stored observation as the networks take it (``LearnerConfig.heading_input``):
    as it is, or with the goal's heading angle replaced by its sine and cosine; without
    ``previous_action`` (``LearnerConfig.actor_previous_action``), with the previous step's
    action zeroed. It is part of each network, so checkpoints, exports and "watch the AI"
    feed it the stored layout."""

    def __init__(self, heading: str = "angle", previous_action: bool = True):
        super().__init__()
        if heading not in HEADING_INPUTS:
            raise ValueError(f"heading input must be one of {HEADING_INPUTS}, got {heading!r}")
        self.heading = heading
        self.previous_action = previous_action
        self.dim = OBS_DIM + (heading == "sincos")
        self.at = GOAL_HEADING  # an attribute, which TorchScript (the export) can read
        keep = torch.ones(OBS_DIM)
        keep[PREV_V : PREV_W + 1] = 0.0
        self.register_buffer("keep", keep, persistent=False)  # not in state dicts: derived

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.previous_action:
            obs = obs * self.keep
        if self.heading == "angle":
            return obs
        i = self.at
        angle = obs[..., i : i + 1] * math.pi
        before, after = obs[..., :i], obs[..., i + 1 :]
        return torch.cat([before, torch.sin(angle), torch.cos(angle), after], dim=-1)


class Actor(nn.Module):
    """obs -> input -> 3 x Dense(hidden, ReLU) -> [sigmoid(v), tanh(w)]."""

    def __init__(
        self,
        hidden: int = 500,
        act_dim: int = ACT_DIM,
        heading_input: str = "angle",
        previous_action: bool = True,
    ):
        super().__init__()
        if act_dim != 2:
            raise ValueError(
                f"the actor's heads are [sigmoid v, tanh w]; act_dim must be 2, got {act_dim}"
            )
        self.input = ObservationInput(heading_input, previous_action)
        self.body = nn.Sequential(
            nn.Linear(self.input.dim, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, act_dim),
        )
        self.register_buffer("action_low", torch.tensor(ACTION_LOW, dtype=torch.float32))
        self.register_buffer("action_high", torch.tensor(ACTION_HIGH, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.squash(self.preact(obs))

    def preact(self, obs: torch.Tensor) -> torch.Tensor:
        """The body's output before the heads (what ``actor_preact_weight`` pulls on)."""
        return self.body(self.input(obs))

    @staticmethod
    def squash(z: torch.Tensor) -> torch.Tensor:
        """The heads on the body's output ``z`` (the pre-activation): [sigmoid v, tanh w]."""
        return torch.cat([torch.sigmoid(z[..., :1]), torch.tanh(z[..., 1:])], dim=-1)


class Critic(nn.Module):
    """Q(s, a): the state through three dense layers, the action joining the second one.

    The second layer takes ``[h, a]``; it is held as two matrices, ``merge_state`` (for h) and
    ``merge_action`` (for a), whose sum is exactly ``Linear(hidden + act_dim)`` of the
    concatenation. Split, the state's share can be computed once per update for two actions
    (:mod:`app.learner.backprop`, which holds the update's own forward and backward passes;
    these modules serve acting, evaluation, export and the tests' autograd references).

    With ``layer_norm``, each hidden layer is normalised before its ReLU
    (``LearnerConfig.critic_layer_norm``); the hand-written passes do not cover it.
    """

    def __init__(
        self,
        hidden: int = 500,
        act_dim: int = ACT_DIM,
        layer_norm: bool = False,
        heading_input: str = "angle",
    ):
        super().__init__()
        self.input = ObservationInput(heading_input)
        self.state_in = nn.Linear(self.input.dim, hidden)
        self.merge_state = nn.Linear(hidden, hidden)
        self.merge_action = nn.Linear(act_dim, hidden, bias=False)
        self.third = nn.Linear(hidden, hidden)
        self.q_out = nn.Linear(hidden, 1)
        norm = nn.LayerNorm if layer_norm else nn.Identity
        self.norms = nn.ModuleList([norm(hidden) for _ in range(3)])

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        n1, n2, n3 = self.norms
        h1 = torch.relu_(n1(self.state_in(self.input(obs))))
        h2 = torch.relu_(
            n2(torch.addmm(self.merge_state(h1), action, self.merge_action.weight.t()))
        )
        return self.q_out(torch.relu_(n3(self.third(h2)))).squeeze(-1)
