"""Writes played steps to the pool off the tick thread, in order, in batches.

The tick thread must never wait for the database (a slow commit would stall every player's
world), so each session hands its steps to one writer thread. One thread keeps the calls of
a session in order (start, appends, end) without any per-session locking; the pool's calls
are batched, so one thread carries many players.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.game.layout import LAYOUT_VERSION

log = logging.getLogger("navcoach.server.recorder")


@dataclass
class WriterStats:
    steps_submitted: int = 0
    steps_stored: int = 0
    episodes_ended: int = 0
    failures: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def as_dict(self) -> dict[str, int]:
        with self.lock:
            return {
                "steps_submitted": self.steps_submitted,
                "steps_stored": self.steps_stored,
                "episodes_ended": self.episodes_ended,
                "failures": self.failures,
            }


class StepWriter:
    """One background thread in front of the pool; every call is queued, none blocks."""

    def __init__(self, pool) -> None:
        self.pool = pool
        self.stats = WriterStats()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="navcoach-store")

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Future:
        future = self._executor.submit(fn, *args, **kwargs)
        future.add_done_callback(self._log_failure)
        return future

    def _log_failure(self, future: Future) -> None:
        exc = future.exception()
        if exc is not None:
            with self.stats.lock:
                self.stats.failures += 1
            log.error("storing game steps failed: %s", exc, exc_info=exc)

    def close(self) -> None:
        """Write everything still queued, then stop (called on server shutdown)."""
        self._executor.shutdown(wait=True)


class EpisodeRecorder:
    """Buffers one episode's transitions and writes them through a StepWriter.

    The episode row is created with the first step, so a visitor who leaves without driving
    leaves nothing behind; an episode whose player leaves mid-way ends as ``aborted`` with its
    steps kept.
    """

    def __init__(
        self,
        writer: StepWriter,
        *,
        source: str,
        world: str,
        seed: int | None,
        sim_version: str,
        player_id: int | None,
        meta: dict | None,
        flush_every: int,
    ) -> None:
        self._writer = writer
        self._start_args = (source, world, seed)
        self._start_kwargs = {
            "player_id": player_id,
            "sim_version": sim_version,
            "layout_version": LAYOUT_VERSION,
            "meta": meta,
        }
        self.source = source
        self._flush_every = flush_every
        self._episode: Future | None = None
        self._rows: list[tuple] = []
        self.steps = 0
        self.finished = False

    @property
    def started(self) -> bool:
        return self._episode is not None

    def episode_id(self, timeout: float | None = None) -> int | None:
        """The stored episode's id (waits for the writer); None before the first step."""
        return None if self._episode is None else self._episode.result(timeout)

    def add(
        self,
        obs,
        action,
        reward: float,
        next_obs,
        terminated: bool,
        truncated: bool,
        pose,
        reward_terms,
    ) -> None:
        """One step; ``pose`` (x, y, yaw after it) and ``reward_terms`` (in
        ``COMPONENTS`` order) are stored beside it for replays and the mission-end card."""
        if self._episode is None:
            self._episode = self._writer.submit(
                self._writer.pool.start_episode, *self._start_args, **self._start_kwargs
            )
        self._rows.append(
            (obs, action, reward, next_obs, terminated, truncated, pose, reward_terms)
        )
        self.steps += 1
        if len(self._rows) >= self._flush_every:
            self.flush()

    def flush(self) -> None:
        if not self._rows or self._episode is None:
            return
        rows, self._rows = self._rows, []
        with self._writer.stats.lock:
            self._writer.stats.steps_submitted += len(rows)
        self._writer.submit(self._append, self._episode, rows)

    def _append(self, episode: Future, rows: list[tuple]) -> int:
        obs, actions, rewards, next_obs, terminated, truncated, poses, terms = zip(
            *rows, strict=True
        )
        stored = self._writer.pool.append_steps(
            episode.result(),
            np.asarray(obs, dtype=np.float32),
            np.asarray(actions, dtype=np.float32),
            np.asarray(rewards, dtype=np.float32),
            np.asarray(next_obs, dtype=np.float32),
            np.asarray(terminated, dtype=bool),
            np.asarray(truncated, dtype=bool),
            poses=np.asarray(poses, dtype=np.float64),
            reward_terms=np.asarray(terms, dtype=np.float32),
        )
        with self._writer.stats.lock:
            self._writer.stats.steps_stored += stored
        return stored

    def finish(self, outcome: str, then: Callable[[Any], None] | None = None) -> Future | None:
        """Flush and end the episode; ``then(summary)`` runs on the writer thread afterwards.
        Returns None when the episode never started (no step was taken)."""
        if self.finished or self._episode is None:
            self.finished = True
            return None
        self.finished = True
        self.flush()
        episode = self._episode

        def end() -> Any:
            summary = self._writer.pool.end_episode(episode.result(), outcome)
            with self._writer.stats.lock:
                self._writer.stats.episodes_ended += 1
            if then is not None:
                then(summary)
            return summary

        return self._writer.submit(end)
