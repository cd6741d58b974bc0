"""A trained actor for deployment: ``load_policy(path).act(obs)`` and its model card.

``actor.pt`` holds only what driving needs (the actor's weights and the card); the server's
"watch the AI", evaluation and export all load it through this module.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from app.game import SIM_VERSION
from app.game.config import RobotConfig
from app.game.layout import OBS_DIM, describe
from app.learner.networks import Actor

ACTOR_FILE = "actor.pt"
ACTOR_FORMAT = "navcoach-actor-1"


class PolicyError(ValueError):
    """A file that is not a navcoach actor (or one for another observation layout)."""


def model_card(
    *,
    hidden: int,
    heading_input: str = "angle",
    previous_action: bool = True,
    world: str,
    steps: int,
    run_id: int | None,
    preset: str | None,
    eval_results: dict | None = None,
    robot: RobotConfig | None = None,
    actor_average_tau: float = 0.0,
) -> dict:
    """Everything a user of the exported actor must know to feed it and read its output, and
    which weights it holds (``actor_average_tau``: a running average of the actor's)."""
    robot = robot or RobotConfig()
    return {
        "format": ACTOR_FORMAT,
        "layout": describe(),
        "action_scaling": {
            "v_max_m_s": robot.v_max,
            "w_max_rad_s": robot.w_max,
            "v": "action[0] * v_max",
            "w": "action[1] * w_max",
        },
        "hidden": hidden,
        "heading_input": heading_input,
        "previous_action": previous_action,
        "world": world,
        "steps": steps,
        "run_id": run_id,
        "preset": preset,
        "sim_version": SIM_VERSION,
        "eval_results": eval_results,
        "weights": (
            f"a running average of the actor's weights (actor_average_tau {actor_average_tau}), "
            "which the evaluations drove; self-play explored with the actor itself"
            if actor_average_tau
            else "the actor's weights at this step"
        ),
    }


def save_actor(path: Path, actor: Actor, card: dict) -> None:
    torch.save({"format": ACTOR_FORMAT, "state_dict": actor.state_dict(), "card": card}, path)


class Policy:
    """Deterministic actor on the CPU: numpy float32[28] in, numpy float32[2] out."""

    def __init__(self, actor: Actor, card: dict[str, Any]):
        self.actor = actor.eval()
        self.card = card

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if x.shape != (OBS_DIM,) or not np.all(np.isfinite(x)):
            raise PolicyError(f"observation must be {OBS_DIM} finite floats, got shape {x.shape}")
        with torch.no_grad():
            return self.actor(torch.from_numpy(x).unsqueeze(0))[0].numpy()


def load_policy(path: str | Path) -> Policy:
    """Load ``actor.pt`` (or the checkpoint directory holding it)."""
    path = Path(path)
    if path.is_dir():
        path = path / ACTOR_FILE
    if not path.is_file():
        raise PolicyError(f"no actor file at {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for a file that is not its own
        raise PolicyError(f"{path} is not a navcoach actor file: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != ACTOR_FORMAT:
        raise PolicyError(f"{path} is not a navcoach actor file (format {ACTOR_FORMAT!r})")
    card = data["card"]
    if card["layout"]["version"] != describe()["version"]:
        raise PolicyError(
            f"{path} was trained for observation layout {card['layout']['version']!r}, "
            f"this code has {describe()['version']!r}"
        )
    hidden, heading = int(card["hidden"]), card.get("heading_input", "angle")  # older: angle
    previous_action = bool(card.get("previous_action", True))  # older cards: it saw it
    try:
        actor = Actor(hidden, heading_input=heading, previous_action=previous_action)
    except ValueError:  # ObservationInput knows the choices
        raise PolicyError(f"{path} has an unknown heading input {heading!r}") from None
    actor.load_state_dict(data["state_dict"])
    return Policy(actor, card)


def add_checkpoint_argument(parser) -> None:
    """``--checkpoint``, as every command that loads an actor takes it (see ``load_policy``)."""
    parser.add_argument(
        "--checkpoint",
        required=True,
        type=Path,
        help="actor.pt or the checkpoint directory holding it",
    )
