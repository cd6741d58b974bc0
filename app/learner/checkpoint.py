"""Checkpoints: ``actor.pt`` for deployment and ``state.pt`` with everything a resume needs.

Layout: ``<checkpoint_dir>/run-<id>/step-<step:08d>/{actor.pt,state.pt}``. A checkpoint is
written into ``step-<step>.partial`` and renamed into place, so a learner killed while it
writes leaves the previous checkpoint as the newest complete one.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import torch

from app.learner.networks import Actor
from app.learner.policy import ACTOR_FILE, save_actor

STATE_FILE = "state.pt"
PARTIAL = ".partial"


def run_dir(checkpoint_root: Path, run_id: int) -> Path:
    return Path(checkpoint_root) / f"run-{run_id}"


def step_dir(checkpoint_root: Path, run_id: int, step: int) -> Path:
    return run_dir(checkpoint_root, run_id) / f"step-{step:08d}"


def save_checkpoint(
    checkpoint_root: Path, run_id: int, step: int, actor: Actor, card: dict, state: dict
) -> Path:
    """Write both files atomically; returns the path of ``actor.pt``."""
    final = step_dir(checkpoint_root, run_id, step)
    partial = final.with_name(final.name + PARTIAL)
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    save_actor(partial / ACTOR_FILE, actor, card)
    torch.save(state, partial / STATE_FILE)
    for name in (ACTOR_FILE, STATE_FILE):
        with open(partial / name, "rb") as fh:
            os.fsync(fh.fileno())
    if final.exists():  # the same step saved again (e.g. after a resume at that step)
        shutil.rmtree(final)
    os.replace(partial, final)
    return final / ACTOR_FILE


def latest_checkpoint(checkpoint_root: Path, run_id: int) -> Path | None:
    """The newest complete step directory of a run, or None."""
    root = run_dir(checkpoint_root, run_id)
    if not root.is_dir():
        return None
    done = sorted(
        p
        for p in root.glob("step-*")
        if not p.name.endswith(PARTIAL) and (p / STATE_FILE).is_file()
    )
    return done[-1] if done else None


def load_state(step_path: Path) -> dict:
    """The resume state of a checkpoint (numpy RNG states need the full unpickler)."""
    return torch.load(Path(step_path) / STATE_FILE, map_location="cpu", weights_only=False)
