"""Boundary checks for everything the pool writes: refuse with a message naming the field."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass

import numpy as np

from app.game.layout import ACT_DIM, OBS_DIM
from app.game.reward import COMPONENTS
from app.storage.models import NAME_MAX
from app.storage.records import PoolError


def choice(field: str, value: object, allowed: tuple[str, ...] | frozenset[str]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise PoolError(f"{field} must be one of {sorted(allowed)}, got {value!r}")
    return value


def player_name(raw: object) -> str:
    """Trimmed display name: 1 to NAME_MAX printable characters."""
    if not isinstance(raw, str):
        raise PoolError(f"name must be a string, got {type(raw).__name__}")
    name = raw.strip()
    if not name:
        raise PoolError("name must not be empty")
    if len(name) > NAME_MAX:
        raise PoolError(f"name must be at most {NAME_MAX} characters, got {len(name)}")
    if not name.isprintable():
        raise PoolError(f"name must contain only printable characters, got {name!r}")
    return name


def _printable_class() -> str:
    """Python's printable characters other than the space, as a regex character class body
    (literal characters in ranges; only the class's own syntax is escaped)."""
    ranges, start = [], None
    for code in range(sys.maxunicode + 2):
        inside = code <= sys.maxunicode and chr(code).isprintable() and code != 0x20
        if inside and start is None:
            start = code
        elif not inside and start is not None:
            ranges.append((start, code - 1))
            start = None

    def char(code: int) -> str:
        return "\\" + chr(code) if chr(code) in "\\]^-[" else chr(code)

    return "".join(char(a) + ("" if a == b else "-" + char(b)) for a, b in ranges)


_PRINTABLE = _printable_class()
NAME_PATTERN = rf"^\s*[{_PRINTABLE}][{_PRINTABLE} ]*\s*$"
"""What ``player_name`` accepts, as the API's schema states it: printable characters once
surrounding whitespace is trimmed, at least one of them not a space."""


INT64_MAX = 2**63 - 1
"""The largest id, step or seed a BIGINT column holds."""


def optional_int(field: str, value: object, *, minimum: int = 0) -> int | None:
    if value is None:
        return None
    return integer(field, value, minimum=minimum)


def integer(field: str, value: object, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise PoolError(f"{field} must be an integer, got {value!r}")
    if not minimum <= value <= INT64_MAX:
        raise PoolError(f"{field} must be between {minimum} and {INT64_MAX}, got {value}")
    return int(value)


def text(field: str, value: object, *, max_len: int) -> str:
    if not isinstance(value, str) or not value.strip():
        raise PoolError(f"{field} must be a non-empty string, got {value!r}")
    if len(value) > max_len:
        raise PoolError(f"{field} must be at most {max_len} characters, got {len(value)}")
    return value


def json_object(field: str, value: object, *, optional: bool = True) -> dict | None:
    """A dict that survives strict JSON (no NaN), as the JSON columns and the API need."""
    if value is None and optional:
        return None
    if not isinstance(value, dict):
        raise PoolError(f"{field} must be a dict, got {type(value).__name__}")
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise PoolError(f"{field} must be plain JSON data: {exc}") from None
    return value


def finite(field: str, value: object) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise PoolError(f"{field} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise PoolError(f"{field} must be finite, got {number}")
    return number


@dataclass(frozen=True)
class Steps:
    """A validated batch of N steps, as the arrays that are stored."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    poses: np.ndarray | None = None
    """float64 (N, 3) x, y, yaw after each step, or None when not recorded."""
    reward_terms: np.ndarray | None = None
    """float32 (N, len(COMPONENTS)), or None when not recorded."""

    def __len__(self) -> int:
        return len(self.rewards)


def steps(
    obs, actions, rewards, next_obs, terminated, truncated, poses=None, reward_terms=None
) -> Steps:
    """Shapes (N,OBS_DIM) (N,ACT_DIM) (N,) (N,OBS_DIM) (N,) (N,), all finite, flags 0/1;
    optional poses (N, 3) and reward terms (N, len(COMPONENTS)), finite too."""
    rewards_arr = _floats("rewards", rewards, ())
    n = len(rewards_arr)
    batch = Steps(
        obs=_floats("obs", obs, (OBS_DIM,), n),
        actions=_floats("actions", actions, (ACT_DIM,), n),
        rewards=rewards_arr,
        next_obs=_floats("next_obs", next_obs, (OBS_DIM,), n),
        terminated=_flags("terminated", terminated, n),
        truncated=_flags("truncated", truncated, n),
        poses=None if poses is None else _floats("poses", poses, (3,), n, np.float64),
        reward_terms=(
            None
            if reward_terms is None
            else _floats("reward_terms", reward_terms, (len(COMPONENTS),), n)
        ),
    )
    ends = np.flatnonzero(batch.terminated | batch.truncated)
    if len(ends) and ends[0] != n - 1:
        raise PoolError(
            f"step {int(ends[0])} of the batch is terminated/truncated but is not its last step"
        )
    return batch


def _floats(
    field: str, value, row_shape: tuple[int, ...], n: int | None = None, dtype=np.float32
) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise PoolError(f"{field} must be numeric") from None
    if n is None and arr.ndim != 1:
        raise PoolError(f"{field} must have shape (N,), got {arr.shape}")
    want = (arr.shape[0] if n is None else n, *row_shape)
    if arr.shape != want:
        raise PoolError(f"{field} must have shape {want}, got {arr.shape}")
    # What is stored is ``dtype``: a value finite in float64 but beyond float32 is refused too.
    with np.errstate(over="ignore"):
        out = arr.astype(dtype)
    if not np.isfinite(out).all():
        bad = np.argwhere(~np.isfinite(out))[0]
        raise PoolError(
            f"{field} must be finite ({np.dtype(dtype).name}), got {arr[tuple(bad)]} "
            f"at {bad.tolist()}"
        )
    return np.ascontiguousarray(out)


def _flags(field: str, value, n: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != (n,):
        raise PoolError(f"{field} must have shape ({n},), got {arr.shape}")
    if arr.dtype != np.bool_ and not np.isin(arr, (0, 1)).all():
        raise PoolError(f"{field} must hold booleans (or 0/1), got {arr!r}")
    return arr.astype(np.bool_)
