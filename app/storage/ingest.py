"""The hot path of appending: a validated batch becomes driver-ready row tuples, inserted
with one DB-API ``executemany`` inside the caller's transaction.

Going to the driver directly (the statement still compiled by SQLAlchemy for the dialect)
skips SQLAlchemy's per-row parameter processing, which cost more than SQLite's own insert
work; every value is already what the driver takes (int, float, bytes, bool).
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import Connection, insert

from app.storage.base import TRANSITIONS
from app.storage.validation import Steps

COLUMNS = (
    "episode_id", "step", "obs", "action", "reward", "next_obs", "terminated", "truncated",
    "pose", "reward_terms",
)  # fmt: skip


@dataclass(frozen=True)
class Encoded:
    """Per-row column values of a batch, built before the write lock is taken."""

    obs: list[bytes]
    actions: list[bytes]
    rewards: list[float]
    next_obs: list[bytes]
    terminated: list[bool]
    truncated: list[bool]
    poses: list[bytes | None]
    reward_terms: list[bytes | None]

    def __len__(self) -> int:
        return len(self.rewards)


def encode(batch: Steps) -> Encoded:
    return Encoded(
        obs=_row_bytes(batch.obs),
        actions=_row_bytes(batch.actions),
        rewards=batch.rewards.tolist(),
        next_obs=_row_bytes(batch.next_obs),
        terminated=batch.terminated.tolist(),
        truncated=batch.truncated.tolist(),
        poses=_row_bytes(batch.poses, len(batch)),
        reward_terms=_row_bytes(batch.reward_terms, len(batch)),
    )


def _row_bytes(array, n: int | None = None) -> list:
    """Each row's bytes; ``n`` NULLs for an optional column that was not given."""
    if array is None:
        return [None] * (n or 0)
    blob, width = array.tobytes(), array.shape[1] * array.itemsize
    return [blob[i : i + width] for i in range(0, len(blob), width)]


def insert_transitions(conn: Connection, episode_id: int, first_step: int, rows: Encoded) -> None:
    compiled = insert(TRANSITIONS).compile(dialect=conn.dialect, column_keys=list(COLUMNS))
    values = zip(
        [episode_id] * len(rows),
        range(first_step, first_step + len(rows)),
        rows.obs, rows.actions, rows.rewards, rows.next_obs, rows.terminated, rows.truncated,
        rows.poses, rows.reward_terms,
        strict=True,
    )  # fmt: skip
    if compiled.positional:
        order = [COLUMNS.index(name) for name in compiled.positiontup]
        params = [tuple(row[i] for i in order) for row in values]
    else:
        params = [dict(zip(COLUMNS, row, strict=True)) for row in values]
    conn.exec_driver_sql(compiled.string, params)
