"""Which transitions in the pool are this run's own self-play steps: a write-ahead log.

The pool has no per-run filter on its transition stream, and a world's ``agent`` source also
holds other runs' steps and the server's "watch the AI" games. So before each
``append_steps`` the learner logs (fsync'd) the block it is about to write: episode, row count,
and fingerprints of its first and last rows. Appends to the pool are serialised (one writer
lock on SQLite, an advisory lock on PostgreSQL), so each block lands as consecutive ids.

Resume rule (no transition lost or counted twice): the pool is the record. On restart the
learner scans the world's ``agent`` transitions in id order and takes, block by block, the
rows that match its log; a logged block that is not in the pool (killed between the log write
and the commit) was never stored and is dropped. The run's step counter continues from the
number of matched rows, the networks from the newest checkpoint, and the episode that was
open is closed as ``aborted``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

LOG_FILE = "agent_steps.log"
_MULTIPLIERS = np.random.default_rng(0x6E6176).integers(1, 2**63, size=64, dtype=np.uint64) | 1


class AgentLogError(ValueError):
    """The log and the pool disagree in a way no crash can explain."""


def fingerprints(obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> np.ndarray:
    """A 64-bit hash of each row's exact float32 bytes (obs, action, reward)."""
    rows = np.concatenate(
        [
            np.asarray(obs, np.float32),
            np.asarray(actions, np.float32),
            np.asarray(rewards, np.float32).reshape(-1, 1),
        ],
        axis=1,
    )
    words = np.ascontiguousarray(rows).view(np.uint32).astype(np.uint64)
    with np.errstate(over="ignore"):
        return (words * _MULTIPLIERS[: words.shape[1]]).sum(axis=1, dtype=np.uint64)


@dataclass
class Block:
    episode_id: int
    rows: int
    first: int
    last: int


@dataclass
class LogState:
    blocks: list[Block] = field(default_factory=list)
    episodes: list[int] = field(default_factory=list)
    ended: set[int] = field(default_factory=set)


class AgentLog:
    def __init__(self, directory: Path):
        directory.mkdir(parents=True, exist_ok=True)
        self.path = directory / LOG_FILE

    def _write(self, line: str) -> None:
        with open(self.path, "a") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def started(self, episode_id: int) -> None:
        self._write(f"S {episode_id}")

    def block(
        self, episode_id: int, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray
    ) -> None:
        fp = fingerprints(obs, actions, rewards)
        self._write(f"B {episode_id} {len(fp)} {int(fp[0])} {int(fp[-1])}")

    def ended(self, episode_id: int) -> None:
        self._write(f"E {episode_id}")

    def read(self) -> LogState:
        state = LogState()
        if not self.path.exists():
            return state
        for line in self.path.read_text().splitlines():
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "S":
                state.episodes.append(int(parts[1]))
            elif parts[0] == "B" and len(parts) == 5:
                state.blocks.append(Block(*(int(p) for p in parts[1:])))
            elif parts[0] == "E":
                state.ended.add(int(parts[1]))
            # anything else is a line torn by a kill mid-write: it was never acted on
        return state


def match_blocks(
    batches: Iterable, blocks: list[Block], take: Callable[[object, np.ndarray], None]
) -> int:
    """Feed ``take(batch, row_indices)`` the pool rows of each logged block, in order.

    ``batches`` are the world's agent transitions in id order. Returns the number of blocks
    found; only the last block may be missing (see the module docstring).
    """
    i, remaining = 0, 0
    for batch in batches:
        fps = fingerprints(batch.obs, batch.actions, batch.rewards)
        pos = 0
        while i < len(blocks) and pos < len(fps):
            block = blocks[i]
            if remaining == 0:
                hits = np.flatnonzero(fps[pos:] == np.uint64(block.first))
                if hits.size == 0:
                    break
                pos += int(hits[0])
                remaining = block.rows
            n = min(remaining, len(fps) - pos)
            take(batch, np.arange(pos, pos + n))
            pos += n
            remaining -= n
            if remaining == 0:
                if fps[pos - 1] != np.uint64(block.last):
                    raise AgentLogError(
                        f"pool rows of logged block {i} (episode {block.episode_id}) do not "
                        f"match the log: the rows were interleaved or changed"
                    )
                i += 1
    if remaining:
        raise AgentLogError(f"logged block {i} is cut short in the pool")
    if i < len(blocks) - 1:
        raise AgentLogError(
            f"{len(blocks) - i} logged blocks are missing from the pool; only the last one "
            f"may be (a kill between log and commit)"
        )
    return i
