"""Which torch device a learner runs on, decided once at start (``LearnerConfig.device``)."""

from __future__ import annotations

import torch

from app.learner.config import LearnerConfigError


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA where torch sees a CUDA device, else the CPU. ``cuda`` on a machine
    without one is refused here, at start, rather than failing at the first update."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise LearnerConfigError(
            "learner config field 'device' is 'cuda', but torch sees no CUDA device on this "
            "machine (torch.cuda.is_available() is False); use device=cpu or device=auto"
        )
    if name not in ("cpu", "cuda"):
        raise LearnerConfigError(
            f"learner config field 'device' must be auto, cpu or cuda, got {name!r}"
        )
    return torch.device(name)
